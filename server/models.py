"""What the server keeps in memory between requests: loaded layers, resolved refs and parsed grids.

* Resolved references (``ball`` → ``planner/ball@3``) are cached for ``ref_ttl_s`` seconds, so a hot
  path does not list the registry directory per request while a newly published version still becomes
  ``latest`` within a second or two (publishing through this server invalidates at once).
* Loaded planners and agents are cached in bounded LRUs keyed by the **exact** version and sha256
  (versions are immutable, so an entry never goes stale).
* Parsed grids (validated rows → occupancy image per pixels-per-cell) are cached in a bounded LRU
  keyed by the rows themselves: a client that asks many subgoals on one maze pays the parse once.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

import numpy as np

from agents.maze import SYMBOLS, WALL, Layout
from hide_registry.refs import Ref, parse_ref
from hide_registry.store import Registry, Resolved

K = TypeVar("K", bound=Hashable)
V = TypeVar("V")


class LRU(Generic[K, V]):
    """A small thread-safe LRU map."""

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ValueError(f"LRU capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        self._data: OrderedDict[K, V] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: K) -> V | None:
        with self._lock:
            value = self._data.get(key)
            if value is not None:
                self._data.move_to_end(key)
            return value

    def put(self, key: K, value: V) -> V:
        with self._lock:
            self._data[key] = value
            self._data.move_to_end(key)
            while len(self._data) > self.capacity:
                self._data.popitem(last=False)
            return value

    def discard(self, predicate: Callable[[K], bool]) -> None:
        with self._lock:
            for key in [k for k in self._data if predicate(k)]:
                del self._data[key]

    def __len__(self) -> int:
        return len(self._data)


class InputError(ValueError):
    """A request value that is wrong: ``field`` names it, ``code`` classifies it (422 unless ``status``)."""

    def __init__(self, message: str, field: str | None = None, code: str = "invalid_value",
                 status: int = 422) -> None:
        super().__init__(message)
        self.message, self.field, self.code, self.status = message, field, code, status


# --------------------------------------------------------------------------------------------------
# grids
# --------------------------------------------------------------------------------------------------
@dataclass
class ParsedGrid:
    """A validated grid: its rows, size and occupancy images (built lazily per pixels-per-cell)."""

    rows: tuple[str, ...]
    layout: Layout
    _images: dict[int, np.ndarray] = field(default_factory=dict)
    _tensors: dict[int, Any] = field(default_factory=dict)
    values: LRU[tuple[Any, int, int], Any] = field(default_factory=lambda: LRU(64))
    """Value maps per (planner version key, goal row, goal col): they depend on grid and goal only, not the pose."""

    @property
    def n_rows(self) -> int:
        return len(self.rows)

    @property
    def n_cols(self) -> int:
        return len(self.rows[0])

    def image(self, pixels_per_cell: int) -> np.ndarray:
        """Occupancy (1 free, 0 wall) at ``pixels_per_cell``; read-only, shared between requests."""
        img = self._images.get(pixels_per_cell)
        if img is None:
            cells = np.array([[c != WALL for c in row] for row in self.rows], dtype=np.float32)
            img = np.kron(cells, np.ones((pixels_per_cell, pixels_per_cell), dtype=np.float32))
            img.setflags(write=False)  # shared: a planner that wrote into it would corrupt later requests
            self._images[pixels_per_cell] = img
        return img

    def tensor(self, pixels_per_cell: int) -> Any:
        """The occupancy as a (1, H, W) float32 torch tensor (shared, never written)."""
        t = self._tensors.get(pixels_per_cell)
        if t is None:
            import torch

            t = torch.from_numpy(self.image(pixels_per_cell).copy())[None]
            self._tensors[pixels_per_cell] = t
        return t

    def locate(self, xy: list[float], cell_size: float, what: str) -> tuple[int, int]:
        """The (row, col) cell holding world ``xy``; :class:`InputError` if outside the grid or in a wall."""
        x, y = float(xy[0]), float(xy[1])
        hx, hy = self.n_cols * cell_size / 2, self.n_rows * cell_size / 2
        col = int(np.floor((x + hx) / cell_size))
        row = int(np.floor((hy - y) / cell_size))
        if not (0 <= row < self.n_rows and 0 <= col < self.n_cols):
            raise InputError(f"{what} [{x:g}, {y:g}] is outside the grid: with {self.n_rows}×{self.n_cols} cells "
                             f"of {cell_size:g} m centred on the origin, x must be in [{-hx:g}, {hx:g}) and y in "
                             f"({-hy:g}, {hy:g}]", what, "outside_grid")
        if self.rows[row][col] == WALL:
            raise InputError(f"{what} [{x:g}, {y:g}] lies inside a wall: cell row {row}, column {col} "
                             f"(from the north-west corner, 0-based) is '#'", what, "inside_wall")
        return row, col


def parse_grid(rows: list[str], max_side: int, field_name: str = "grid") -> ParsedGrid:
    """Validate a grid sent by a client (rectangular, known symbols, within the size limit)."""
    if not rows:
        raise InputError("grid is empty; send at least one row", field_name, "invalid_grid")
    width = len(rows[0])
    if len(rows) > max_side or width > max_side:
        raise InputError(f"grid is {len(rows)}×{width} cells; this server accepts at most {max_side}×{max_side} "
                         "(hide serve --max-grid)", field_name, "grid_too_large")
    for i, row in enumerate(rows):
        if len(row) != width:
            raise InputError(f"ragged grid: row {i} has {len(row)} cells, row 0 has {width}",
                             f"{field_name}[{i}]", "invalid_grid")
        for j, c in enumerate(row):
            if c not in SYMBOLS:
                raise InputError(f"unknown symbol {c!r} in row {i}, column {j}; use '#' wall, '.' free "
                                 "('S' and 'G' count as free)", f"{field_name}[{i}]", "invalid_grid")
    if all(c == WALL for row in rows for c in row):
        raise InputError("grid has no free cell", field_name, "invalid_grid")
    return ParsedGrid(tuple(rows), Layout(tuple(rows)))


class GridCache:
    """Parsed grids keyed by their rows (bounded LRU)."""

    def __init__(self, capacity: int, max_side: int) -> None:
        self._lru: LRU[tuple[str, ...], ParsedGrid] = LRU(capacity)
        self.max_side = max_side

    def get(self, rows: list[str], field_name: str = "grid") -> ParsedGrid:
        key = tuple(rows)
        hit = self._lru.get(key)
        if hit is not None:
            return hit
        return self._lru.put(key, parse_grid(rows, self.max_side, field_name))


# --------------------------------------------------------------------------------------------------
# models
# --------------------------------------------------------------------------------------------------
@dataclass
class LoadedPlanner:
    """A planner ready to answer: the module plus what the responses report about it."""

    resolved: Resolved
    planner: Any
    cell_size: float
    pixels_per_cell: int
    threshold: float

    @property
    def key(self) -> tuple[str, int, str]:
        """(name, version, sha256): identifies the exact planner version."""
        return (self.resolved.name, self.resolved.version, self.resolved.sha256)

    @property
    def info(self) -> dict[str, Any]:
        return {"ref": str(self.resolved.ref), "version": self.resolved.version, "sha256": self.resolved.sha256}


@dataclass
class LoadedAgent:
    """A composed agent's shared layers; each session gets its own :class:`HierarchicalAgent` on them."""

    resolved: Resolved
    template: Any
    """A HierarchicalAgent whose planner/controller/adapter/horizon/threshold new sessions copy."""
    observation_fields: list[tuple[str, int]]
    observation_dim: int
    action_dim: int

    @property
    def info(self) -> dict[str, Any]:
        return {"ref": str(self.resolved.ref), "version": self.resolved.version, "sha256": self.resolved.sha256}

    def new_agent(self) -> Any:
        """A fresh agent (own episode state) sharing this agent's layers."""
        from hide_registry.hierarchy import HierarchicalAgent

        t = self.template
        return HierarchicalAgent(t.planner, t.controller, adapter=t.adapter, horizon=t.horizon,
                                 threshold=t.threshold)


class ModelCache:
    """Resolve references and keep loaded planners/agents (see the module docstring)."""

    def __init__(self, registry: Registry, *, planners: int = 8, agents: int = 8, ref_ttl_s: float = 2.0) -> None:
        self.registry = registry
        self.ref_ttl_s = ref_ttl_s
        self._refs: dict[tuple[str, str], tuple[float, Resolved]] = {}
        self._refs_lock = threading.Lock()
        self._planners: LRU[tuple[str, int, str], LoadedPlanner] = LRU(planners)
        self._agents: LRU[tuple[str, int, str], LoadedAgent] = LRU(agents)
        self._load_lock = threading.Lock()

    def resolve(self, text: str, kind: str) -> Resolved:
        """``text`` → exact version (``RefError``/``NotFoundError`` propagate); cached ``ref_ttl_s``."""
        key = (kind, text)
        now = time.monotonic()
        hit = self._refs.get(key)
        if hit is not None and now - hit[0] < self.ref_ttl_s:
            return hit[1]
        ref: Ref = parse_ref(text, kind)
        resolved = self.registry.resolve(ref)
        with self._refs_lock:
            if len(self._refs) > 1024:  # bounded: unknown refs are not cached, known ones are few
                self._refs.clear()
            self._refs[key] = (now, resolved)
        return resolved

    def invalidate(self, kind: str, name: str) -> None:
        """Forget resolved refs of ``kind/name`` (after a publish), so ``latest`` moves at once."""
        with self._refs_lock:
            for key in [k for k, (_, r) in self._refs.items() if r.kind == kind and r.name == name]:
                del self._refs[key]

    def planner(self, text: str) -> LoadedPlanner:
        resolved = self.resolve(text, "planner")
        key = (resolved.name, resolved.version, resolved.sha256)
        hit = self._planners.get(key)
        if hit is not None:
            return hit
        with self._load_lock:  # one load per version even when many requests miss at once
            hit = self._planners.get(key)
            if hit is not None:
                return hit
            layer = self.registry.load_layer(resolved.ref)
            spec = layer.interface()
            if spec.grid is None:
                from hide_registry.artifact import ArtifactError

                raise ArtifactError(f"{resolved.ref} declares no grid in its interface; it cannot plan on a grid")
            return self._planners.put(key, LoadedPlanner(resolved, layer, float(spec.grid.cell_size),
                                                         int(spec.grid.pixels_per_cell),
                                                         float(spec.subgoal.threshold)))

    def agent(self, text: str) -> LoadedAgent:
        resolved = self.resolve(text, "agent")
        key = (resolved.name, resolved.version, resolved.sha256)
        hit = self._agents.get(key)
        if hit is not None:
            return hit
        with self._load_lock:
            hit = self._agents.get(key)
            if hit is not None:
                return hit
            template = self.registry.load_agent(resolved.ref)
            spec = template.controller.interface()
            fields = [(f.name, f.size) for f in spec.observation]
            action_dim = spec.action.dim if spec.action is not None else -1
            return self._agents.put(key, LoadedAgent(resolved, template, fields, spec.observation_dim,
                                                     action_dim))

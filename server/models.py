"""What the server keeps in memory between requests: loaded layers, resolved refs, parsed grids,
occupancy images and value maps — every cache bounded (layers by count, the rest in bytes).

* Resolved references (``ball`` → ``planner/ball@3``) are cached for ``ref_ttl_s`` seconds, so a hot
  path does not list the registry directory per request while a newly published version still becomes
  ``latest`` within a second or two (publishing through this server invalidates at once).
* Loaded planners and agents are cached in LRUs keyed by the **exact** version and sha256 (versions are
  immutable, so an entry never goes stale).
* Parsed grids (validated rows) are keyed by the rows themselves; their occupancy images by (grid
  digest, pixels per cell); value maps by (grid digest, planner version, goal pixel) — a value map
  depends on the grid and the goal only, not on the pose, so an agent walking to a fixed goal computes
  it once. All three are :class:`hide.planners.cache.ByteLRU` with a byte budget.
"""

from __future__ import annotations

import hashlib
import math
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from hide.agents.maze import WALL, Layout, grid_problem
from hide.planners.cache import ByteLRU
from hide.refs import Ref, parse_ref
from hide.registry import Registry
from hide.store import Resolved

PlannerKey = tuple[str, int, str]
"""(name, version, sha256): one exact planner version."""


class InputError(ValueError):
    """A request value that is wrong: ``field`` names it, ``code`` classifies it (422 unless ``status``)."""

    def __init__(self, message: str, field: str | None = None, code: str = "invalid_value",
                 status: int = 422) -> None:
        super().__init__(message)
        self.message, self.field, self.code, self.status = message, field, code, status


# --------------------------------------------------------------------------------------------------
# grids
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ParsedGrid:
    """A validated grid: its rows, the :class:`Layout` and a digest that keys derived caches."""

    rows: tuple[str, ...]
    layout: Layout
    digest: bytes

    @property
    def n_rows(self) -> int:
        return len(self.rows)

    @property
    def n_cols(self) -> int:
        return len(self.rows[0])

    @property
    def nbytes(self) -> int:
        """Approximate memory held (the rows twice: here and in the layout share the strings)."""
        return sum(len(r) + 49 for r in self.rows) + 8 * len(self.rows) + 200

    def locate(self, xy: list[float], cell_size: float, what: str) -> tuple[int, int]:
        """The (row, col) cell holding world ``xy``; :class:`InputError` if outside the grid or in a wall."""
        x, y = float(xy[0]), float(xy[1])
        hx, hy = self.n_cols * cell_size / 2, self.n_rows * cell_size / 2
        col_f, row_f = (x + hx) / cell_size, (hy - y) / cell_size
        # compare as floats first: a huge coordinate over a small cell size overflows to inf, and
        # int(floor(inf)) would raise OverflowError
        if not (math.isfinite(col_f) and math.isfinite(row_f) and 0 <= row_f < self.n_rows
                and 0 <= col_f < self.n_cols):
            raise InputError(f"{what} [{x:g}, {y:g}] is outside the grid: with {self.n_rows}×{self.n_cols} cells "
                             f"of {cell_size:g} m centred on the origin, x must be in [{-hx:g}, {hx:g}) and y in "
                             f"({-hy:g}, {hy:g}]", what, "outside_grid")
        row, col = int(math.floor(row_f)), int(math.floor(col_f))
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
    problem = grid_problem(rows)
    if problem is not None:
        i, j, message = problem
        raise InputError(f"grid row {i}, column {j}: {message}", f"{field_name}[{i}]", "invalid_grid")
    if all(c == WALL for row in rows for c in row):
        raise InputError("grid has no free cell", field_name, "invalid_grid")
    key = tuple(rows)
    digest = hashlib.blake2b("\n".join(key).encode(), digest_size=16).digest()
    return ParsedGrid(key, Layout(key), digest)


@dataclass(frozen=True)
class ParsedVoxelGrid:
    """A validated 3-D grid: its occupancy (float32 (D, H, W), 1 free / 0 occupied)."""

    occupancy: np.ndarray

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(int(n) for n in self.occupancy.shape)  # type: ignore[return-value]

    def locate(self, q: list[float], frame: Any, what: str) -> tuple[int, int, int]:
        """The voxel holding ``q`` in ``frame``; :class:`InputError` if outside the grid or occupied."""
        qa = np.asarray(q, dtype=np.float64)
        if qa.shape != (3,):
            raise InputError(f"{what} must be 3 numbers [q1, q2, q3] on a 3-D grid, got {len(q)}", what,
                             "invalid_value")
        if not bool(frame.contains(qa)):
            raise InputError(f"{what} {qa.tolist()} is outside the grid: {list(self.shape)} voxels of "
                             f"{list(frame.cell_sizes)} from origin {list(frame.low)} span up to "
                             f"{frame.high.tolist()}", what, "outside_grid")
        idx = tuple(int(v) for v in frame.voxel_index(qa))
        if self.occupancy[idx] < 0.5:
            raise InputError(f"{what} {qa.tolist()} lies in an occupied voxel {list(idx)}", what, "inside_wall")
        return idx  # type: ignore[return-value]


def parse_voxel_grid(slices: list[list[str]], max_voxels: int, field_name: str = "grid") -> ParsedVoxelGrid:
    """Validate a 3-D grid sent by a client: equal slices of equal rows of '#'/'.', at most ``max_voxels``."""
    depth, height, width = len(slices), len(slices[0]), len(slices[0][0])
    if depth * height * width > max_voxels:
        raise InputError(f"grid is {depth}×{height}×{width} = {depth * height * width} voxels; this server accepts "
                         f"at most {max_voxels} (hide serve --max-voxels)", field_name, "grid_too_large")
    for i, rows in enumerate(slices):
        if len(rows) != height:
            raise InputError(f"grid slice {i} has {len(rows)} rows, slice 0 has {height}", f"{field_name}[{i}]",
                             "invalid_grid")
        for j, row in enumerate(rows):
            if len(row) != width:
                raise InputError(f"grid slice {i}, row {j} has {len(row)} voxels, the first row has {width}",
                                 f"{field_name}[{i}][{j}]", "invalid_grid")
            bad = row.strip(".#")
            if bad:
                raise InputError(f"grid slice {i}, row {j}: unknown symbol {bad[0]!r} (expected '#' or '.')",
                                 f"{field_name}[{i}][{j}]", "invalid_grid")
    occ = (np.frombuffer("".join("".join(rows) for rows in slices).encode(), dtype=np.uint8) == ord(".")
           ).astype(np.float32).reshape(depth, height, width)
    if not occ.any():
        raise InputError("grid has no free voxel", field_name, "invalid_grid")
    return ParsedVoxelGrid(occ)


class GridCache:
    """Parsed grids keyed by their rows (LRU bounded in bytes)."""

    def __init__(self, max_bytes: int, max_side: int) -> None:
        self._lru: ByteLRU[tuple[str, ...], ParsedGrid] = ByteLRU(max_bytes, lambda g: g.nbytes)
        self.max_side = max_side

    def get(self, rows: list[str], field_name: str = "grid") -> ParsedGrid:
        key = tuple(rows)
        hit = self._lru.get(key)
        if hit is not None:
            return hit
        return self._lru.put(key, parse_grid(rows, self.max_side, field_name))


class OccupancyCache:
    """Occupancy images (float32, 1 free / 0 wall) per (grid, pixels per cell), bounded in bytes."""

    def __init__(self, max_bytes: int) -> None:
        self._lru: ByteLRU[tuple[bytes, int], np.ndarray] = ByteLRU(max_bytes, lambda a: a.nbytes + 200)

    def get(self, grid: ParsedGrid, pixels_per_cell: int) -> np.ndarray:
        """The image (shared between requests: never write into it)."""
        key = (grid.digest, pixels_per_cell)
        img = self._lru.get(key)
        if img is None:
            from hide.agents.grid import occupancy

            img = self._lru.put(key, occupancy(grid.layout, pixels_per_cell))
        return img


class ValueCache:
    """Value maps per (grid digest, planner version, goal pixel), bounded in bytes."""

    def __init__(self, max_bytes: int) -> None:
        self._lru: ByteLRU[tuple[bytes, PlannerKey, int, int], Any] = ByteLRU(
            max_bytes, lambda t: t.element_size() * t.nelement() + 200)

    def value_map_fn(self, planner: Any, grid: ParsedGrid, planner_key: PlannerKey) -> Any:
        """A ``value_map(grid, goal_rc)`` for :meth:`HiDePlanner.plan` that reads and fills this cache."""

        def value_map(occ: Any, goal_rc: Any) -> Any:
            key = (grid.digest, planner_key, int(goal_rc[0, 0]), int(goal_rc[0, 1]))
            hit = self._lru.get(key)
            if hit is None:
                hit = self._lru.put(key, planner.value_map(occ, goal_rc))
            return hit

        return value_map

    @property
    def nbytes(self) -> int:
        return self._lru.nbytes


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
    rank: int = 2
    """Axes of the grid it plans on (2: a maze image; 3: voxels)."""
    cell_sizes: tuple[float, ...] | None = None
    """Rank 3: the voxel size per axis, in ``units``."""
    units: str = "m"
    observes: tuple[str, ...] = ()
    """What its interface declares it sees beyond a grid, pose and goal (``hide.hierarchy.observes``), read once
    at load: asking the interface per request cost ~5 % of a warm ``/v1/subgoal``."""

    @property
    def key(self) -> PlannerKey:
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
    cell_size: float
    """The maze cell size (m, in the body's world) the agent plans on: its planner's cell size divided by
    its adapter's scale. Sessions on another cell size would need another adapter (422)."""

    def check_cell_size(self, cell_size: float) -> None:
        """:class:`InputError` unless ``cell_size`` is the one this agent is composed for."""
        if not math.isclose(cell_size, self.cell_size, rel_tol=1e-9):
            raise InputError(f"cell_size {cell_size:g}: {self.resolved.ref} plans on {self.cell_size:g} m cells "
                             "(its planner's cell size over its adapter's scale); compose an agent with an adapter "
                             "whose scale fits this maze (hide compose --scale)", "cell_size", "cell_size_mismatch")

    @property
    def info(self) -> dict[str, Any]:
        return {"ref": str(self.resolved.ref), "version": self.resolved.version, "sha256": self.resolved.sha256}

    def new_agent(self) -> Any:
        """A fresh agent (own episode state) sharing this agent's layers."""
        from hide.hierarchy import HierarchicalAgent

        t = self.template
        return HierarchicalAgent(t.planner, t.controller, adapter=t.adapter, horizon=t.horizon,
                                 threshold=t.threshold)


def _count_lru(n: int) -> ByteLRU[Any, Any]:
    return ByteLRU(1 << 62, lambda _: 0, max_entries=n)


class ModelCache:
    """Resolve references and keep loaded planners/agents (see the module docstring)."""

    def __init__(self, registry: Registry, *, planners: int = 8, agents: int = 8, ref_ttl_s: float = 2.0) -> None:
        self.registry = registry
        self.ref_ttl_s = ref_ttl_s
        self._refs: dict[tuple[str, str], tuple[float, Resolved]] = {}
        self._refs_lock = threading.Lock()
        self._planners: ByteLRU[PlannerKey, LoadedPlanner] = _count_lru(planners)
        self._agents: ByteLRU[PlannerKey, LoadedAgent] = _count_lru(agents)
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

    def planner_in_memory(self, text: str) -> LoadedPlanner | None:
        """The planner ``text`` names if answering needs neither the disk nor a load: its reference resolved
        less than ``ref_ttl_s`` ago and that version loaded. ``None`` otherwise (then :meth:`planner`, in the
        worker pool, resolves and loads it)."""
        hit = self._refs.get(("planner", text))
        if hit is None or time.monotonic() - hit[0] >= self.ref_ttl_s:
            return None
        resolved = hit[1]
        return self._planners.get((resolved.name, resolved.version, resolved.sha256))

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
            from hide.hierarchy import observes

            layer = self.registry.load_layer(resolved.ref)
            spec = layer.interface()
            if spec.grid is None:
                from hide.artifact import ArtifactError

                raise ArtifactError(f"{resolved.ref} declares no grid in its interface; it cannot plan on a grid")
            return self._planners.put(key, LoadedPlanner(resolved, layer, float(spec.grid.cell_size),
                                                         int(spec.grid.pixels_per_cell),
                                                         float(spec.subgoal.threshold), spec.grid.rank,
                                                         spec.grid.cell_sizes, spec.grid.units,
                                                         observes(spec)))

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
            rank = template.planner.interface().grid.rank
            if rank != 2:
                from hide.artifact import ArtifactError

                raise ArtifactError(f"{resolved.ref} plans on {rank}-D grids; sessions and /v1/act serve maze "
                                    "agents (2-D grids); use POST /v1/subgoal with a 3-D grid for its planner")
            spec = template.controller.interface()
            fields = [(f.name, f.size) for f in spec.observation]
            action_dim = spec.action.dim if spec.action is not None else -1
            planner_cell = float(template.planner.interface().grid.cell_size)
            return self._agents.put(key, LoadedAgent(resolved, template, fields, spec.observation_dim,
                                                     action_dim, planner_cell / template.scale))


# --------------------------------------------------------------------------------------------------
# the compatibility matrix
# --------------------------------------------------------------------------------------------------
class CompatInProgress(Exception):
    """Another request is computing the compatibility matrix (503 with Retry-After)."""


class CompatCache:
    """``GET /v1/compat``'s answer (JSON bytes) for the registry as it is listed now.

    Computing the matrix builds every planner × controller pair (seconds on a big registry: 11.9 s on the
    bundled one, outside every pool and budget, six at once took 91 s each). So it is computed in the heavy pool
    under the request budget, **one computation at a time** (a call while one runs is a 503 with Retry-After, not a
    second computation), and kept until the registry's listing (names, versions, aliases) changes; a listing
    checked less than ``ttl_s`` ago is trusted without looking. A computation that outlives its caller's budget
    still finishes and fills the cache for the next call."""

    def __init__(self, ttl_s: float = 2.0) -> None:
        self.ttl_s = ttl_s
        self._lock = threading.Lock()
        self._key: Any = None
        self._body: bytes | None = None
        self._checked = -math.inf
        self._running: Any = None

    @staticmethod
    def listing(registry: Registry) -> Any:
        """What the matrix depends on: every kind/name with its versions and aliases (versions are immutable)."""
        return tuple((e.kind, e.name, tuple(e.versions), tuple(sorted(e.aliases.items())))
                     for e in registry.list())

    def fresh(self) -> bytes | None:
        """The cached answer if its listing was checked less than ``ttl_s`` ago (no disk access), else ``None``."""
        with self._lock:
            if self._body is not None and time.monotonic() - self._checked < self.ttl_s:
                return self._body
        return None

    def get(self, registry: Registry, compute: Any) -> bytes:
        """The answer for the registry's current listing: cached, or ``compute(registry)`` (bytes) now. Raises
        :class:`CompatInProgress` while another computation runs."""
        key = self.listing(registry)
        with self._lock:
            if key == self._key and self._body is not None:
                self._checked = time.monotonic()
                return self._body
            if self._running is not None:
                raise CompatInProgress("the compatibility matrix is being computed for the registry's current "
                                       "contents; retry in a few seconds")
            self._running = key
        try:
            body = compute(registry)
            with self._lock:
                self._key, self._body, self._checked = key, body, time.monotonic()
            return body
        finally:
            with self._lock:
                self._running = None

"""Interface specs: what a layer consumes and produces.

One record (:class:`InterfaceSpec`) is the single source for an artifact's manifest, the REST schema
and the composer's compatibility checks. Everything here is plain JSON-able data — never pickled spaces.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, Literal, Protocol, runtime_checkable

Kind = Literal["planner", "controller"]
Frame = Literal["relative", "absolute"]


@dataclass(frozen=True)
class TensorSpec:
    """A named input or output: ``shape`` uses -1 for a free dimension (e.g. grid height)."""

    name: str
    shape: tuple[int, ...]
    dtype: str = "float32"
    description: str = ""


@dataclass(frozen=True)
class SubgoalSpec:
    """The subgoal a planner emits or a controller accepts as its goal."""

    dims: tuple[str, ...] = ("x", "y")
    frame: Frame = "relative"
    units: str = "m"
    bounds: tuple[tuple[float, float], ...] = ((-10.0, 10.0), (-10.0, 10.0))
    """Planners: how far their subgoals can reach; controllers: the box of subgoals they were trained on."""
    threshold: float = 0.5
    """Reach test |subgoal − position|∞ ≤ threshold, in ``units``."""


GRID_DEFAULTS: dict[str, Any] = {"rank": 2, "cell_sizes": None, "units": "m"}
"""The fields :class:`GridSpec` gained for N-D grids, at the values every 2-D manifest means by leaving them out."""


@dataclass(frozen=True)
class GridSpec:
    """How a planner reads its occupancy grid.

    2-D grids (``rank`` 2, the mazes): ``cell_size`` metres per maze cell at ``pixels_per_cell`` image pixels
    per cell. N-D grids (``rank`` 3: a joint-space voxel map): ``cell_sizes`` is one voxel's size along each
    axis in ``units`` (radians for joint angles), ``pixels_per_cell`` is 1 and ``cell_size`` the first axis's
    voxel size. A manifest written before N-D grids existed has no ``rank``/``cell_sizes``/``units``: it means
    rank 2 in metres (:data:`GRID_DEFAULTS`), and :meth:`InterfaceSpec.to_dict` leaves them out at those values,
    so a 2-D interface serialises exactly as before.
    """

    cell_size: float = 4.0
    """Metres per maze cell the planner was trained on (rank 2); the first axis's voxel size (rank > 2)."""
    pixels_per_cell: int = 4
    """Image pixels per maze cell (the paper: 1 pixel per metre with 4 m cells); 1 for rank > 2."""
    rank: int = 2
    """Number of grid axes: 2 (an image, rows × columns) or 3 (voxels)."""
    cell_sizes: tuple[float, ...] | None = None
    """Rank > 2: one voxel's size per axis in ``units``; ``None`` for rank 2 (square pixels of
    ``metres_per_pixel``)."""
    units: str = "m"
    """Units of the grid's axes (and of ``cell_size``/``cell_sizes``): ``m``, or ``rad`` for joint angles."""

    def __post_init__(self) -> None:
        if self.rank not in (2, 3):
            raise ValueError(f"grid rank must be 2 or 3, got {self.rank!r}")
        if self.rank == 2 and self.cell_sizes is not None:
            raise ValueError("a rank-2 grid has square pixels: give cell_size and pixels_per_cell, not cell_sizes")
        if self.rank > 2:
            sizes = self.cell_sizes
            if sizes is None or len(sizes) != self.rank or not all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0
                    for v in sizes):
                raise ValueError(f"a rank-{self.rank} grid needs cell_sizes: {self.rank} positive finite numbers, "
                                 f"got {sizes!r}")
            object.__setattr__(self, "cell_sizes", tuple(float(v) for v in sizes))
        if not isinstance(self.units, str) or not self.units:
            raise ValueError(f"grid units must be a non-empty string, got {self.units!r}")

    @property
    def metres_per_pixel(self) -> float:
        return self.cell_size / self.pixels_per_cell

    def axis_sizes(self) -> tuple[float, ...]:
        """One grid step per axis in ``units`` (rank 2: the square pixel's size twice)."""
        return self.cell_sizes if self.cell_sizes is not None else (self.metres_per_pixel,) * 2

    def to_dict(self) -> dict[str, Any]:
        """JSON, leaving out the N-D fields at their 2-D defaults (so 2-D manifests stay as published)."""
        out = _jsonable(asdict(self))
        for key, default in GRID_DEFAULTS.items():
            if out.get(key) == default:
                del out[key]
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GridSpec:
        """From a manifest; absent N-D fields mean rank 2 in metres."""
        known = {"cell_size", "pixels_per_cell", *GRID_DEFAULTS}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"grid: unknown fields {sorted(unknown)}")
        sizes = data.get("cell_sizes")
        return cls(cell_size=float(data["cell_size"]), pixels_per_cell=int(data["pixels_per_cell"]),
                   rank=int(data.get("rank", 2)), cell_sizes=None if sizes is None else tuple(sizes),
                   units=str(data.get("units", "m")))


@dataclass(frozen=True)
class ObservationField:
    """One named slice of a controller's proprioceptive observation."""

    name: str
    size: int


@dataclass(frozen=True)
class ActionSpec:
    dim: int
    low: float = -1.0
    high: float = 1.0


@dataclass(frozen=True)
class InterfaceSpec:
    """What a planner or controller layer consumes and produces."""

    kind: Kind
    body: str
    """The body the layer was trained with (``ball``, ``ant``, ``arm``); planners are body-agnostic in use."""
    subgoal: SubgoalSpec
    inputs: tuple[TensorSpec, ...] = ()
    outputs: tuple[TensorSpec, ...] = ()
    grid: GridSpec | None = None
    """Planners only."""
    observation: tuple[ObservationField, ...] = ()
    """Controllers only: the proprioceptive observation layout, in order."""
    action: ActionSpec | None = None
    """Controllers only."""
    control_period: float | None = None
    """Seconds per primitive action (controllers)."""
    horizon: int = 40
    """H: primitive steps per subgoal (controllers) / the Q scale (planners)."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Further facts, JSON. The composer derives adapters from these keys (``docs/composition.md``):
    controllers ``cell_size`` (m, the task's cells), ``footprint_radius`` (m, the body's reach from its
    centre), ``reach`` (distance up to which it was trained to reach subgoals, where shorter than
    ``subgoal.bounds``), ``free_margin`` (m of free floor past the task's grid); planners ``learned``
    (facts about their training body they respect: ``"reach"``, ``"clearance"``)."""

    @property
    def observation_dim(self) -> int:
        return sum(f.size for f in self.observation)

    def to_dict(self) -> dict[str, Any]:
        out = _jsonable(asdict(self))
        if self.grid is not None:
            out["grid"] = self.grid.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> InterfaceSpec:
        """Rebuild from :meth:`to_dict` output; raises ``ValueError`` naming a missing/bad field."""
        try:
            sub = data["subgoal"]
            subgoal = SubgoalSpec(dims=tuple(sub["dims"]), frame=sub["frame"], units=sub["units"],
                                  bounds=tuple(tuple(float(v) for v in b) for b in sub["bounds"]),
                                  threshold=float(sub["threshold"]))
            grid = GridSpec.from_dict(data["grid"]) if data.get("grid") else None
            action = ActionSpec(**data["action"]) if data.get("action") else None
            return cls(
                kind=data["kind"], body=data["body"], subgoal=subgoal,
                inputs=tuple(TensorSpec(t["name"], tuple(t["shape"]), t.get("dtype", "float32"),
                                        t.get("description", "")) for t in data.get("inputs", [])),
                outputs=tuple(TensorSpec(t["name"], tuple(t["shape"]), t.get("dtype", "float32"),
                                         t.get("description", "")) for t in data.get("outputs", [])),
                grid=grid,
                observation=tuple(ObservationField(f["name"], int(f["size"]))
                                  for f in data.get("observation", [])),
                action=action, control_period=data.get("control_period"),
                horizon=int(data.get("horizon", 40)), extra=dict(data.get("extra", {})),
            )
        except (KeyError, TypeError) as exc:
            raise ValueError(f"invalid interface spec: {exc!r}") from exc


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    return value


# --- the two layer roles, as the runtime (hide.hierarchy) calls them -------------------------------------------
@runtime_checkable
class PlannerLayer(Protocol):
    """What the runtime needs of a planner: its interface, and ``plan(occupancy, frame, pos, goal, **extra)`` →
    a plan whose ``absolute`` is the next subgoal (world units of its own grid). Every built-in planner
    (``hide.planners``), the classical ones and a bring-your-own planner (``hide.byo``) are one."""

    def interface(self) -> InterfaceSpec: ...

    def plan(self, occupancy: Any, frame: Any, pos: Any, goal: Any, **extra: Any) -> Any: ...


@runtime_checkable
class ControllerLayer(Protocol):
    """What the runtime needs of a controller: its interface, and ``act(observation, subgoal)`` → an action
    (numpy; ``position=`` too for a controller whose interface observes its position)."""

    def interface(self) -> InterfaceSpec: ...

    def act(self, obs: Any, goal: Any, **extra: Any) -> Any: ...

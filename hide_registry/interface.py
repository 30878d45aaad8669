"""Interface specs: what a layer consumes and produces.

One record (:class:`InterfaceSpec`) is the single source for an artifact's manifest, the REST schema
and the composer's compatibility checks. Everything here is plain JSON-able data — never pickled spaces.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, Literal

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


@dataclass(frozen=True)
class GridSpec:
    """How a planner reads its occupancy grid."""

    cell_size: float = 4.0
    """Metres per maze cell the planner was trained on."""
    pixels_per_cell: int = 4
    """Image pixels per maze cell (the paper: 1 pixel per metre with 4 m cells)."""

    @property
    def metres_per_pixel(self) -> float:
        return self.cell_size / self.pixels_per_cell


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
        return _jsonable(asdict(self))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> InterfaceSpec:
        """Rebuild from :meth:`to_dict` output; raises ``ValueError`` naming a missing/bad field."""
        try:
            sub = data["subgoal"]
            subgoal = SubgoalSpec(dims=tuple(sub["dims"]), frame=sub["frame"], units=sub["units"],
                                  bounds=tuple(tuple(float(v) for v in b) for b in sub["bounds"]),
                                  threshold=float(sub["threshold"]))
            grid = GridSpec(**data["grid"]) if data.get("grid") else None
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

"""Request and response schemas of the REST API (pydantic v2), and the error format.

The request models are strict where a mistake would otherwise pass silently: unknown fields are
rejected (a typo such as ``return_valuemap`` gets a 422 naming it), floats must be finite (Python's
``json`` module accepts the non-standard ``NaN``/``Infinity`` literals, pydantic is told to refuse them),
and sizes are capped so that the parser cannot be made to allocate without bound.

Every error response has one shape (:class:`ErrorBody`)::

    {"error": {"code": "invalid_grid", "message": "grid row 2 has 4 cells, row 0 has 5", "field": "grid[2]"}}

``code`` is a stable machine-readable word, ``message`` is for people and names the bad value,
``field`` points at the offending request field (``null`` when the request as a whole is wrong).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Discriminator, Field, StringConstraints, Tag, model_validator

# Hard caps that bound parsing cost whatever the server's configured limits are; the configured,
# usually smaller, grid limit is checked afterwards with a message naming it (see hide.server.app).
MAX_GRID_SIDE_HARD = 1024
MAX_REF_LENGTH = 200
MAX_OBSERVATION = 4096
MAX_SESSION_TOKEN = 1 << 16
"""Session ids are short; signed session tokens (hide serve --workers N) carry the grid, compressed."""

Finite = Annotated[float, Field(allow_inf_nan=False)]
XY = Annotated[list[Finite], Field(min_length=2, max_length=2, description="world [x, y] in metres")]
GridRow = Annotated[str, StringConstraints(min_length=1, max_length=MAX_GRID_SIDE_HARD)]
Grid = Annotated[
    list[GridRow],
    Field(min_length=1, max_length=MAX_GRID_SIDE_HARD,
          description="maze rows, north row first; '#' wall, '.' free, 'S'/'G' free (start/goal markers)",
          examples=[["#####", "#S..#", "###.#", "#G..#", "#####"]]),
]
MAX_VOXEL_SIDE_HARD = 256
"""Hard cap on each side of a 3-D grid (parsing cost); the configured voxel limit is checked afterwards."""
VoxelRow = Annotated[str, StringConstraints(min_length=1, max_length=MAX_VOXEL_SIDE_HARD)]
Grid3D = Annotated[
    list[Annotated[list[VoxelRow], Field(min_length=1, max_length=MAX_VOXEL_SIDE_HARD)]],
    Field(min_length=1, max_length=MAX_VOXEL_SIDE_HARD,
          description="3-D grid (a joint-space voxel map): slices along axis 0, each a list of rows (axis 1) of "
                      "characters (axis 2); grid[i][j][k] is voxel (i, j, k); '#' occupied, '.' free",
          examples=[[["...", ".#."], ["...", "..."]]]),
]
GRID_TAGS = ("maze", "voxels", "ros_pose", "ros_xy")
"""The members of a request's unions (``grid``, a map's ``origin``); :func:`hide.server.errors.validation_error`
leaves them out of field names."""


def _grid_kind(value: Any) -> str:
    """``voxels`` for a list whose first item is a list (slices of rows), else ``maze``."""
    return "voxels" if isinstance(value, list) and value and isinstance(value[0], list) else "maze"


AnyGrid = Annotated[Annotated[Grid, Tag("maze")] | Annotated[Grid3D, Tag("voxels")], Discriminator(_grid_kind)]
Position = Annotated[list[Finite], Field(min_length=2, max_length=3,
                                         description="world [x, y] in metres (2-D grids) or a configuration "
                                                     "[q1, q2, q3] in the planner's units (3-D grids)")]
Vector3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]
Ref = Annotated[str, StringConstraints(min_length=1, max_length=MAX_REF_LENGTH)]
CellSize = Annotated[float, Field(gt=0.0, le=1.0e4, allow_inf_nan=False,
                                  description="metres per grid cell in the caller's world")]


class _Strict(BaseModel):
    # strict: no coercion ("1" or true for a number, 1 for a boolean are 422s, not silently converted)
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)


# --------------------------------------------------------------------------------------------------
# errors
# --------------------------------------------------------------------------------------------------
class ErrorDetail(BaseModel):
    code: str = Field(description="stable machine-readable error code, e.g. invalid_grid, not_found")
    message: str = Field(description="what is wrong, naming the bad value")
    field: str | None = Field(None, description="the offending request field, e.g. grid[2] or pose")


class ErrorBody(BaseModel):
    error: ErrorDetail


ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    code: {"model": ErrorBody, "description": text}
    for code, text in ((400, "malformed request (e.g. invalid JSON)"), (404, "unknown model or resource"),
                       (408, "the request body did not arrive in time"), (413, "request body too large"),
                       (415, "the body is not application/json"), (422, "a field has a bad value"),
                       (503, "overloaded or over the per-request time budget (see Retry-After)"))
}


# --------------------------------------------------------------------------------------------------
# subgoal
# --------------------------------------------------------------------------------------------------
class SubgoalRequest(_Strict):
    """``POST /v1/subgoal`` (contract)."""

    planner: Ref = Field("ball", description="planner reference: name, planner/name, name@3 or name@alias")
    grid: AnyGrid = Field(description="a maze (rows of cells) for a 2-D planner, or slices of voxel rows "
                                            "for a 3-D planner (its voxel size is the planner's)")
    cell_size: CellSize = 4.0
    pose: Position = Field(description="2-D: the agent's world [x, y] (metres, origin at the grid centre, +y "
                                       "north); 3-D: its configuration [q1, q2, q3]")
    goal: Position = Field(description="the goal's world [x, y], or its configuration [q1, q2, q3]")
    origin: Vector3 | None = Field(None, description="3-D grids only (required there): the configuration at "
                                                     "the lower corner of voxel (0, 0, 0), planner units")
    cell_sizes: Vector3 | None = Field(None, description="3-D grids only (optional): the voxel size per axis "
                                                         "the caller assumes; refused unless the planner's")
    return_value_map: bool = Field(False, description="include the planner's value map (pixels, north row first; "
                                                      "3-D: slices of rows)")
    return_covariance: bool = Field(True, description="include the attention window's covariance (m², or the "
                                                      "planner's units² for 3-D)")


class ModelInfo(BaseModel):
    ref: str = Field(description="exact reference, e.g. planner/ball@3")
    version: int
    sha256: str = Field(description="sha256 of the model.safetensors that answered")


# A ROS map as JSON. Every number is strict and bounded *before* anything is derived from it: a side is a whole
# number (no "8", 8.9 or true), a resolution or coordinate a finite number in a physical range (no 1e999, 5e-324
# or a 400-digit origin). The cost the map implies (cells per planner pixel, the padded cell count) is then
# checked by the route before any array is allocated (hide.server.routes.planning.check_map_cost).
MAP_MAX_SIDE_CELLS = 16384
"""Largest map side in map cells (``hide.agents.external_maps``' own range)."""
MAP_MIN_RESOLUTION = 1.0e-6
"""Smallest map resolution accepted (metres per map cell): a micrometre."""
MAP_MAX_COORD = 1.0e9
"""Largest map-frame coordinate accepted (metres), for origins, poses and goals on maps."""
MapSide = Annotated[int, Field(ge=1, le=MAP_MAX_SIDE_CELLS, description="map cells")]
MapResolution = Annotated[float, Field(ge=MAP_MIN_RESOLUTION, le=1.0e4, allow_inf_nan=False,
                                       description="metres per map cell")]
MapCoord = Annotated[float, Field(ge=-MAP_MAX_COORD, le=MAP_MAX_COORD, allow_inf_nan=False)]
Quaternion = Annotated[float, Field(ge=-1.0, le=1.0, allow_inf_nan=False)]
MapXY = Annotated[list[MapCoord], Field(min_length=2, max_length=2, description="map-frame [x, y] in metres")]


class _RosPart(BaseModel):
    # Strict numbers like _Strict, but fields this server does not read (a ROS message's header,
    # map_load_time, ...) are ignored rather than refused: real OccupancyGrid JSON carries them.
    model_config = ConfigDict(extra="ignore", allow_inf_nan=False, strict=True)


class MapPoint(_RosPart):
    x: MapCoord = 0.0
    y: MapCoord = 0.0
    z: MapCoord = 0.0


class MapQuaternion(_RosPart):
    x: Quaternion = 0.0
    y: Quaternion = 0.0
    z: Quaternion = 0.0
    w: Quaternion = 1.0


class MapPose(_RosPart):
    """``geometry_msgs/Pose``: the map origin (its yaw must be 0)."""

    position: MapPoint = Field(default_factory=MapPoint)
    orientation: MapQuaternion = Field(default_factory=MapQuaternion)


def _origin_kind(value: Any) -> str:
    return "ros_pose" if isinstance(value, dict) else "ros_xy"


MapOrigin = Annotated[
    Annotated[MapPose, Tag("ros_pose")]
    | Annotated[list[MapCoord], Field(min_length=2, max_length=3, description="[x, y(, yaw)]"), Tag("ros_xy")],
    Discriminator(_origin_kind)]


class MapInfo(_RosPart):
    """``nav_msgs/MapMetaData``."""

    resolution: MapResolution
    width: MapSide
    height: MapSide
    origin: MapOrigin = Field(default_factory=MapPose)


class OccupancyGridMessage(_RosPart):
    """``nav_msgs/OccupancyGrid`` as JSON, nested (``info``) or flat (``resolution``, ``width``, ``height``,
    ``origin`` at the top level)."""

    info: MapInfo | None = None
    resolution: MapResolution | None = None
    width: MapSide | None = None
    height: MapSide | None = None
    origin: MapOrigin | None = None
    data: list[Annotated[int, Field(ge=-1, le=100)]] = Field(
        description="-1 (unknown) or 0..100 per cell, row-major from the south-west cell")

    @model_validator(mode="after")
    def _one_form(self) -> OccupancyGridMessage:
        if self.info is None and (self.resolution is None or self.width is None or self.height is None):
            raise ValueError("an OccupancyGrid needs 'info' {resolution, width, height, origin} or "
                             "resolution, width and height at the top level")
        return self

    @property
    def meta(self) -> MapInfo:
        """The map's metadata, whichever form it came in."""
        if self.info is not None:
            return self.info
        return MapInfo(resolution=self.resolution, width=self.width, height=self.height,  # type: ignore[arg-type]
                       origin=self.origin if self.origin is not None else MapPose())

    def as_dict(self) -> dict[str, Any]:
        """The flat dict :func:`hide.agents.external_maps.occupancy_grid_from_dict` reads (``data`` not copied)."""
        meta = self.meta
        origin = meta.origin
        if isinstance(origin, MapPose):
            origin_out: Any = {"position": origin.position.model_dump(), "orientation": origin.orientation.model_dump()}
        else:
            origin_out = list(origin)
        return {"resolution": meta.resolution, "width": meta.width, "height": meta.height, "origin": origin_out,
                "data": self.data}


class MapSubgoalRequest(_Strict):
    """``POST /v1/subgoal/map``: the subgoal on a ROS ``nav_msgs/OccupancyGrid`` map, in the map's frame."""

    planner: Ref = Field("ball", description="planner reference: name, planner/name, name@3 or name@alias")
    occupancy_grid: OccupancyGridMessage = Field(
        description="a nav_msgs/OccupancyGrid as JSON: {info: {resolution, width, height, origin: {position: "
                    "{x, y}}}, data: [-1 | 0..100, row-major from the south-west cell]} (or the flat form with "
                    "resolution, width, height, origin [x, y, yaw] and data at the top level)")
    map_metres_per_pixel: float | None = Field(
        None, ge=MAP_MIN_RESOLUTION, le=1.0e4, allow_inf_nan=False,
        description="map metres one planner pixel covers (a whole number of map cells; default: the planner's "
                    "own metres per pixel, no change of scale); an explicit scale, reported in the answer")
    occupied_at: int = Field(65, ge=0, le=100, description="a cell with occupancy >= this is a wall (ROS: 65)")
    unknown: Literal["wall", "free"] = Field("wall", description="what an unknown cell (-1) counts as")
    pose: MapXY = Field(description="the agent's [x, y] in the map frame (metres)")
    goal: MapXY = Field(description="the goal's [x, y] in the map frame (metres)")


class MapSubgoalResponse(BaseModel):
    subgoal: list[float] = Field(description="[dx, dy] relative to the pose, map metres")
    frame: Literal["relative"] = "relative"
    absolute: list[float] = Field(description="the subgoal in the map frame, metres")
    model: ModelInfo
    planner_grid: list[int] = Field(description="[rows, cols] of the planner's image of the map")
    scale: float = Field(description="planner metres per map metre")


class ScaleInfo(BaseModel):
    """The explicit unit change between the caller's cells and the planner's training cells."""

    request_cell_size: float
    planner_cell_size: float
    factor: float = Field(description="planner metres per caller metre; applied to pose/goal, undone on output")


class SubgoalResponse(BaseModel):
    subgoal: list[float] = Field(description="[dx, dy] relative to the pose, metres")
    frame: Literal["relative"] = "relative"
    absolute: list[float] = Field(description="the subgoal in world [x, y], metres")
    pixel: list[int] = Field(description="[row, col] of the chosen pixel in the planner's image")
    model: ModelInfo
    scale: ScaleInfo
    covariance: list[list[float]] | None = Field(None, description="window covariance in world x/y, m²")
    value_map: list[list[float]] | list[list[list[float]]] | None = Field(
        None, description="value per pixel, north row first (3-D: per voxel, slices of rows)")
    pixels_per_cell: int
    units: str | None = Field(None, description="3-D grids: the units of subgoal, absolute and covariance")


# --------------------------------------------------------------------------------------------------
# subgoal chain (viewer)
# --------------------------------------------------------------------------------------------------
class PlanPathRequest(_Strict):
    """``POST /v1/plan_path``: iterate the planner from ``pose``, jumping to each absolute subgoal."""

    planner: Ref = "ball"
    grid: Grid
    cell_size: CellSize = 4.0
    pose: XY
    goal: XY
    max_steps: int = Field(32, ge=1, le=256, description="planner calls at most")
    tolerance: Annotated[float, Field(gt=0.0, le=1.0e4, allow_inf_nan=False)] | None = Field(
        None, description="goal reached when |goal - pose|∞ ≤ tolerance (default: cell_size / 4, i.e. 1 m "
                          "at 4 m cells, the paper's test)")
    return_value_map: bool = True


class PathStep(BaseModel):
    pose: list[float]
    subgoal: list[float]
    absolute: list[float]
    covariance: list[list[float]]


class PlanPathResponse(BaseModel):
    steps: list[PathStep]
    reached: bool
    stop: Literal["reached", "max_steps", "stalled"]
    model: ModelInfo
    scale: ScaleInfo
    value_map: list[list[float]] | None = None
    pixels_per_cell: int


# --------------------------------------------------------------------------------------------------
# acting
# --------------------------------------------------------------------------------------------------
Observation = Annotated[list[Finite], Field(min_length=1, max_length=MAX_OBSERVATION,
                                            description="the body's proprioceptive observation")]


class SessionRequest(_Strict):
    """``POST /v1/sessions``: bind a composed agent to a maze for a run of ``/v1/act`` calls."""

    agent: Ref = Field(description="composed agent reference, e.g. agent/ball-ball or ball-ball@2")
    grid: Grid
    cell_size: CellSize = 4.0


class SessionResponse(BaseModel):
    session: str
    expires_in: float = Field(description="seconds of inactivity after which the session is dropped")
    agent: ModelInfo
    horizon: int = Field(description="H: primitive steps per subgoal before a forced re-plan")
    observation_dim: int
    action_dim: int


class ActRequest(_Strict):
    """``POST /v1/act``: with ``session`` (stateful) or with ``agent`` + ``grid`` (stateless, plans every call)."""

    session: Annotated[str, StringConstraints(min_length=1, max_length=MAX_SESSION_TOKEN)] | None = Field(
        None, description="a session id; with several workers a signed token: send the one the last act returned")
    agent: Ref | None = None
    grid: Grid | None = None
    cell_size: CellSize = 4.0
    observation: Observation
    position: XY = Field(description="the body's world [x, y] (the achieved goal)")
    goal: XY


class ActResponse(BaseModel):
    action: list[float]
    subgoal: list[float] = Field(description="the current subgoal, world [x, y] (absolute)")
    subgoal_relative: list[float] = Field(description="the current subgoal relative to position")
    replanned: bool = Field(description="whether the planner chose a new subgoal on this call")
    steps: int = Field(description="actions taken in this session (1 for stateless calls)")
    session: str | None = None
    expires_in: float | None = None


# --------------------------------------------------------------------------------------------------
# registry
# --------------------------------------------------------------------------------------------------
class PublishRequest(_Strict):
    """``POST /v1/models/{kind}/{name}``: a manifest and the base64 of ``model.safetensors``."""

    manifest: dict[str, Any] = Field(description="the artifact's manifest.json (its sha256 must match the weights)")
    weights_b64: Annotated[str, StringConstraints(min_length=1)] = Field(
        description="standard base64 of model.safetensors")


class PublishResponse(BaseModel):
    ref: str
    kind: str
    name: str
    version: int
    sha256: str

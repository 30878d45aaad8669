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

from pydantic import BaseModel, ConfigDict, Discriminator, Field, StringConstraints, Tag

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
GRID_TAGS = ("maze", "voxels")
"""The members of a request's ``grid`` union; :func:`hide.server.errors.validation_error` leaves them out of
field names."""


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


class MapSubgoalRequest(_Strict):
    """``POST /v1/subgoal/map``: the subgoal on a ROS ``nav_msgs/OccupancyGrid`` map, in the map's frame."""

    planner: Ref = Field("ball", description="planner reference: name, planner/name, name@3 or name@alias")
    occupancy_grid: dict[str, Any] = Field(
        description="a nav_msgs/OccupancyGrid as JSON: {info: {resolution, width, height, origin: {position: "
                    "{x, y}}}, data: [-1 | 0..100, row-major from the south-west cell]} (or the flat form with "
                    "resolution, width, height, origin [x, y, yaw] and data at the top level)")
    map_metres_per_pixel: float | None = Field(
        None, gt=0.0, le=1.0e4, allow_inf_nan=False,
        description="map metres one planner pixel covers (a whole number of map cells; default: the planner's "
                    "own metres per pixel, no change of scale); an explicit scale, reported in the answer")
    occupied_at: int = Field(65, ge=0, le=100, description="a cell with occupancy >= this is a wall (ROS: 65)")
    unknown: Literal["wall", "free"] = Field("wall", description="what an unknown cell (-1) counts as")
    pose: XY = Field(description="the agent's [x, y] in the map frame (metres)")
    goal: XY = Field(description="the goal's [x, y] in the map frame (metres)")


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

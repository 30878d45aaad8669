"""``POST /v1/subgoal`` (contract) and ``POST /v1/plan_path`` (the viewer's chain of subgoals).

Both run the planner's own :meth:`HiDePlanner.plan` — the one planning path — with the server's value-map
cache plugged into its ``value_map`` hook, in the worker pool under the request's time budget.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial
from typing import Any, Literal

import numpy as np
from fastapi import APIRouter
from fastapi.responses import Response

from hide.agents.grid import GridFrame
from hide.artifact import ArtifactError
from hide.server.errors import model_error
from hide.server.models import InputError, LoadedPlanner, ParsedGrid
from hide.server.pool import Deadline
from hide.server.respond import encode_with, finite_list, json_bytes, value_map_json
from hide.server.schemas import (
    ERROR_RESPONSES,
    MapSubgoalRequest,
    MapSubgoalResponse,
    PlanPathRequest,
    PlanPathResponse,
    SubgoalRequest,
    SubgoalResponse,
)
from hide.server.state import ServerState, State

router = APIRouter(tags=["planning"])


def loaded_planner(state: ServerState, ref: str) -> LoadedPlanner:
    """The planner ``ref`` names; 404/422 in the error shape otherwise — also 422 ``planner_needs_state`` for a
    planner that observes the body's proprioception (a flat HRL top level), which these calls do not carry."""
    try:
        lp = state.models.planner(ref)
    except (ArtifactError, OSError) as exc:
        raise model_error(exc, "planner") from exc
    if "proprioception" in lp.observes:
        raise InputError(f"{lp.resolved.ref} observes the body's proprioception, which a subgoal call does not "
                         "carry; run it in a composed agent (/v1/sessions and /v1/act)", "planner",
                         "planner_needs_state")
    return lp


@dataclass
class WorldPlan:
    """One decision in the caller's world and units."""

    absolute: np.ndarray
    pixel: list[int]
    covariance: list[list[float]]
    value_map: np.ndarray


def plan_in_world(state: ServerState, lp: LoadedPlanner, grid: ParsedGrid, cell_size: float, pose: np.ndarray,
                  goal: np.ndarray) -> WorldPlan:
    """``HiDePlanner.plan`` with explicit scaling: the planner sees ``pose·f``, ``goal·f`` on its own cell
    size (``f = planner_cell / cell_size``); the subgoal and covariance come back divided by ``f`` and ``f²``."""
    ppc = lp.pixels_per_cell
    factor = lp.cell_size / cell_size
    frame = GridFrame(grid.n_rows * ppc, grid.n_cols * ppc, lp.cell_size / ppc)
    occ = state.occupancy.get(grid, ppc)
    try:
        res = lp.planner.plan(occ, frame, pose * factor, goal * factor,
                              value_map=state.values.value_map_fn(lp.planner, grid, lp.key))
    except ValueError as exc:  # locate() accepted it in the caller's units; the scaled frame's edge did not
        raise InputError(f"pose {pose.tolist()} or goal {goal.tolist()} lies on the grid's outer edge; move it "
                         f"inside ({exc})", "pose", "outside_grid") from exc
    absolute = np.asarray(finite_list(res.absolute / factor, "subgoal", "pose"))
    cov = [finite_list(row, "covariance", "pose") for row in res.covariance / factor**2]
    return WorldPlan(absolute, [int(res.pixel[0]), int(res.pixel[1])], cov, res.value_map)


def _scale_info(lp: LoadedPlanner, cell_size: float) -> dict[str, float]:
    return {"request_cell_size": float(cell_size), "planner_cell_size": lp.cell_size,
            "factor": lp.cell_size / float(cell_size)}


def _prepare(state: ServerState, req: SubgoalRequest | PlanPathRequest) -> tuple[ParsedGrid, LoadedPlanner]:
    grid = state.grids.get(req.grid)
    grid.locate(req.pose, req.cell_size, "pose")
    grid.locate(req.goal, req.cell_size, "goal")
    lp = loaded_planner(state, req.planner)
    if lp.rank != 2:
        raise InputError(f"{lp.resolved.ref} plans on {lp.rank}-D grids ({lp.units}); this grid is a 2-D maze: "
                         "send slices of voxel rows with an origin", "grid", "rank_mismatch")
    check_scale(lp, req.cell_size)
    return grid, lp


MAX_SCALE = 1.0e6
"""The explicit rescaling between a request's ``cell_size`` and the planner's is at most this factor either way:
beyond it the covariance (scaled by the factor squared) would overflow or vanish."""


def check_scale(lp: LoadedPlanner, cell_size: float) -> None:
    """:class:`InputError` naming ``cell_size`` when it is more than :data:`MAX_SCALE` times the planner's cell
    size, or less than its millionth (``1e-300`` would make ``factor²`` overflow)."""
    factor = lp.cell_size / cell_size
    if not (math.isfinite(factor) and 1.0 / MAX_SCALE <= factor <= MAX_SCALE):
        raise InputError(f"cell_size {cell_size:g} m: {lp.resolved.ref} plans on {lp.cell_size:g} m cells and this "
                         f"server rescales by at most {MAX_SCALE:g} either way, so cell_size must be in "
                         f"[{lp.cell_size / MAX_SCALE:g}, {lp.cell_size * MAX_SCALE:g}] m", "cell_size",
                         "invalid_value")


def is_3d(grid: list[Any]) -> bool:
    """Whether a request's grid is 3-D (slices of rows) rather than a maze (rows)."""
    return isinstance(grid[0], list)


def grid_cells(grid: list[Any]) -> int:
    """Cells (2-D) or voxels (3-D) a request's grid declares (as sent; validated later): the work to plan on it."""
    if is_3d(grid):
        return len(grid) * len(grid[0]) * len(grid[0][0])
    return len(grid) * len(grid[0])


def _subgoal_3d(state: ServerState, req: SubgoalRequest) -> bytes:
    """``/v1/subgoal`` on a 3-D grid: the voxel map in the planner's own units and voxel size."""
    from hide.agents.voxels import VoxelFrame
    from hide.server.models import parse_voxel_grid

    lp = loaded_planner(state, req.planner)
    if lp.rank != 3:
        raise InputError(f"{lp.resolved.ref} plans on 2-D grids (mazes); this grid is 3-D (slices of rows): "
                         "use a 3-D planner such as planner/reacher3d", "grid", "rank_mismatch")
    if req.origin is None:
        raise InputError("a 3-D grid needs origin: the configuration at the lower corner of voxel (0, 0, 0)",
                         "origin", "missing_field")
    if req.cell_sizes is not None and not all(
            math.isclose(a, b, rel_tol=1e-6) for a, b in zip(req.cell_sizes, lp.cell_sizes, strict=True)):
        raise InputError(f"cell_sizes {req.cell_sizes}: {lp.resolved.ref} plans on voxels of {list(lp.cell_sizes)} "
                         f"{lp.units}; resample the grid to that size", "cell_sizes", "cell_size_mismatch")
    grid = parse_voxel_grid(req.grid, state.config.max_voxels)
    frame = VoxelFrame(grid.shape, tuple(req.origin), lp.cell_sizes)
    grid.locate(req.pose, frame, "pose")
    grid.locate(req.goal, frame, "goal")
    pose, goal = np.asarray(req.pose, dtype=np.float64), np.asarray(req.goal, dtype=np.float64)
    try:
        res = lp.planner.plan(grid.occupancy, frame, pose, goal)
    except ValueError as exc:
        raise InputError(f"the planner refused this grid: {exc}", "grid", "invalid_grid") from exc
    absolute = finite_list(res.absolute, "subgoal", "pose")
    out: dict[str, Any] = {
        "subgoal": finite_list(np.asarray(absolute) - pose, "subgoal", "pose"), "frame": "relative",
        "absolute": absolute, "pixel": [int(v) for v in res.pixel], "model": lp.info,
        "scale": {"request_cell_size": lp.cell_size, "planner_cell_size": lp.cell_size, "factor": 1.0},
        "pixels_per_cell": 1, "units": lp.units,
    }
    if req.return_covariance:
        out["covariance"] = [finite_list(row, "covariance", "pose") for row in res.covariance]
    extra = {}
    if req.return_value_map:
        extra["value_map"] = b"[" + b",".join(value_map_json(s) for s in res.value_map) + b"]"
    return encode_with(out, extra)


def _subgoal(state: ServerState, req: SubgoalRequest, _: Deadline) -> bytes:
    if is_3d(req.grid):
        return _subgoal_3d(state, req)
    for name in ("pose", "goal"):
        if len(getattr(req, name)) != 2:
            raise InputError(f"{name} must be [x, y] on a 2-D grid, got {len(getattr(req, name))} numbers", name,
                             "invalid_value")
    for name in ("origin", "cell_sizes"):
        if getattr(req, name) is not None:
            raise InputError(f"{name} is for 3-D grids only; a maze is placed by cell_size", name, "invalid_value")
    grid, lp = _prepare(state, req)
    pose, goal = np.asarray(req.pose, dtype=np.float64), np.asarray(req.goal, dtype=np.float64)
    plan = plan_in_world(state, lp, grid, req.cell_size, pose, goal)
    out: dict[str, Any] = {
        "subgoal": finite_list(plan.absolute - pose, "subgoal", "pose"), "frame": "relative",
        "absolute": [float(v) for v in plan.absolute], "pixel": plan.pixel, "model": lp.info,
        "scale": _scale_info(lp, req.cell_size), "pixels_per_cell": lp.pixels_per_cell,
    }
    if req.return_covariance:
        out["covariance"] = plan.covariance
    return encode_with(out, {"value_map": value_map_json(plan.value_map)} if req.return_value_map else {})


@router.post("/v1/subgoal", response_model=SubgoalResponse, responses=ERROR_RESPONSES)
async def subgoal(req: SubgoalRequest, state: State) -> Response:
    """The planner's next subgoal for ``pose`` toward ``goal`` on ``grid`` (contract)."""
    cells = grid_cells(req.grid)
    if state.may_run_inline(cells) and not is_3d(req.grid) and state.models.planner_in_memory(req.planner):
        return json_bytes(_subgoal(state, req, Deadline(state.config.request_budget_s)))  # small: on the loop
    return json_bytes(await state.run_planning("subgoal", req, partial(_subgoal, state, req), cells))


MAP_MAX_SIDE = 512
"""Planner pixels per side of a map's planner image (``/v1/subgoal/map``): bounds the planning work."""
MAP_MAX_CELLS = 1 << 22
"""Map cells the server may allocate for one map, the planner-pixel padding included (4 Mi cells: ~4 MiB per
boolean image; ``/v1/subgoal/map``). A tiny map with a tiny ``resolution`` would otherwise pad to billions."""
MAP_MAX_BLOCK = 1 << 12
"""Map cells per planner pixel side at most (a planner pixel covering more than 4096 map cells is no map)."""


def check_map_cost(req: MapSubgoalRequest, metres_per_pixel: float) -> int:
    """The map cells planning on ``req``'s map allocates (padding included), computed from its declared numbers
    only, before anything is allocated; :class:`InputError` naming the field when the map or its scale is out of
    bounds (``data`` of the wrong length, more than :data:`MAP_MAX_BLOCK` map cells per planner pixel, more than
    :data:`MAP_MAX_CELLS` cells in all)."""
    msg = req.occupancy_grid
    meta = msg.meta
    where = "occupancy_grid.info" if msg.info is not None else "occupancy_grid"
    if len(msg.data) != meta.width * meta.height:
        raise InputError(f"'data' must be a list of width*height = {meta.width}*{meta.height} = "
                         f"{meta.width * meta.height} values, got {len(msg.data)}", "occupancy_grid",
                         "invalid_map")
    if req.map_metres_per_pixel is not None:
        map_mpp, field_name = req.map_metres_per_pixel, "map_metres_per_pixel"
    else:
        map_mpp, field_name = metres_per_pixel, f"{where}.resolution"
    per_pixel = map_mpp / meta.resolution  # both bounded by the schema: finite, at most 1e4 / 1e-6
    if not math.isfinite(per_pixel) or per_pixel > MAP_MAX_BLOCK:
        raise InputError(f"one planner pixel of {map_mpp:g} map metres would cover {per_pixel:.4g} map cells of "
                         f"{meta.resolution:g} m per side; at most {MAP_MAX_BLOCK} (give a coarser resolution or a "
                         "smaller map_metres_per_pixel)", field_name, "too_much_work")
    k = max(round(per_pixel), 1)
    padded = -(-meta.height // k) * k * (-(-meta.width // k) * k)
    if padded > MAP_MAX_CELLS:
        raise InputError(f"this {meta.height}×{meta.width}-cell map at {k} map cells per planner pixel pads to "
                         f"{padded} cells; this server allows {MAP_MAX_CELLS}", field_name, "too_much_work")
    return padded


def _map_subgoal(state: ServerState, req: MapSubgoalRequest, _: Deadline) -> bytes:
    from hide.agents.external_maps import occupancy_grid_from_dict, planner_grid
    from hide.agents.maze import MazeError

    lp = loaded_planner(state, req.planner)
    metres_per_pixel = lp.cell_size / lp.pixels_per_cell
    check_map_cost(req, metres_per_pixel)
    try:
        occmap = occupancy_grid_from_dict(req.occupancy_grid.as_dict())
        pg = planner_grid(occmap, metres_per_pixel, map_metres_per_pixel=req.map_metres_per_pixel,
                          occupied_at=req.occupied_at, unknown=req.unknown, max_side=MAP_MAX_SIDE)
    except MazeError as exc:
        raise InputError(str(exc), "occupancy_grid", "invalid_map") from exc
    if not bool(pg.occupancy.any()):
        raise InputError("the map has no free cell at this scale (every planner pixel holds an obstacle or an "
                         "unknown cell)", "occupancy_grid", "invalid_map")
    pose, goal = pg.to_grid(req.pose), pg.to_grid(req.goal)
    for name, xy in (("pose", pose), ("goal", goal)):
        if not bool(pg.frame.contains(xy)):
            raise InputError(f"{name} {getattr(req, name)} lies outside the map", name, "outside_grid")
        row, col = (int(v) for v in pg.frame.pixel_index(xy))
        if pg.occupancy[row, col] < 0.5:
            raise InputError(f"{name} {getattr(req, name)} lies on an obstacle (planner pixel row {row}, column "
                             f"{col} of {pg.frame.height}×{pg.frame.width}, from the north-west corner)", name,
                             "inside_wall")
    try:
        res = lp.planner.plan(pg.occupancy, pg.frame, pose, goal)
    except ValueError as exc:
        raise InputError(f"the planner refused this map: {exc}", "occupancy_grid", "invalid_map") from exc
    absolute = np.asarray(finite_list(pg.to_map(res.absolute), "subgoal", "pose"))
    out = {"subgoal": [float(v) for v in absolute - np.asarray(req.pose)], "frame": "relative",
           "absolute": [float(v) for v in absolute], "model": lp.info,
           "planner_grid": [int(pg.frame.height), int(pg.frame.width)], "scale": float(pg.scale)}
    return encode_with(out, {})


@router.post("/v1/subgoal/map", response_model=MapSubgoalResponse, responses=ERROR_RESPONSES)
async def subgoal_on_map(req: MapSubgoalRequest, state: State) -> Response:
    """The planner's next subgoal on a ROS ``nav_msgs/OccupancyGrid`` map (``hide.agents.external_maps``: occupied at
    ``occupied_at``, unknown cells as walls unless ``unknown="free"``), pose, goal and answer in the map frame."""
    cells = len(req.occupancy_grid.data)
    return json_bytes(await state.run_planning("subgoal_map", req, partial(_map_subgoal, state, req), cells))


def _plan_path(state: ServerState, req: PlanPathRequest, deadline: Deadline) -> bytes:
    grid, lp = _prepare(state, req)
    pixels = grid.n_rows * grid.n_cols * lp.pixels_per_cell ** 2
    limit = state.config.max_plan_work
    if req.max_steps * pixels > limit:
        raise InputError(f"max_steps {req.max_steps} on this {grid.n_rows}×{grid.n_cols}-cell grid ({pixels} planner "
                         f"pixels) is {req.max_steps * pixels} pixel-steps; this server allows {limit}, i.e. at most "
                         f"{max(limit // pixels, 0)} steps on this grid", "max_steps", "too_much_work")
    tol = req.tolerance if req.tolerance is not None else req.cell_size / 4
    pose, goal = np.asarray(req.pose, dtype=np.float64), np.asarray(req.goal, dtype=np.float64)
    steps: list[dict[str, Any]] = []
    value_map = None
    stop: Literal["reached", "max_steps", "stalled"] = "max_steps"
    if float(np.max(np.abs(goal - pose))) <= tol:
        stop = "reached"
    else:
        for _ in range(req.max_steps):
            deadline.check()
            plan = plan_in_world(state, lp, grid, req.cell_size, pose, goal)
            if value_map is None and req.return_value_map:
                value_map = value_map_json(plan.value_map)
            steps.append({"pose": [float(v) for v in pose], "subgoal": [float(v) for v in plan.absolute - pose],
                          "absolute": [float(v) for v in plan.absolute], "covariance": plan.covariance})
            moved = float(np.max(np.abs(plan.absolute - pose)))
            pose = plan.absolute
            if float(np.max(np.abs(goal - pose))) <= tol:
                stop = "reached"
                break
            if moved < 1e-9:
                stop = "stalled"
                break
    out = {"steps": steps, "reached": stop == "reached", "stop": stop, "model": lp.info,
           "scale": _scale_info(lp, req.cell_size), "pixels_per_cell": lp.pixels_per_cell}
    return encode_with(out, {"value_map": value_map or b"null"})


@router.post("/v1/plan_path", response_model=PlanPathResponse, responses=ERROR_RESPONSES)
async def plan_path(req: PlanPathRequest, state: State) -> Response:
    """The chain of subgoals from ``pose`` to ``goal``: plan, jump to the absolute subgoal, repeat."""
    return json_bytes(await state.run_planning("plan_path", req, partial(_plan_path, state, req),
                                               len(req.grid) * len(req.grid[0]), req.max_steps))

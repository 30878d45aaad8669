"""Classical planners: planning layers with no learned weights (the baselines every results table shows).

Each is a planner layer like :class:`hide.planners.planner.HiDePlanner` — same ``plan()`` call, same
:class:`~hide.planners.planner.PlanResult`, an :class:`~hide.interface.InterfaceSpec` — so it composes,
evaluates and serves like any planner. Its artifact holds no tensors: the manifest's config is the whole layer.

Methods (:attr:`ClassicalConfig.method`):

* ``shortest_path`` — geodesic distances to the goal pixel on the occupancy grid (8-connected, no corner
  cutting, Dijkstra); the path from the agent's pixel follows them down; the subgoal is the **farthest
  pixel along that path** that is in line of sight (:mod:`hide.planners.visibility`) and within ``radius_px``.
* ``rrt`` — a rapidly-exploring random tree (LaValle 1998) in continuous pixel coordinates from the agent
  to the goal, edges checked against the (optionally grown) obstacles; the subgoal is the farthest tree
  node along the found path within ``radius_px`` and in line of sight. ``margin`` > 0 grows the obstacles
  by that many metres first: the paper's RRT-S, a hand-tuned safety margin. The tree is seeded from the
  config's ``seed`` and the query, so the same call gives the same answer. When no path turns up within
  ``rrt_iterations`` (narrow passages, or a margin that closes them), the subgoal heads straight for the goal,
  as ``direct`` does.
* ``direct`` — no planning: the subgoal is the goal, cut to ``radius_px`` along the straight line (a
  controller-reach cut; the "no planner" baseline).

The paper's RRT+LL re-plans once; ours re-plans at every subgoal, like every layer here (from the current
position, so a controller that drifts is not sent back to its old path).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numba
import numpy as np
from torch import nn

from hide.agents.grid import GridFrame, check_plan_call, grow_obstacles
from hide.configs import config_from_dict
from hide.interface import GridSpec, InterfaceSpec, SubgoalSpec, TensorSpec
from hide.planners.planner import PlanResult
from hide.planners.visibility import visible_from

Method = Literal["shortest_path", "rrt", "direct"]
METHODS: tuple[str, ...] = ("shortest_path", "rrt", "direct")
_SQRT2 = math.sqrt(2.0)


@dataclass(frozen=True)
class ClassicalConfig:
    """Everything that defines a classical planner (it has no weights)."""

    method: Method = "shortest_path"
    radius_px: float = 12.0
    """Farthest subgoal distance from the agent (pixels)."""
    margin: float = 0.0
    """Metres by which obstacles are grown before planning (RRT-S: the hand-tuned safety margin)."""
    line_of_sight: bool = True
    """The subgoal must be in line of sight (the controllers below are obstacle-blind)."""
    clearance: float = 0.45
    """Half width (px) of the corridor a line of sight needs (as :class:`~hide.planners.planner.PlannerConfig`)."""
    rrt_iterations: int = 4000
    rrt_step_px: float = 2.0
    rrt_goal_bias: float = 0.1
    seed: int = 0
    cell_size: float = 4.0
    pixels_per_cell: int = 4
    subgoal_threshold: float = 0.5
    horizon: int = 40
    body: str = "any"
    """Classical planners were trained on no body."""

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, got {self.method!r}")
        for name in ("radius_px", "rrt_step_px", "cell_size", "subgoal_threshold"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        if not (math.isfinite(self.margin) and 0 <= self.margin <= 100):
            raise ValueError(f"margin must be in [0, 100] metres, got {self.margin!r}")
        if not (isinstance(self.rrt_iterations, int) and 1 <= self.rrt_iterations <= 100_000):
            raise ValueError(f"rrt_iterations must be an integer in [1, 100000], got {self.rrt_iterations!r}")
        if not 0.0 <= self.rrt_goal_bias <= 1.0:
            raise ValueError(f"rrt_goal_bias must be in [0, 1], got {self.rrt_goal_bias!r}")
        if not (isinstance(self.pixels_per_cell, int) and 1 <= self.pixels_per_cell <= 64):
            raise ValueError(f"pixels_per_cell must be an integer in [1, 64], got {self.pixels_per_cell!r}")
        if not (isinstance(self.horizon, int) and self.horizon >= 1):
            raise ValueError(f"horizon must be an integer >= 1, got {self.horizon!r}")

    @property
    def metres_per_pixel(self) -> float:
        return self.cell_size / self.pixels_per_cell

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ClassicalConfig:
        """Rebuild from :meth:`to_dict`; unknown keys raise ``ValueError`` naming them."""
        return config_from_dict(cls, data)


# --- geodesic distances -----------------------------------------------------------------------------

_NEIGHBOURS = ((-1, 0, 1.0), (1, 0, 1.0), (0, -1, 1.0), (0, 1, 1.0),
               (-1, -1, _SQRT2), (-1, 1, _SQRT2), (1, -1, _SQRT2), (1, 1, _SQRT2))


def geodesic_distance(free: np.ndarray, goal: tuple[int, int]) -> np.ndarray:
    """(H, W) path length (pixels) from every pixel to ``goal`` over free pixels, 8-connected, diagonal moves
    only where both orthogonal neighbours are free (no corner cutting); ``inf`` where unreachable."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    h, w = free.shape
    index = np.arange(h * w).reshape(h, w)
    rows, cols, weights = [], [], []
    for dr, dc, cost in _NEIGHBOURS:
        r0, r1 = max(0, -dr), h - max(0, dr)
        c0, c1 = max(0, -dc), w - max(0, dc)
        ok = free[r0:r1, c0:c1] & free[r0 + dr:r1 + dr, c0 + dc:c1 + dc]
        if dr and dc:  # diagonal: both orthogonal neighbours must be free
            ok &= free[r0 + dr:r1 + dr, c0:c1] & free[r0:r1, c0 + dc:c1 + dc]
        src = index[r0:r1, c0:c1][ok]
        rows.append(src)
        cols.append(index[r0 + dr:r1 + dr, c0 + dc:c1 + dc][ok])
        weights.append(np.full(src.size, cost))
    graph = coo_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
                       shape=(h * w, h * w)).tocsr()
    dist = dijkstra(graph, directed=False, indices=int(index[goal]))
    return dist.reshape(h, w)


def descend(dist: np.ndarray, free: np.ndarray, start: tuple[int, int], limit: int = 100_000) -> list[tuple[int, int]]:
    """The pixel path from ``start`` down the distance field to its zero (the goal), start included."""
    h, w = dist.shape
    path = [start]
    r, c = start
    for _ in range(limit):
        if dist[r, c] == 0:
            break
        best, best_d = None, dist[r, c]
        for dr, dc, cost in _NEIGHBOURS:
            rr, cc = r + dr, c + dc
            if not (0 <= rr < h and 0 <= cc < w and free[rr, cc]):
                continue
            if dr and dc and not (free[r + dr, c] and free[r, c + dc]):
                continue
            if dist[rr, cc] + cost <= dist[r, c] + 1e-9 and dist[rr, cc] < best_d:
                best, best_d = (rr, cc), dist[rr, cc]
        if best is None:
            break
        r, c = best
        path.append(best)
    return path


# --- RRT --------------------------------------------------------------------------------------------

def _segment_free(free: np.ndarray, a: np.ndarray, b: np.ndarray, clearance: float = 0.0,
                  step: float = 0.25) -> bool:
    """Whether the straight segment between continuous pixel points ``a`` and ``b``, thickened by
    ``clearance`` pixels on both sides (as the line-of-sight test), stays on free pixels.

    Samples ``n + 1 = ceil(length / step) + 1`` points evenly along the centre line and along the two lines
    ``clearance`` to either side, and tests the pixel under each (compiled: the RRT's collision check, called
    ~10⁵ times per evaluation; the arithmetic is NumPy's ``linspace``'s, so results equal
    :func:`_segment_free_numpy`, which the tests hold it to)."""
    return bool(_segment_free_kernel(free, float(a[0]), float(a[1]), float(b[0]), float(b[1]), float(clearance),
                                     float(step)))


@numba.njit(cache=True, nogil=True)
def _segment_free_kernel(free: np.ndarray, a0: float, a1: float, b0: float, b1: float, clearance: float,
                         step: float) -> bool:  # pragma: no cover - compiled
    d0, d1 = b0 - a0, b1 - a1
    length = np.hypot(d0, d1)
    n = max(1, int(math.ceil(length / step)))
    inc = 1.0 / n
    if length > 0:
        n0, n1 = -d1 / length, d0 / length
    else:
        n0, n1 = 0.0, 0.0
    h, w = free.shape
    for side in (-1.0, 0.0, 1.0):
        off = side * clearance
        o0, o1 = off * n0, off * n1
        for i in range(n + 1):
            t = 1.0 if i == n else i * inc + 0.0
            r = math.floor((a0 + t * d0) + o0)
            c = math.floor((a1 + t * d1) + o1)
            if r < 0 or r >= h or c < 0 or c >= w or not free[int(r), int(c)]:
                return False
    return True


def _segment_free_numpy(free: np.ndarray, a: np.ndarray, b: np.ndarray, clearance: float = 0.0,
                        step: float = 0.25) -> bool:
    """The reference of :func:`_segment_free` in plain NumPy (kept for the equality test)."""
    delta = b - a
    length = float(np.hypot(*delta))
    n = max(1, int(math.ceil(length / step)))
    t = np.linspace(0.0, 1.0, n + 1)[:, None]
    centre = a + t * delta
    normal = np.array([-delta[1], delta[0]]) / length if length > 0 else np.zeros(2)
    pts = np.floor(np.concatenate([centre + s * clearance * normal for s in (-1.0, 0.0, 1.0)])).astype(np.int64)
    h, w = free.shape
    if (pts[:, 0] < 0).any() or (pts[:, 0] >= h).any() or (pts[:, 1] < 0).any() or (pts[:, 1] >= w).any():
        return False
    return bool(free[pts[:, 0], pts[:, 1]].all())


def rrt_path(free: np.ndarray, start: np.ndarray, goal: np.ndarray, rng: np.random.Generator,
             iterations: int, step: float, goal_bias: float, clearance: float = 0.0) -> list[np.ndarray] | None:
    """A collision-free path of continuous pixel points from ``start`` to ``goal`` found by RRT, or None;
    edges keep ``clearance`` pixels from walls where they can (the start's own edge is exempt: a body may
    stand closer than that)."""
    if _segment_free(free, start, goal, clearance):
        return [start, goal]
    cells = np.argwhere(free)
    nodes = np.empty((iterations + 2, 2))
    parent = np.full(iterations + 2, -1, dtype=np.int64)
    nodes[0], count = start, 1
    for _ in range(iterations):
        if rng.random() < goal_bias:
            target = goal
        else:
            target = cells[rng.integers(len(cells))] + rng.random(2)
        d = np.hypot(*(nodes[:count] - target).T)
        near = int(np.argmin(d))
        direction = target - nodes[near]
        dist = float(d[near])
        new = target if dist <= step else nodes[near] + direction * (step / dist)
        if not _segment_free(free, nodes[near], new, clearance if near else 0.0):
            continue
        nodes[count], parent[count] = new, near
        count += 1
        if np.hypot(*(new - goal)) <= step and _segment_free(free, new, goal, clearance):
            nodes[count], parent[count] = goal, count - 1
            path, k = [], count
            while k >= 0:
                path.append(nodes[k].copy())
                k = int(parent[k])
            return path[::-1]
    return None


# --- the layer --------------------------------------------------------------------------------------

class ClassicalPlanner(nn.Module):
    """A planning layer without weights (see the module docstring)."""

    LAYER_TYPE = "hide.planner.classical"

    def __init__(self, config: ClassicalConfig | None = None) -> None:
        super().__init__()
        self.config = config or ClassicalConfig()

    def plan(self, occupancy: np.ndarray, frame: GridFrame, pos_xy: np.ndarray, goal_xy: np.ndarray, *,
             value_map: Any = None) -> PlanResult:
        """One decision for world positions (m); the same call and result as ``HiDePlanner.plan``
        (``value_map``, the learned planners' value-map cache hook, is accepted and unused: a classical planner
        has no value network; its distance field costs one Dijkstra, ~ms on a 128 × 128 grid)."""
        c = self.config
        occ, pos_xy, goal_xy = check_plan_call(occupancy, frame, pos_xy, goal_xy, c.metres_per_pixel)
        if c.margin:
            grown = grow_obstacles(occ, c.margin / frame.metres_per_pixel)
            occ = grown if (grown > 0.5).any() else occ
        free = occ > 0.5
        pos_rc = frame.world_to_pixel(pos_xy)
        own = _nearest_free_pixel(free, frame.pixel_index(pos_xy), pos_rc)
        goal_px = _nearest_free_pixel(free, frame.pixel_index(goal_xy), frame.world_to_pixel(goal_xy))
        reach = self._reachable(free, own, pos_rc)
        value = np.zeros(free.shape)
        if c.method == "direct":
            target = self._direct(frame, pos_xy, goal_xy)
            pix = frame.pixel_index(target)
            return self._result(frame, pos_xy, target, pix, value, reach.astype(np.float32))
        if c.method == "shortest_path":
            dist = geodesic_distance(free, goal_px)
            finite = np.isfinite(dist)
            if finite.any():
                value = np.where(finite, -dist / max(float(dist[finite].max()), 1.0), -1.0)
            path = descend(dist, free, own) if np.isfinite(dist[own]) else [own]
            points = [np.asarray(p, dtype=np.float64) + 0.5 for p in path]
        else:
            rng = np.random.default_rng(self._query_seed(occ, own, goal_px))
            found = rrt_path(free, np.asarray(own, np.float64) + 0.5, np.asarray(goal_px, np.float64) + 0.5, rng,
                             c.rrt_iterations, c.rrt_step_px, c.rrt_goal_bias,
                             c.clearance if c.line_of_sight else 0.0)
            if found is None:  # no path within the iterations: head straight for the goal (cut to the radius)
                target = self._direct(frame, pos_xy, goal_xy)
                return self._result(frame, pos_xy, target, frame.pixel_index(target), value, reach.astype(np.float32))
            points = found
        pix = self._farthest_on_path(points, reach, own, pos_rc)
        target = frame.pixel_center(pix)
        return self._result(frame, pos_xy, target, pix, value, reach.astype(np.float32))

    # ---- pieces ------------------------------------------------------------------------------------

    def _reachable(self, free: np.ndarray, own: tuple[int, int], pos_rc: np.ndarray) -> np.ndarray:
        """Pixels a subgoal may be put on: within ``radius_px`` and (if enabled) in line of sight."""
        h, w = free.shape
        rr, cc = np.mgrid[0:h, 0:w]
        near = np.hypot(rr + 0.5 - pos_rc[0], cc + 0.5 - pos_rc[1]) <= self.config.radius_px
        if self.config.line_of_sight:
            near &= visible_from(free.astype(np.float32), own, self.config.clearance)
        return near & free

    def _farthest_on_path(self, points: list[np.ndarray], reach: np.ndarray, own: tuple[int, int],
                          pos_rc: np.ndarray) -> np.ndarray:
        """The farthest point along the (densely resampled) path whose pixel is reachable, scanning until the
        path leaves ``radius_px``; if none is, the first path pixel other than the agent's own (never the
        agent's own pixel while a path goes on: that would send it nowhere, again and again)."""
        own_px = np.asarray(own, dtype=np.int64)
        best, first = None, None
        h, w = reach.shape
        for a, b in zip(points[:-1], points[1:], strict=False):
            n = max(1, int(math.ceil(float(np.hypot(*(b - a))) / 0.5)))
            for t in np.linspace(0.0, 1.0, n + 1)[1:]:
                q = a + t * (b - a)
                if np.hypot(*(q - pos_rc)) > self.config.radius_px:
                    return best if best is not None else (first if first is not None else own_px)
                p = np.clip(np.floor(q).astype(np.int64), 0, [h - 1, w - 1])
                if first is None and not np.array_equal(p, own_px):
                    first = p
                if reach[p[0], p[1]]:
                    best = p
        return best if best is not None else (first if first is not None else own_px)

    def _direct(self, frame: GridFrame, pos_xy: np.ndarray, goal_xy: np.ndarray) -> np.ndarray:
        radius_m = self.config.radius_px * frame.metres_per_pixel
        delta = goal_xy - pos_xy
        distance = float(np.linalg.norm(delta))
        return goal_xy if distance <= radius_m else pos_xy + delta * (radius_m / distance)

    def _query_seed(self, occ: np.ndarray, own: tuple[int, int], goal: tuple[int, int]) -> int:
        digest = hashlib.blake2b(occ.tobytes(), digest_size=8)
        digest.update(np.asarray([*occ.shape, *own, *goal, self.config.seed], dtype=np.int64).tobytes())
        return int.from_bytes(digest.digest(), "little")

    def _result(self, frame: GridFrame, pos_xy: np.ndarray, target: np.ndarray, pix: np.ndarray,
                value: np.ndarray, mask: np.ndarray) -> PlanResult:
        relative = np.asarray(target, np.float64) - pos_xy
        return PlanResult(subgoal=relative, frame="relative", relative=relative,
                          absolute=np.asarray(target, np.float64), pixel=(int(pix[0]), int(pix[1])),
                          covariance=np.zeros((2, 2)), covariance_px=np.zeros((2, 2)),
                          value_map=value.astype(np.float32), mask=mask, q=0.0)

    # ---- interface ---------------------------------------------------------------------------------

    def interface(self) -> InterfaceSpec:
        c = self.config
        bound = (c.radius_px + 1.0) * c.metres_per_pixel
        return InterfaceSpec(
            kind="planner", body=c.body,
            subgoal=SubgoalSpec(dims=("x", "y"), frame="relative", units="m",
                                bounds=((-bound, bound), (-bound, bound)), threshold=c.subgoal_threshold),
            inputs=(TensorSpec("grid", (-1, -1), "float32", "occupancy, 1 free / 0 wall, row 0 = north"),
                    TensorSpec("pose", (2,), "float32", "agent world xy (m)"),
                    TensorSpec("goal", (2,), "float32", "goal world xy (m)")),
            outputs=(TensorSpec("subgoal", (2,), "float32", "relative subgoal xy (m)"),),
            grid=GridSpec(cell_size=c.cell_size, pixels_per_cell=c.pixels_per_cell),
            horizon=c.horizon,
            extra={"method": c.method, "learned": False, "reach_px": c.radius_px, "margin_m": c.margin,
                   "line_of_sight": c.line_of_sight, "subgoal_point": "pixel centre"},
        )


def _nearest_free_pixel(free: np.ndarray, pix: np.ndarray, pos_rc: np.ndarray) -> tuple[int, int]:
    """``pix`` if free, else the free pixel whose centre is nearest ``pos_rc`` (a body pressed against a wall
    sits a little inside a wall pixel; a grown margin can cover the start)."""
    r, c = int(pix[0]), int(pix[1])
    if free[r, c]:
        return r, c
    cells = np.argwhere(free)
    if not len(cells):
        return r, c
    k = int(np.argmin(np.hypot(cells[:, 0] + 0.5 - pos_rc[0], cells[:, 1] + 0.5 - pos_rc[1])))
    return int(cells[k, 0]), int(cells[k, 1])

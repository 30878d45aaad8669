"""Classical 3-D planners (no weights): the baselines of the 3-D planning task.

Layers like :class:`hide.planners.planner3d.HiDePlanner3D` — same ``plan()`` call on a voxel grid, same
:class:`~hide.planners.planner.PlanResult`, a rank-3 :class:`~hide.interface.InterfaceSpec`; the config is
the whole layer (sealed in the weights file's metadata as for :mod:`hide.planners.classical`).

* ``shortest_path`` — geodesic distances to the goal voxel over free voxels, **26-connected** (step cost the
  Euclidean length of the step in voxels; a diagonal step only where every voxel of its unit cube is free, the
  3-D "no corner cutting"), Dijkstra (``scipy.sparse.csgraph``). The path from the agent's voxel follows the
  distances down; the subgoal is the **farthest point on that path within the controller's reach**
  (``reach_vox`` per axis) **whose straight segment from the agent is collision-free**
  (:func:`hide.agents.voxels.segments_free`), i.e. the classical "shortest path + line-of-sight shortcut".
* ``direct`` — no planner: the subgoal is the goal, cut to ``reach_vox`` along the straight line.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np
from torch import nn

from hide.agents.bodies.reacher3 import GRID_CELL_SIZES
from hide.agents.voxels import VoxelFrame, check_voxel_plan_call, nearest_free_voxel, segments_free
from hide.configs import config_from_dict
from hide.interface import GridSpec, InterfaceSpec, SubgoalSpec, TensorSpec
from hide.planners.planner import PlanResult
from hide.planners.planner3d import JOINT_DIMS, VOXEL_GRID_DOC

Method3D = Literal["shortest_path", "direct"]
METHODS_3D = ("shortest_path", "direct")
_STEPS = [s for s in itertools.product((-1, 0, 1), repeat=3) if any(s)]


@dataclass(frozen=True)
class Classical3DConfig:
    """Everything that defines a classical 3-D planner."""

    method: Method3D = "shortest_path"
    reach_vox: float = 3.0
    """Farthest subgoal from the agent, in voxels along any axis (the controller's reach)."""
    cell_sizes: tuple[float, float, float] = GRID_CELL_SIZES  # type: ignore[assignment]
    units: str = "rad"
    subgoal_threshold: float = 0.15
    horizon: int = 40
    body: str = "any"

    def __post_init__(self) -> None:
        if self.method not in METHODS_3D:
            raise ValueError(f"method must be one of {', '.join(METHODS_3D)}, got {self.method!r}")
        reach = self.reach_vox
        if not (isinstance(reach, (int, float)) and math.isfinite(reach) and 0.5 <= reach <= 64):
            raise ValueError(f"reach_vox must be a number in [0.5, 64], got {self.reach_vox!r}")
        sizes = tuple(float(v) for v in self.cell_sizes)
        if len(sizes) != 3 or not all(math.isfinite(v) and v > 0 for v in sizes):
            raise ValueError(f"cell_sizes must be 3 positive finite numbers, got {self.cell_sizes!r}")
        object.__setattr__(self, "cell_sizes", sizes)
        if not (isinstance(self.horizon, int) and self.horizon >= 1):
            raise ValueError(f"horizon must be an integer >= 1, got {self.horizon!r}")

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "cell_sizes": list(self.cell_sizes)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Classical3DConfig:
        data = dict(data)
        if isinstance(data.get("cell_sizes"), list):
            data["cell_sizes"] = tuple(data["cell_sizes"])
        return config_from_dict(cls, data)


def voxel_graph(free: np.ndarray) -> Any:
    """The sparse graph (CSR, N × N) of free voxels: 26-connected, edge length the step's Euclidean length in
    voxels, a diagonal step only where every voxel of its unit cube is free (the 3-D "no corner cutting")."""
    from scipy.sparse import coo_matrix

    shape = free.shape
    index = np.arange(free.size).reshape(shape)
    rows, cols, weights = [], [], []
    for step in _STEPS:
        src_sl = tuple(slice(max(0, -s), n - max(0, s)) for s, n in zip(step, shape, strict=True))
        ok = free[src_sl].copy()
        for sub in itertools.product(*[(0, s) if s else (0,) for s in step]):
            if any(sub):
                sl = tuple(slice(a.start + o, a.stop + o) for a, o in zip(src_sl, sub, strict=True))
                ok &= free[sl]
        dst_sl = tuple(slice(a.start + s, a.stop + s) for a, s in zip(src_sl, step, strict=True))
        src = index[src_sl][ok]
        rows.append(src)
        cols.append(index[dst_sl][ok])
        weights.append(np.full(src.size, math.sqrt(sum(s * s for s in step))))
    return coo_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(free.size, free.size)).tocsr()


def geodesic_distance_3d(free: np.ndarray, goal: tuple[int, int, int]) -> np.ndarray:
    """(D, H, W) path length (voxels) to ``goal`` over :func:`voxel_graph`; ``inf`` where unreachable."""
    from scipy.sparse.csgraph import dijkstra

    index = int(np.ravel_multi_index(goal, free.shape))
    return dijkstra(voxel_graph(free), directed=False, indices=index).reshape(free.shape)


def descend_3d(dist: np.ndarray, start: tuple[int, int, int], limit: int = 100_000) -> list[np.ndarray]:
    """The voxel path from ``start`` down the distance field to the goal (start included)."""
    shape = np.asarray(dist.shape)
    path = [np.asarray(start, dtype=np.int64)]
    cur = path[0]
    for _ in range(limit):
        if dist[tuple(cur)] == 0:
            break
        nbrs = cur + np.asarray(_STEPS)
        nbrs = nbrs[np.all((nbrs >= 0) & (nbrs < shape), axis=1)]
        d = dist[nbrs[:, 0], nbrs[:, 1], nbrs[:, 2]]
        k = int(np.argmin(d))
        if not d[k] < dist[tuple(cur)]:
            break
        cur = nbrs[k]
        path.append(cur)
    return path


class ClassicalPlanner3D(nn.Module):
    """A 3-D planning layer without weights (see the module docstring)."""

    LAYER_TYPE = "hide.planner.classical3d"

    def __init__(self, config: Classical3DConfig | None = None) -> None:
        super().__init__()
        self.config = config or Classical3DConfig()

    def plan(self, occupancy: np.ndarray, frame: VoxelFrame, pos: np.ndarray, goal: np.ndarray, *,
             value_map: Any = None) -> PlanResult:
        """One decision (the call of :meth:`HiDePlanner3D.plan`; ``value_map`` is accepted and unused)."""
        c = self.config
        occ, pos, goal = check_voxel_plan_call(occupancy, frame, pos, goal, c.cell_sizes)
        free = occ > 0.5
        pos_v, goal_v = frame.to_voxel(pos), frame.to_voxel(goal)
        value = np.zeros(free.shape, dtype=np.float32)
        if c.method == "direct":
            return self._result(frame, pos, self._cut(frame, pos_v, goal_v, goal), value)
        own = nearest_free_voxel(free, frame.voxel_index(pos), pos_v)
        goal_idx = nearest_free_voxel(free, frame.voxel_index(goal), goal_v)
        dist = geodesic_distance_3d(free, tuple(goal_idx))
        finite = np.isfinite(dist)
        value = np.where(finite, -dist / max(float(dist[finite].max()), 1.0), -1.0).astype(np.float32)
        if not np.isfinite(dist[tuple(own)]):  # no path: head straight for the goal, cut to the reach
            return self._result(frame, pos, self._cut(frame, pos_v, goal_v, goal), value)
        path = [p + 0.5 for p in descend_3d(dist, tuple(own))]
        path[-1] = goal_v  # the last point is the goal itself, not its voxel's centre
        target = self._farthest_on_path(free, pos_v, path)
        absolute = goal if np.allclose(target, goal_v) else frame.from_voxel(target)
        return self._result(frame, pos, absolute, value)

    def _cut(self, frame: VoxelFrame, pos_v: np.ndarray, goal_v: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """The goal, or the point ``reach_vox`` (∞-norm, voxels) along the straight line to it."""
        delta = goal_v - pos_v
        span = float(np.abs(delta).max())
        if span <= self.config.reach_vox:
            return goal
        return frame.from_voxel(pos_v + delta * (self.config.reach_vox / span))

    def _farthest_on_path(self, free: np.ndarray, pos_v: np.ndarray, path: list[np.ndarray]) -> np.ndarray:
        """The farthest point of the (resampled) path within ``reach_vox`` whose segment from the agent is free;
        the path's first point after the agent's own voxel if none is."""
        pts = [path[0]]
        for a, b in zip(path[:-1], path[1:], strict=False):
            n = max(1, int(math.ceil(float(np.abs(b - a).max()) / 0.5)))
            pts.extend(a + t * (b - a) for t in np.linspace(0, 1, n + 1)[1:])
        pts_arr = np.asarray(pts)
        within = np.abs(pts_arr - pos_v).max(axis=1) <= self.config.reach_vox
        # only the prefix of the path inside the reach counts (the path may come back into reach later)
        stop = int(np.argmin(within)) if not within.all() else len(pts_arr)
        prefix = pts_arr[:max(stop, 1)]
        ok = segments_free(free, pos_v, prefix)
        if ok[1:].any():
            return prefix[1:][np.flatnonzero(ok[1:])[-1]]
        return pts_arr[min(1, len(pts_arr) - 1)]

    def _result(self, frame: VoxelFrame, pos: np.ndarray, absolute: np.ndarray, value: np.ndarray) -> PlanResult:
        absolute = np.asarray(absolute, dtype=np.float64)
        relative = absolute - pos
        vox = np.clip(frame.voxel_index(absolute), 0, np.asarray(frame.shape) - 1)
        return PlanResult(subgoal=relative, frame="relative", relative=relative, absolute=absolute,
                          pixel=tuple(int(v) for v in vox),  # type: ignore[arg-type]
                          covariance=np.zeros((3, 3)), covariance_px=np.zeros((3, 3)), value_map=value,
                          mask=np.zeros_like(value), q=0.0)

    def interface(self) -> InterfaceSpec:
        c = self.config
        bounds = tuple((-(c.reach_vox + 1) * s, (c.reach_vox + 1) * s) for s in c.cell_sizes)
        return InterfaceSpec(
            kind="planner", body=c.body,
            subgoal=SubgoalSpec(dims=JOINT_DIMS, frame="relative", units=c.units, bounds=bounds,
                                threshold=c.subgoal_threshold),
            inputs=(TensorSpec("grid", (-1, -1, -1), "float32", VOXEL_GRID_DOC),
                    TensorSpec("pose", (3,), "float32", f"agent configuration ({c.units})"),
                    TensorSpec("goal", (3,), "float32", f"goal configuration ({c.units})")),
            outputs=(TensorSpec("subgoal", (3,), "float32", f"relative subgoal ({c.units})"),),
            grid=GridSpec(cell_size=c.cell_sizes[0], pixels_per_cell=1, rank=3, cell_sizes=c.cell_sizes,
                          units=c.units),
            horizon=c.horizon,
            extra={"method": c.method, "learned": False, "reach_vox": c.reach_vox, "subgoal_point": "on the path"},
        )

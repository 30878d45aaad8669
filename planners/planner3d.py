"""HiDePlanner3D: voxel grid + goal configuration → 3-D MVProp value map → 3-D Gaussian window → subgoal.

The 3-D planning layer of the paper's "Representation of Priors and 3D-Planning": the grid is a map of the
configuration space (for the 3-DoF reacher, joint angles in radians, occupied where the arm would collide),
the value map comes from :class:`hide.planners.mvprop3d.MVProp3D`, the window is
:class:`hide.planners.window3d.AttentionWindow3D` (full 3×3 covariance, eq. 5) times a straight-segment line of
sight (:func:`hide.agents.voxels.segments_free`), and

    Q(s, a) = H · (m(a) · (1 + V(a)) − 1)          over voxels a,

the argmax voxel's **centre** is the subgoal, returned relative to the agent (paper eq. 6). It has the same
layer protocol and ``plan()`` call as the 2-D :class:`hide.planners.planner.HiDePlanner`, with a
:class:`hide.agents.voxels.VoxelFrame` in place of the image frame; its interface declares a rank-3 grid with its
per-axis voxel size and units, so the composer refuses it for a 2-D controller.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from hide.agents.bodies.reacher3 import GRID_CELL_SIZES
from hide.agents.voxels import VoxelFrame, check_voxel_plan_call, segments_free
from hide.configs import config_from_dict
from hide.interface import GridSpec, InterfaceSpec, SubgoalSpec, TensorSpec
from hide.planners.mvprop3d import MVProp3D
from hide.planners.planner import PlanResult, WindowOutput
from hide.planners.window import MaskShape
from hide.planners.window3d import FIXED_SIZES_3D, AttentionWindow3D, Window3DKind

JOINT_DIMS = ("q1", "q2", "q3")
VOXEL_GRID_DOC = "voxel occupancy, 1 free / 0 occupied, axes q1, q2, q3"


@dataclass(frozen=True)
class Planner3DConfig:
    """Everything needed to rebuild a :class:`HiDePlanner3D` (JSON via :meth:`to_dict`)."""

    window: Window3DKind = "learned"
    horizon: int = 40
    """H: the Q scale (primitive steps per subgoal of the controller below)."""
    cell_sizes: tuple[float, float, float] = GRID_CELL_SIZES  # type: ignore[assignment]
    """One voxel per axis, in ``units`` (default: the reacher's 16 × 12 × 15 map of its joint ranges)."""
    units: str = "rad"
    dims: tuple[str, str, str] = JOINT_DIMS
    subgoal_threshold: float = 0.15
    """Reach test ``|subgoal − q|∞ ≤ threshold`` (``units``) the planner is trained with."""
    body: str = "reacher3"
    patch: int = 7
    hidden: int = 64
    sigma_min: float = 0.5
    sigma_max: float = 3.0
    sigma_init: float = 1.5
    offdiag_max: float = 0.5
    mask_shape: MaskShape = "ellipse"
    ellipse_radius: float = 2.0
    ellipse_temperature: float = 0.25
    truncate: float = 3.0
    free_only: bool = True
    line_of_sight: bool = True
    """Multiply the window by a straight-segment test on the voxel grid (the controller is obstacle-blind)."""

    def __post_init__(self) -> None:
        if self.window not in ("learned", "none") and self.window not in FIXED_SIZES_3D:
            raise ValueError(f"window must be learned, fixed3, fixed5 or none, got {self.window!r}")
        if self.horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {self.horizon}")
        sizes = tuple(float(v) for v in self.cell_sizes)
        if len(sizes) != 3 or not all(math.isfinite(v) and v > 0 for v in sizes):
            raise ValueError(f"cell_sizes must be 3 positive finite numbers, got {self.cell_sizes!r}")
        object.__setattr__(self, "cell_sizes", sizes)
        object.__setattr__(self, "dims", tuple(str(d) for d in self.dims))
        if len(self.dims) != 3:
            raise ValueError(f"dims must name 3 axes, got {self.dims!r}")
        if not (math.isfinite(self.subgoal_threshold) and self.subgoal_threshold > 0):
            raise ValueError(f"subgoal_threshold must be > 0, got {self.subgoal_threshold}")

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        return {**out, "cell_sizes": list(self.cell_sizes), "dims": list(self.dims)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Planner3DConfig:
        """Rebuild from :meth:`to_dict`; unknown keys raise ``ValueError`` naming them."""
        data = dict(data)
        for key in ("cell_sizes", "dims"):
            if isinstance(data.get(key), list):
                data[key] = tuple(data[key])
        return config_from_dict(cls, data)


def _check_batch(grid: torch.Tensor, pos: torch.Tensor | None) -> None:
    if grid.dim() != 4:
        raise ValueError(f"grid must be (B, D, H, W), got shape {tuple(grid.shape)}")
    if pos is not None:
        b = grid.shape[0]
        if pos.shape != (b, 3):
            raise ValueError(f"pos must be ({b}, 3), got {tuple(pos.shape)}")
        dims = torch.tensor(grid.shape[1:], device=pos.device, dtype=pos.dtype)
        if not torch.isfinite(pos).all() or (pos < 0).any() or (pos >= dims).any():
            raise ValueError(f"pos outside the {tuple(grid.shape[1:])} grid: {pos.tolist()[:4]}")


def visibility_3d(free: np.ndarray, pos: np.ndarray, reach_vox: float) -> np.ndarray:
    """(D, H, W) 1/0: voxels whose centre the straight segment from ``pos`` (continuous voxel coordinates)
    reaches over free voxels, computed in the cube of half side ``reach_vox`` + 1 around ``pos`` (0 beyond)."""
    shape = np.asarray(free.shape)
    out = np.zeros(free.shape, dtype=np.float32)
    span = shape.max() if not math.isfinite(reach_vox) else reach_vox + 1
    lo = np.clip(np.floor(pos - span), 0, shape).astype(int)
    hi = np.clip(np.ceil(pos + span) + 1, 0, shape).astype(int)
    box = np.stack(np.meshgrid(*(np.arange(a, b) for a, b in zip(lo, hi, strict=True)), indexing="ij"), -1)
    cand = box.reshape(-1, 3)
    cand = cand[free[cand[:, 0], cand[:, 1], cand[:, 2]]]
    ok = segments_free(free, pos, cand + 0.5)
    hit = cand[ok]
    out[hit[:, 0], hit[:, 1], hit[:, 2]] = 1.0
    return out


def steepest_ascent_3d(free: np.ndarray, value: np.ndarray, voxel: np.ndarray) -> np.ndarray | None:
    """The free 26-neighbour of ``voxel`` with the highest value, if it beats ``voxel``'s own (the 3-D
    :func:`hide.planners.planner.steepest_ascent`: the escape when the window offers only the agent's voxel)."""
    shape = np.asarray(free.shape)
    nbrs = np.asarray(voxel) + np.asarray([s for s in np.ndindex(3, 3, 3) if s != (1, 1, 1)]) - 1
    nbrs = nbrs[np.all((nbrs >= 0) & (nbrs < shape), axis=1)]
    nbrs = nbrs[free[nbrs[:, 0], nbrs[:, 1], nbrs[:, 2]]]
    if not len(nbrs):
        return None
    vals = value[nbrs[:, 0], nbrs[:, 1], nbrs[:, 2]]
    k = int(np.argmax(vals))
    return nbrs[k] if vals[k] > value[tuple(voxel)] else None


class HiDePlanner3D(nn.Module):
    """The 3-D planning layer (see the module docstring)."""

    LAYER_TYPE = "hide.planner.mvprop3d"

    def __init__(self, config: Planner3DConfig | None = None) -> None:
        super().__init__()
        self.config = config or Planner3DConfig()
        c = self.config
        self.mvprop = MVProp3D()
        self.attention = AttentionWindow3D(
            c.window, patch=c.patch, hidden=c.hidden, sigma_min=c.sigma_min, sigma_max=c.sigma_max,
            sigma_init=c.sigma_init, offdiag_max=c.offdiag_max, shape=c.mask_shape, radius=c.ellipse_radius,
            temperature=c.ellipse_temperature, truncate=c.truncate)

    # ---- batched torch API ------------------------------------------------------------------------

    def value_map(self, grid: torch.Tensor, goal_ijk: torch.Tensor) -> torch.Tensor:
        """V (B, D, H, W) ∈ [−1, 0] for occupancy (B, D, H, W) and goal voxels (B, 3) long."""
        _check_batch(grid, None)
        return self.mvprop(grid, goal_ijk)

    def visibility(self, grid: torch.Tensor, pos: torch.Tensor) -> torch.Tensor | None:
        """(B, D, H, W) line-of-sight mask from each position, or ``None`` when ``line_of_sight`` is off."""
        if not self.config.line_of_sight:
            return None
        free = (grid > 0.5).cpu().numpy()
        p = pos.detach().double().cpu().numpy()
        reach = self.attention.reach_vox
        return torch.from_numpy(np.stack([visibility_3d(free[i], p[i], reach) for i in range(len(p))])
                                ).to(grid.device)

    def window(self, grid: torch.Tensor, value: torch.Tensor, pos: torch.Tensor) -> WindowOutput:
        """The window around continuous voxel positions ``pos`` (B, 3), given the value map."""
        _check_batch(grid, pos)
        b, d, h, w = grid.shape
        params = self.attention.params(value.detach(), grid.float(), pos.float())
        mask = self.attention.mask(params, pos.float(), (d, h, w))
        visible = self.visibility(grid, pos)
        if visible is not None:
            mask = mask * visible
        cov = params.covariance() if params is not None else self.attention.fixed_covariance(b, (d, h, w),
                                                                                             grid.device)
        return WindowOutput(params, cov, mask)  # type: ignore[arg-type]

    def q_from(self, value: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """``H · (m ⊙ (1 + V) − 1)``."""
        return self.config.horizon * (mask * (1.0 + value) - 1.0)

    def argmax_voxel(self, q: torch.Tensor, grid: torch.Tensor | None = None) -> torch.Tensor:
        """(B, D, H, W) → (B, 3) long index of the first maximum (over free voxels if ``free_only``)."""
        _, _, h, w = q.shape
        if grid is not None and self.config.free_only:
            q = q.masked_fill(grid < 0.5, -math.inf)
        flat = q.flatten(1).argmax(1)
        return torch.stack([flat // (h * w), (flat // w) % h, flat % w], 1)

    argmax_pixel = argmax_voxel
    """The name :class:`hide.planners.learner.PlannerLearner` calls (it trains 2-D and 3-D planners alike)."""

    @torch.no_grad()
    def select(self, grid: torch.Tensor, goal_ijk: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        """Greedy subgoal voxels (B, 3) long."""
        value = self.value_map(grid, goal_ijk)
        return self.argmax_voxel(self.q_from(value, self.window(grid, value, pos).mask), grid)

    @torch.no_grad()
    def explore(self, grid: torch.Tensor, goal_ijk: torch.Tensor, pos: torch.Tensor, rng: np.random.Generator,
                random_prob: float = 0.2) -> torch.Tensor:
        """Exploratory subgoal voxels (B, 3): with probability ``random_prob`` a random free voxel inside the
        window's support, else the greedy voxel."""
        value = self.value_map(grid, goal_ijk)
        win = self.window(grid, value, pos)
        out = self.argmax_voxel(self.q_from(value, win.mask), grid).cpu().numpy()
        support = ((win.mask > 0) & (grid > 0.5)).cpu().numpy()
        for i in range(len(out)):
            if rng.random() < random_prob:
                cand = np.argwhere(support[i])
                if len(cand):
                    out[i] = cand[rng.integers(len(cand))]
        return torch.from_numpy(out).to(grid.device)

    # ---- numpy convenience ------------------------------------------------------------------------

    @torch.no_grad()
    def plan(self, occupancy: np.ndarray, frame: VoxelFrame, pos: np.ndarray, goal: np.ndarray, *,
             value_map: Any = None) -> PlanResult:
        """One greedy decision for configurations ``pos`` → ``goal`` (``units``); a :class:`PlanResult` with
        3-vectors, the voxel index in ``pixel`` and Σ (3 × 3) in ``units``² in ``covariance``.
        ``value_map(grid (1, D, H, W), goal (1, 3)) -> V`` replaces :meth:`value_map` (a caller's cache)."""
        c = self.config
        occ, pos, goal = check_voxel_plan_call(occupancy, frame, pos, goal, c.cell_sizes)
        device = next(self.parameters()).device
        grid = torch.tensor(occ, device=device)[None]  # a copy: callers' grids may be read-only (cached)
        pos_v = torch.from_numpy(frame.to_voxel(pos)).float().to(device)[None]
        goal_ijk = torch.from_numpy(frame.voxel_index(goal)).to(device)[None]
        value = (value_map or self.value_map)(grid, goal_ijk)
        win = self.window(grid, value, pos_v)
        q = self.q_from(value, win.mask)
        vox = self.argmax_voxel(q, grid)[0].cpu().numpy()
        own, goal_vox = frame.voxel_index(pos), frame.voxel_index(goal)
        escaped = False
        if np.array_equal(vox, own) and not np.array_equal(own, goal_vox):
            step = steepest_ascent_3d(occ > 0.5, value[0].cpu().numpy(), own)
            if step is not None:
                vox, escaped = step, True
        absolute = frame.voxel_center(vox)
        if np.array_equal(vox, goal_vox):
            absolute = goal.copy()  # the goal's own voxel: aim at the goal itself, not the voxel centre
        relative = absolute - pos
        cov_vox = win.covariance[0].double().cpu().numpy()
        jac = np.diag(frame.cell_sizes)
        return PlanResult(subgoal=relative, frame="relative", relative=relative, absolute=absolute,
                          pixel=tuple(int(v) for v in vox),  # type: ignore[arg-type]
                          covariance=jac @ cov_vox @ jac.T, covariance_px=cov_vox,
                          value_map=value[0].cpu().numpy(), mask=win.mask[0].cpu().numpy(),
                          q=float(q[0, vox[0], vox[1], vox[2]]), escaped=escaped)

    # ---- interface --------------------------------------------------------------------------------

    def interface(self) -> InterfaceSpec:
        """Rank-3 grid with per-axis voxel sizes in ``units``; relative subgoals bounded by the window's reach
        (``reach_vox`` voxels per axis, or the whole default grid without a window)."""
        c = self.config
        reach = self.attention.reach_vox
        reach = reach if math.isfinite(reach) else 64.0
        bounds = tuple((-reach * s, reach * s) for s in c.cell_sizes)
        return InterfaceSpec(
            kind="planner", body=c.body,
            subgoal=SubgoalSpec(dims=c.dims, frame="relative", units=c.units, bounds=bounds,
                                threshold=c.subgoal_threshold),
            inputs=(TensorSpec("grid", (-1, -1, -1), "float32", VOXEL_GRID_DOC),
                    TensorSpec("pose", (3,), "float32", f"agent configuration ({c.units})"),
                    TensorSpec("goal", (3,), "float32", f"goal configuration ({c.units})")),
            outputs=(TensorSpec("subgoal", (3,), "float32", f"relative subgoal ({c.units})"),),
            grid=GridSpec(cell_size=c.cell_sizes[0], pixels_per_cell=1, rank=3, cell_sizes=c.cell_sizes,
                          units=c.units),
            horizon=c.horizon,
            extra={"window": c.window, "mask_shape": c.mask_shape, "covariance": "full 3x3 (Cholesky)",
                   "reach_vox": self.attention.reach_vox if math.isfinite(self.attention.reach_vox) else None,
                   "subgoal_point": "voxel centre"},
        )

"""HiDePlanner: occupancy grid + goal → MVProp value map → attention window → subgoal.

``Q(s, a) = H · (m(a) · (1 + V(a)) − 1)`` over pixels ``a`` (``m`` the window mask around the agent,
``V`` ∈ [−1, 0] the value map), so Q ∈ [−H, 0]; the greedy subgoal is the argmax pixel, returned as the
world position of that pixel's **centre** (the reference used the pixel's north-west corner), relative
to the agent (HiDe) or absolute (HiDe-A). Everything is fully convolutional, so a planner trained on
6×6 mazes runs on any grid size and shape.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np
import torch
from torch import nn

from hide.agents.grid import GridFrame, check_plan_call
from hide.configs import config_from_dict
from hide.interface import GridSpec, InterfaceSpec, SubgoalSpec, TensorSpec
from hide.planners.mvprop import MVProp
from hide.planners.reachability import ReachabilityMap
from hide.planners.visibility import VisibilityCache
from hide.planners.window import FIXED_SIZES, AttentionWindow, MaskShape, WindowKind, WindowParams

SubgoalFrame = Literal["relative", "absolute"]
ValueGate = Literal["none", "passability", "relative"]
ValueMapFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
"""``(grid (B, H, W), goal_rc (B, 2) long) -> V (B, H, W)``, as :meth:`HiDePlanner.value_map`."""


LEARNABLE = ("clearance", "reach")
"""Facts a planner may declare it learned about its training body (``PlannerConfig.learned``)."""


@dataclass(frozen=True)
class PlannerConfig:
    """Everything needed to rebuild a :class:`HiDePlanner` (JSON via :meth:`to_dict`)."""

    window: WindowKind = "learned"
    """``learned`` Gaussian window, hard ``fixed3``/``fixed5``/``fixed9`` pixel squares, or ``none``."""
    subgoal_frame: SubgoalFrame = "relative"
    """``relative`` (HiDe): subgoal − position; ``absolute`` (HiDe-A): world xy."""
    horizon: int = 40
    """H: the Q scale (primitive steps per subgoal of the controller below)."""
    cell_size: float = 4.0
    pixels_per_cell: int = 4
    subgoal_threshold: float = 0.5
    """Reach test ``|subgoal − xy|∞ ≤ threshold`` (m) the planner is trained with."""
    body: str = "ball"
    """The body it was trained with (planners are body-agnostic in use)."""
    patch: int = 15
    hidden: int = 64
    sigma_min: float = 0.5
    sigma_max: float = 6.0
    sigma_init: float = 2.0
    rho_max: float = 0.9
    mask_shape: MaskShape = "ellipse"
    ellipse_radius: float = 2.0
    ellipse_temperature: float = 0.25
    truncate: float = 3.0
    free_only: bool = True
    """Choose subgoals among free pixels only (the reference also allowed wall pixels, which are never
    reachable; their values are never corrected by hindsight actions and mislead the double-DQN target)."""
    line_of_sight: bool = True
    """Multiply the window by a line-of-sight mask (hide.planners.visibility): the controllers are
    obstacle-blind, so a subgoal behind a wall is unreachable however close it is."""
    clearance: float = 0.45
    """Half width (px) of the straight corridor a line of sight needs (about the body's radius)."""
    reach_map: bool = False
    """Multiply the window by a **learned** reachability map (:mod:`hide.planners.reachability`): the
    transmittance of a learned passability along the straight segment to each pixel, trained on which
    subgoals the controller reached (subgoal testing, hindsight actions) — the learned counterpart of
    ``line_of_sight``. Off in every planner published before it existed."""
    value_gate: ValueGate = "none"
    """With ``reach_map``: multiply MVProp's propagation map by a gate from the learned passability ``q``
    (detached), so that the value map does not flow through pixels the controller below does not get through
    (a diagonal gap between two walls, the free pixels the body scrapes): the value map learns the body's
    clearance from the same subgoal-testing labels. ``passability``: the gate is ``q``; ``relative``: ``q``
    over the passability the same network gives a pixel in open space (:meth:`ReachabilityMap.open_log_q`),
    capped at 1, so open space passes value on unchanged and only what the map learned to block is gated.
    ``none`` in every planner published before it existed."""
    reach_hidden: int = 8
    reach_samples: int = 12
    reach_q_init: float = 0.97
    absolute_bound: float = 50.0
    """Declared ± bound (m) of absolute subgoals / unwindowed relative ones: the half extent of the
    largest grid the planner is meant for (the grid itself is free-sized)."""
    learned: tuple[str, ...] = ()
    """Facts about its training body (``body``) this planner has learned to respect, from
    :data:`LEARNABLE`: ``"reach"`` — it hands that body's controller only subgoals the controller reaches
    (HAC trains the planner on the controller's failures); ``"clearance"`` — it keeps that body off the
    walls by itself. Published as the interface's ``extra["learned"]``; the composer then inserts no such
    adapter for a controller of the same body. Declare a fact only where a measurement shows it."""

    def __post_init__(self) -> None:
        learned = tuple(str(v) for v in self.learned)
        bad = sorted(set(learned) - set(LEARNABLE))
        if bad:
            raise ValueError(f"PlannerConfig.learned: unknown facts {bad}; expected some of {list(LEARNABLE)}")
        object.__setattr__(self, "learned", tuple(sorted(set(learned))))
        if self.window not in ("learned", "none") and self.window not in FIXED_SIZES:
            raise ValueError(f"window must be learned, fixed3, fixed5, fixed9 or none, got {self.window!r}")
        if self.subgoal_frame not in ("relative", "absolute"):
            raise ValueError(f"subgoal_frame must be relative or absolute, got {self.subgoal_frame!r}")
        if self.horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {self.horizon}")
        if self.cell_size <= 0 or self.pixels_per_cell < 1:
            raise ValueError(f"bad grid spec: cell_size={self.cell_size}, pixels_per_cell={self.pixels_per_cell}")
        if self.subgoal_threshold <= 0:
            raise ValueError(f"subgoal_threshold must be > 0, got {self.subgoal_threshold}")
        if self.value_gate not in ("none", "passability", "relative"):
            raise ValueError(f"value_gate must be none, passability or relative, got {self.value_gate!r}")
        if self.value_gate != "none" and not self.reach_map:
            raise ValueError("value_gate needs reach_map (the passability it gates the value map with)")

    @property
    def metres_per_pixel(self) -> float:
        return self.cell_size / self.pixels_per_cell

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "learned": list(self.learned)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PlannerConfig:
        """Rebuild from :meth:`to_dict`; unknown keys raise ``ValueError`` naming them."""
        return config_from_dict(cls, data)


@dataclass
class WindowOutput:
    """The window at a batch of positions: parameters (learned only), covariance (B,2,2) px², mask (B,H,W)."""

    params: WindowParams | None
    covariance: torch.Tensor
    mask: torch.Tensor


@dataclass
class PlanResult:
    """One planning decision (numpy, world metres unless noted)."""

    subgoal: np.ndarray
    """(2,) in the planner's frame (``relative``: absolute − pose; ``absolute``: world xy)."""
    frame: str
    relative: np.ndarray
    absolute: np.ndarray
    pixel: tuple[int, int]
    """(row, col) of the chosen pixel."""
    covariance: np.ndarray
    """(2, 2) window covariance in m², world (x, y) axes (for fixed windows: of the uniform square)."""
    covariance_px: np.ndarray
    """(2, 2) the same in px², (row, col) axes."""
    value_map: np.ndarray
    """(H, W) V ∈ [−1, 0]."""
    mask: np.ndarray
    """(H, W) window mask ∈ [0, 1]."""
    q: float
    """Q of the chosen pixel, in [−H, 0]."""
    escaped: bool = False
    """True when the window offered only the agent's own pixel (e.g. pressed into a corner, where the
    line-of-sight test hides everything around it) and the subgoal is instead the free neighbouring
    pixel of highest value (:func:`steepest_ascent`): without it the agent would be sent to where it
    already is, again and again."""


def _check_batch(grid: torch.Tensor, goal_rc: torch.Tensor | None, pos_rc: torch.Tensor | None) -> None:
    if grid.dim() != 3:
        raise ValueError(f"grid must be (B, H, W), got shape {tuple(grid.shape)}")
    b, h, w = grid.shape
    if pos_rc is not None:
        if pos_rc.shape != (b, 2):
            raise ValueError(f"pos_rc must be ({b}, 2), got {tuple(pos_rc.shape)}")
        bad = (pos_rc[:, 0] < 0) | (pos_rc[:, 0] >= h) | (pos_rc[:, 1] < 0) | (pos_rc[:, 1] >= w)
        if bad.any() or not torch.isfinite(pos_rc).all():
            raise ValueError(f"pos_rc outside the {h}×{w} grid: {pos_rc[bad].tolist()[:4]}")


def steepest_ascent(grid: np.ndarray, value: np.ndarray, pixel: np.ndarray) -> np.ndarray | None:
    """The free 8-neighbour of ``pixel`` (row, col) with the highest value, if it beats ``pixel``'s own."""
    h, w = grid.shape
    r, c = int(pixel[0]), int(pixel[1])
    best, best_v = None, float(value[r, c]) if 0 <= r < h and 0 <= c < w else -math.inf
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            rr, cc = r + dr, c + dc
            if (dr or dc) and 0 <= rr < h and 0 <= cc < w and grid[rr, cc] > 0.5 and value[rr, cc] > best_v:
                best, best_v = np.array([rr, cc], dtype=np.int64), float(value[rr, cc])
    return best


class HiDePlanner(nn.Module):
    """The planning layer (see module docstring)."""

    LAYER_TYPE = "hide.planner.mvprop"

    def __init__(self, config: PlannerConfig | None = None) -> None:
        super().__init__()
        self.config = config or PlannerConfig()
        c = self.config
        self.mvprop = MVProp()
        self.attention = AttentionWindow(
            c.window, patch=c.patch, hidden=c.hidden, sigma_min=c.sigma_min, sigma_max=c.sigma_max,
            sigma_init=c.sigma_init, rho_max=c.rho_max, shape=c.mask_shape, radius=c.ellipse_radius,
            temperature=c.ellipse_temperature, truncate=c.truncate)
        self._visibility = (VisibilityCache(c.clearance, reach_px=self.attention.reach_px) if c.line_of_sight
                            else None)
        if c.reach_map:
            self.reachability = ReachabilityMap(c.reach_hidden, c.reach_samples, c.reach_q_init)
        self.reach_half = self._reach_half()

    def _reach_half(self) -> int | None:
        """Half side (px) of the square around the agent where the window can be non-negligible: the
        reachability map is computed there only. Ellipse: ``radius · sigma_max`` + 2 px (beyond it the mask is
        below 1e-4 of its peak and the argmax never lands there while any pixel inside has 1 + V > 1e-4);
        Gaussian: the truncation; fixed: the square; ``none``: everywhere (None)."""
        c = self.config
        if c.window == "learned":
            extent = c.ellipse_radius * c.sigma_max + 3 if c.mask_shape == "ellipse" else c.truncate * c.sigma_max
            return int(math.ceil(extent))
        reach = self.attention.reach_px
        return int(math.ceil(reach)) if math.isfinite(reach) else None

    # ---- batched torch API ------------------------------------------------------------------------

    def value_map(self, grid: torch.Tensor, goal_rc: torch.Tensor) -> torch.Tensor:
        """V (B, H, W) ∈ [−1, 0] for occupancy (B, H, W) and goal pixels (B, 2) long."""
        _check_batch(grid, goal_rc, None)
        if self.config.value_gate == "none":
            return self.mvprop(grid, goal_rc)
        with torch.no_grad():  # the Bellman term trains p; q learns from its own labels only
            log_q = self.reachability.log_passability(grid)
            if self.config.value_gate == "relative":
                log_q = (log_q - self.reachability.open_log_q()).clamp_max(0.0)
        return self.mvprop(grid, goal_rc, gate=log_q.exp())

    def window(self, grid: torch.Tensor, value: torch.Tensor, pos_rc: torch.Tensor,
               log_q: torch.Tensor | None = None) -> WindowOutput:
        """The window around continuous pixel positions ``pos_rc`` (B, 2), given the value map (and, for a
        learned reachability map, optionally its log passability (B, H, W) of ``grid``, to reuse it)."""
        _check_batch(grid, None, pos_rc)
        b, h, w = grid.shape
        # the window net reads a detached V: Σ learns from its own loss terms, the propagation convs
        # from the value term only (no second, indirect path through the window's input)
        params = self.attention.params(value.detach(), grid.float(), pos_rc.float())
        mask = self.attention.mask(params, pos_rc.float(), h, w)
        visible = self.visibility(grid, pos_rc)
        if visible is not None:
            mask = mask * visible
        if self.config.reach_map:
            mask = mask * self.reachability.map(grid, pos_rc.float(), log_q=log_q, half=self.reach_half)
        cov = params.covariance() if params is not None else self.attention.fixed_covariance(b, h, w, grid.device)
        return WindowOutput(params, cov, mask)

    def visibility(self, grid: torch.Tensor, pos_rc: torch.Tensor) -> torch.Tensor | None:
        """(B, H, W) 1/0 line-of-sight mask from each position, or None if ``line_of_sight`` is off.

        Computed within the window's reach only (0 beyond it, where the window is 0 as well)."""
        return None if self._visibility is None else self._visibility(grid, pos_rc)

    def q_from(self, value: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """``H · (m ⊙ (1 + V) − 1)``."""
        return self.config.horizon * (mask * (1.0 + value) - 1.0)

    def q_map(self, grid: torch.Tensor, goal_rc: torch.Tensor, pos_rc: torch.Tensor) -> torch.Tensor:
        """Q over all pixels (B, H, W) ∈ [−H, 0]."""
        value = self.value_map(grid, goal_rc)
        return self.q_from(value, self.window(grid, value, pos_rc).mask)

    def argmax_pixel(self, q: torch.Tensor, grid: torch.Tensor | None = None) -> torch.Tensor:
        """(B, H, W) → (B, 2) long (row, col) of the first maximum (over free pixels if ``free_only``)."""
        w = q.shape[-1]
        if grid is not None and self.config.free_only:
            q = q.masked_fill(grid < 0.5, -math.inf)
        flat = q.flatten(1).argmax(1)
        return torch.stack([flat // w, flat % w], 1)

    def choose_pixel(self, q: np.ndarray, grid: np.ndarray, value: np.ndarray, own_rc: np.ndarray,
                     goal_rc: np.ndarray) -> tuple[np.ndarray, bool]:
        """One live decision: the greedy pixel of ``q`` (H, W) — its first maximum over the free pixels of
        ``grid`` (H, W) if ``free_only``, as :meth:`argmax_pixel` — unless that is the agent's own pixel
        ``own_rc`` away from the goal pixel — then the :func:`steepest_ascent` neighbour on ``value`` (H, W)
        (see :attr:`PlanResult.escaped`). Returns ``(pixel (row, col), escaped)``."""
        if self.config.free_only:
            q = np.where(grid < 0.5, -np.inf, q)
        k, w = int(np.argmax(q)), q.shape[1]
        pix = np.array([k // w, k % w], dtype=np.int64)
        own, goal = (int(own_rc[0]), int(own_rc[1])), (int(goal_rc[0]), int(goal_rc[1]))
        if (int(pix[0]), int(pix[1])) == own and own != goal:
            step = steepest_ascent(grid, value, own_rc)
            if step is not None:
                return step, True
        return pix, False

    @torch.no_grad()
    def select(self, grid: torch.Tensor, goal_rc: torch.Tensor, pos_rc: torch.Tensor) -> torch.Tensor:
        """Greedy subgoal pixels (B, 2) long."""
        return self.argmax_pixel(self.q_map(grid, goal_rc, pos_rc), grid)

    @torch.no_grad()
    def explore(self, grid: torch.Tensor, goal_rc: torch.Tensor, pos_rc: torch.Tensor,
                rng: np.random.Generator, random_prob: float = 0.2, noise_px: float = 0.5) -> torch.Tensor:
        """Exploratory subgoal pixels (B, 2) long for training.

        With probability ``random_prob`` a uniformly random **free pixel inside the window's support**
        (mask > 0; any free pixel for ``none``) — unlike the reference, which drew uniformly in the whole
        subgoal box, where a subgoal outside the window has Q = −H and trains nothing. Otherwise the
        greedy pixel's centre plus N(0, noise_px²) per axis (the reference's 0.05·half-range = 0.5 m,
        i.e. 0.5 px at 1 px/m), floored to a pixel and clipped to the grid.
        """
        _check_batch(grid, goal_rc, pos_rc)
        b, h, w = grid.shape
        value = self.value_map(grid, goal_rc)
        win = self.window(grid, value, pos_rc)
        greedy = self.argmax_pixel(self.q_from(value, win.mask), grid).cpu().numpy()
        out = greedy.copy()
        free = ((win.mask > 0) & (grid > 0.5)).cpu().numpy()
        for i in range(b):
            if rng.random() < random_prob:
                cand = np.flatnonzero(free[i])
                if cand.size:
                    k = int(cand[rng.integers(cand.size)])
                    out[i] = (k // w, k % w)
                    continue
            centre = greedy[i] + 0.5 + rng.normal(0.0, noise_px, size=2)
            out[i] = np.clip(np.floor(centre), 0, [h - 1, w - 1]).astype(np.int64)
        return torch.from_numpy(out).to(grid.device)

    # ---- numpy convenience ------------------------------------------------------------------------

    numpy_plan: bool = True
    """Whether :meth:`plan` takes the batch-1 numpy path (:meth:`_plan_numpy`) where it applies: float32 CPU
    parameters and no learned reachability map (``reach_map``; no published planner has one). ``False``: always
    the batched torch window (:meth:`_plan_torch`), the reference ``tests/test_fast_plan.py`` compares it with and
    ``bench/bench_plan.py`` times it against."""

    @torch.inference_mode()  # no autograd bookkeeping at all: ~10 % of a small plan's time (bench_server)
    def plan(self, occupancy: np.ndarray, frame: GridFrame, pos_xy: np.ndarray, goal_xy: np.ndarray, *,
             value_map: ValueMapFn | None = None) -> PlanResult:
        """One greedy decision for world positions (m); see :class:`PlanResult`.

        ``value_map(grid (1, H, W), goal_rc (1, 2)) -> V (1, H, W)`` replaces :meth:`value_map` — the hook
        for a caller that caches value maps (they depend on the grid and the goal pixel, not the pose):
        the REST server does, so that every request takes this one planning path. The decision is computed by
        :meth:`_plan_numpy` where :attr:`numpy_plan` allows it, else by :meth:`_plan_torch`: the same result
        (the same pixel; covariance within float32 rounding).
        """
        occ, pos_xy, goal_xy = check_plan_call(occupancy, frame, pos_xy, goal_xy, self.config.metres_per_pixel)
        weight = self.mvprop.conv_h.weight
        if (self.numpy_plan and not self.config.reach_map and weight.device.type == "cpu"
                and weight.dtype == torch.float32):
            return self._plan_numpy(occ, frame, pos_xy, goal_xy, value_map)
        return self._plan_torch(occ, frame, pos_xy, goal_xy, value_map)

    def _plan_torch(self, occ: np.ndarray, frame: GridFrame, pos_xy: np.ndarray, goal_xy: np.ndarray,
                    value_map: ValueMapFn | None) -> PlanResult:
        """:meth:`plan` through the batched torch :meth:`window` (a batch of one), on the planner's device."""
        device = next(self.parameters()).device
        grid = torch.from_numpy(occ).to(device)[None]
        pos_rc = torch.from_numpy(frame.world_to_pixel(pos_xy)).float().to(device)[None]
        goal_rc = torch.from_numpy(frame.pixel_index(goal_xy)).to(device)[None]
        value = (value_map or self.value_map)(grid, goal_rc)
        win = self.window(grid, value, pos_rc)
        q = self.q_from(value, win.mask)[0].cpu().numpy()
        v = value[0].cpu().numpy()
        pix, escaped = self.choose_pixel(q, occ, v, frame.pixel_index(pos_xy), goal_rc[0].cpu().numpy())
        return self._result(frame, pos_xy, pix, escaped, win.covariance[0].double().cpu().numpy(), v,
                            win.mask[0].cpu().numpy(), q)

    def _plan_numpy(self, occ: np.ndarray, frame: GridFrame, pos_xy: np.ndarray, goal_xy: np.ndarray,
                    value_map: ValueMapFn | None) -> PlanResult:
        """:meth:`plan` for one request in a few NumPy calls: the window's batch-1 numpy twins
        (:meth:`AttentionWindow.params_np`, :meth:`~AttentionWindow.mask_np`) on numpy views of its weights, the
        line of sight from the same cache (:meth:`VisibilityCache.map_np`), the same float32 formulas as
        :meth:`_plan_torch`; only the value map (MVProp, or the ``value_map`` hook) stays in torch, on CPU."""
        h, w = occ.shape
        pos_rc = frame.world_to_pixel(pos_xy)
        pos32 = pos_rc.astype(np.float32)  # what the torch path's .float() sees
        if not (0 <= pos32[0] < h and 0 <= pos32[1] < w):  # as _check_batch: float32 rounding can reach the edge
            raise ValueError(f"pos_rc outside the {h}×{w} grid: {[pos32.tolist()]}")
        goal_rc = frame.pixel_index(goal_xy)
        v = (value_map or self.value_map)(torch.from_numpy(occ[None]), torch.from_numpy(goal_rc[None])).numpy()[0]
        params = self.attention.params_np(v, occ, pos32)
        mask = self.attention.mask_np(params, pos32, h, w)
        if self._visibility is not None:
            mask = mask * self._visibility.map_np(occ > 0.5, pos32)
        q = self.config.horizon * (mask * (1.0 + v) - 1.0)  # q_from
        pix, escaped = self.choose_pixel(q, occ, v, np.floor(pos_rc).astype(np.int64), goal_rc)
        cov_px = self.attention.covariance_np(params, h, w).astype(np.float64)
        return self._result(frame, pos_xy, pix, escaped, cov_px, v, mask, q)

    def _result(self, frame: GridFrame, pos_xy: np.ndarray, pix: np.ndarray, escaped: bool, cov_px: np.ndarray,
                value: np.ndarray, mask: np.ndarray, q: np.ndarray) -> PlanResult:
        """The :class:`PlanResult` of choosing pixel ``pix`` (row, col); ``cov_px`` (2, 2) float64 px²."""
        absolute = frame.pixel_center(pix)
        relative = absolute - pos_xy
        mpp = frame.metres_per_pixel
        jac = np.array([[0.0, mpp], [-mpp, 0.0]])  # (drow, dcol) px → (dx, dy) m
        return PlanResult(
            subgoal=relative if self.config.subgoal_frame == "relative" else absolute,
            frame=self.config.subgoal_frame, relative=relative, absolute=absolute,
            pixel=(int(pix[0]), int(pix[1])), covariance=jac @ cov_px @ jac.T, covariance_px=cov_px,
            value_map=value, mask=mask, q=float(q[pix[0], pix[1]]), escaped=escaped)

    # ---- interface --------------------------------------------------------------------------------

    def interface(self) -> InterfaceSpec:
        """What this planner consumes and produces (single source for manifest, REST, composer).

        Bounds: relative subgoals are bounded by the window's reach (fixed N×N: (N//2 + 1) px;
        learned: ``truncate · sigma_max`` px, the mask being zero beyond that), converted to metres;
        without a window, or for absolute subgoals, by the declared ``absolute_bound`` (m).
        """
        c = self.config
        reach = self.attention.reach_px
        if c.subgoal_frame == "absolute":
            bound = c.absolute_bound
        elif math.isfinite(reach):
            bound = reach * c.metres_per_pixel
        else:
            bound = 2 * c.absolute_bound
        return InterfaceSpec(
            kind="planner", body=c.body,
            subgoal=SubgoalSpec(dims=("x", "y"), frame=c.subgoal_frame, units="m",
                                bounds=((-bound, bound), (-bound, bound)), threshold=c.subgoal_threshold),
            inputs=(TensorSpec("grid", (-1, -1), "float32", "occupancy, 1 free / 0 wall, row 0 = north"),
                    TensorSpec("pose", (2,), "float32", "agent world xy (m)"),
                    TensorSpec("goal", (2,), "float32", "goal world xy (m)")),
            outputs=(TensorSpec("subgoal", (2,), "float32", f"{c.subgoal_frame} subgoal xy (m)"),),
            grid=GridSpec(cell_size=c.cell_size, pixels_per_cell=c.pixels_per_cell),
            horizon=c.horizon,
            extra={"window": c.window, "mask_shape": c.mask_shape,
                   "reach_px": reach if math.isfinite(reach) else None,
                   "subgoal_point": "pixel centre",
                   **({"learned": list(c.learned)} if c.learned else {}),
                   **({"reach_map": "learned", "line_of_sight": c.line_of_sight} if c.reach_map else {})},
        )

"""The flat HRL baselines' top level: a planner layer that sees no map (the paper's Table I, "HAC").

HAC (Levy et al., ICLR 2019) stacks goal-conditioned policies that all see the same state; nothing in it
reads the occupancy grid. :class:`FlatPlanner` is its top level as a planner layer of ours: a
goal-conditioned DDPG actor (:class:`~hide.controllers.networks.Controller`, the same network as the
control layer's) whose input is the body's world position, optionally its proprioception, and the end
goal (world xy), and whose output is a subgoal *offset* in a box of ``± subgoal_bound`` metres around the
body: ``subgoal = position + tanh(MLP([position, proprioception, goal])) · subgoal_bound`` — an
absolute world point (``subgoal.frame = "absolute"``).

It satisfies the planner contract (``plan()`` → :class:`~hide.planners.planner.PlanResult`, an
:class:`~hide.interface.InterfaceSpec`, float32 weights), so ``hide compose``, ``hide eval`` and
``hide report`` run it like any planner. It accepts the grid and ignores it; its interface says so
(``extra["reads_grid"] = False``) and declares what it does see (``extra["observes"]``), which is what
:class:`~hide.hierarchy.HierarchicalAgent` reads to hand it the proprioception. Its ``grid`` record only
states the scale of the maze it was trained in (cell size), for the composer's scale check. Trained by
:mod:`hide.training.flat_hrl`; a map-blind policy can only memorise its training maze — the point of the
baseline.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np
from torch import nn

from hide.agents.grid import GridFrame, check_plan_call
from hide.configs import config_from_dict
from hide.controllers.configs import ControllerConfig
from hide.controllers.networks import Controller
from hide.interface import GridSpec, InterfaceSpec, SubgoalSpec, TensorSpec
from hide.planners.planner import PlanResult

OBSERVES_WITH_PROPRIOCEPTION = ("position", "proprioception", "goal")
OBSERVES_POSITION_ONLY = ("position", "goal")
METHODS = ("hac", "hiro")
"""The flat HRL methods whose top level this is (the layer type is the same: ``hide.planner.hac``)."""
REPLAN_EVERY_HORIZON = "every_horizon"
"""``interface.extra["replan"]`` of a top level that re-plans only every ``horizon`` steps (HIRO's fixed
``c``), not also when the subgoal is reached (HAC's): :class:`~hide.hierarchy.HierarchicalAgent` reads it."""


@dataclass(frozen=True)
class FlatPlannerConfig:
    """Everything that rebuilds a :class:`FlatPlanner` (JSON via :meth:`to_dict` / :meth:`from_dict`)."""

    body: str = "ball"
    """The body it was trained with (its policy learnt that body's reach on the training maze)."""
    obs_dim: int = 0
    """Proprioception the level sees (0: world position and goal only)."""
    observation: tuple[tuple[str, int], ...] = ()
    """Named slices of that proprioception, in order (the body's observation layout)."""
    hidden: tuple[int, ...] = (64, 64, 64)
    horizon: int = 40
    """H: subgoals per episode, and the Q scale (Q ∈ [−H, 0])."""
    subgoal_bound: float = 8.0
    """Metres: every subgoal lies within ``± subgoal_bound`` of the body, per axis."""
    world_bounds: tuple[tuple[float, float], ...] = ((-16.0, 16.0), (-16.0, 16.0))
    """The world box (x, y) of the maze it was trained in: where its subgoals were learnt (declared as the
    interface's subgoal bounds)."""
    cell_size: float = 4.0
    """Metres per maze cell of the training maze (the scale the composer checks; the grid is not read)."""
    pixels_per_cell: int = 4
    subgoal_threshold: float = 0.5
    """Reach test |subgoal − position|∞ ≤ this (metres), as its controller's."""
    maze: str = ""
    """The layout it was trained on (a record: a map-blind policy is tied to it)."""
    method: str = "hac"
    """How it was trained: ``hac`` (Levy et al.; :mod:`hide.training.flat_hrl`) or ``hiro`` (Nachum et al.;
    :mod:`hide.training.hiro`: TD3, off-policy goal correction, re-plans only every ``horizon`` steps).
    Left out of :meth:`to_dict` at ``hac``, so HAC's layers serialise as before the option existed."""
    subgoal_frame: Literal["absolute", "relative"] = "absolute"
    """The frame of the subgoal it emits (``interface.subgoal.frame``): ``absolute`` (HAC's, a world point
    for an absolute-goal controller) or ``relative`` (HIRO's offset ``g``, for a relative-goal controller
    that is handed ``subgoal − position`` every step: HIRO's goal transition). The decision is the same
    offset either way. Left out of :meth:`to_dict` at ``absolute``."""

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)
        for name in ("obs_dim", "horizon", "pixels_per_cell"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < (0 if name == "obs_dim" else 1):
                raise ValueError(f"FlatPlannerConfig.{name} must be a whole number "
                                 f"{'>= 0' if name == 'obs_dim' else '>= 1'}, got {value!r}")
        for name in ("subgoal_bound", "cell_size", "subgoal_threshold"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"FlatPlannerConfig.{name} must be a positive finite number, got {value!r}")
            set_(name, float(value))
        set_("hidden", tuple(int(h) for h in self.hidden))
        observation = tuple((str(n), int(s)) for n, s in self.observation)
        if not observation and self.obs_dim:
            observation = (("obs", self.obs_dim),)
        if sum(s for _, s in observation) != self.obs_dim:
            raise ValueError(f"FlatPlannerConfig.observation {observation} does not sum to obs_dim={self.obs_dim}")
        set_("observation", observation)
        bounds = tuple((float(lo), float(hi)) for lo, hi in self.world_bounds)
        if len(bounds) != 2 or any(not lo < hi for lo, hi in bounds):
            raise ValueError(f"FlatPlannerConfig.world_bounds must be two (low, high) pairs, got {self.world_bounds!r}")
        set_("world_bounds", bounds)
        if self.method not in METHODS:
            raise ValueError(f"FlatPlannerConfig.method must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.subgoal_frame not in ("absolute", "relative"):
            raise ValueError(f"FlatPlannerConfig.subgoal_frame must be absolute or relative, "
                             f"got {self.subgoal_frame!r}")

    @property
    def metres_per_pixel(self) -> float:
        return self.cell_size / self.pixels_per_cell

    @property
    def observes(self) -> tuple[str, ...]:
        """What the level sees (``interface.extra["observes"]``)."""
        return OBSERVES_WITH_PROPRIOCEPTION if self.obs_dim else OBSERVES_POSITION_ONLY

    def actor_config(self) -> ControllerConfig:
        """The goal-conditioned actor: ``[position, proprioception]`` + absolute goal → subgoal offset (m)."""
        return ControllerConfig(
            obs_dim=self.obs_dim, action_dim=2, goal_dim=2, action_low=-self.subgoal_bound,
            action_high=self.subgoal_bound, hidden=self.hidden, horizon=self.horizon, body=self.body,
            observation=self.observation, goal_threshold=self.subgoal_threshold, goal_bounds=self.world_bounds,
            goal_frame="absolute", observes_position=True)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        d["observation"] = [[n, s] for n, s in self.observation]
        d["world_bounds"] = [[lo, hi] for lo, hi in self.world_bounds]
        if self.method == "hac":
            del d["method"]
        if self.subgoal_frame == "absolute":
            del d["subgoal_frame"]
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FlatPlannerConfig:
        """Rebuild from :meth:`to_dict`; unknown keys raise ``ValueError`` naming them."""
        return config_from_dict(cls, data)


class FlatPlanner(nn.Module):
    """HAC's (or HIRO's) top level as a planner layer: sees the body's state and the goal, never the map."""

    LAYER_TYPE = "hide.planner.hac"

    def __init__(self, config: FlatPlannerConfig | None = None, seed: int | None = None) -> None:
        super().__init__()
        self.config = config or FlatPlannerConfig()
        self.actor = Controller(self.config.actor_config(), seed=seed)
        """The policy (trained as a DDPG actor by :mod:`hide.training.flat_hrl`)."""

    def offset(self, position: np.ndarray, goal: np.ndarray, observation: np.ndarray | None = None) -> np.ndarray:
        """The greedy subgoal offset (m, within ``± subgoal_bound``) from ``position`` toward ``goal``."""
        obs = self._observation(observation)
        return self.actor.act(obs, np.asarray(goal, np.float32), position=np.asarray(position, np.float32))

    def _observation(self, observation: np.ndarray | None) -> np.ndarray | None:
        c = self.config
        if not c.obs_dim:
            return None
        if observation is None:
            raise ValueError(f"this planner ({self.LAYER_TYPE}) observes the body's proprioception "
                             f"({c.obs_dim} values: {', '.join(n for n, _ in c.observation)}); pass observation=")
        obs = np.asarray(observation, dtype=np.float32).reshape(-1)
        if obs.shape != (c.obs_dim,) or not np.isfinite(obs).all():
            raise ValueError(f"observation must be {c.obs_dim} finite numbers, got shape {obs.shape}")
        return obs

    def plan(self, occupancy: np.ndarray, frame: GridFrame, pos_xy: np.ndarray, goal_xy: np.ndarray, *,
             observation: np.ndarray | None = None, value_map: Any = None) -> PlanResult:
        """One decision, the same call and result as ``HiDePlanner.plan``; ``occupancy`` is checked against
        ``frame`` and otherwise ignored (``value_map``, the learned planners' cache hook, too). The subgoal
        is kept on the grid (a quarter pixel inside its edge)."""
        occ, pos, goal = check_plan_call(occupancy, frame, pos_xy, goal_xy, self.config.metres_per_pixel)
        target = frame.clip_inside(pos + self.offset(pos, goal, observation).astype(np.float64))
        row, col = (int(v) for v in frame.pixel_index(target))
        relative = target - pos
        blank = np.zeros(occ.shape, dtype=np.float32)
        frame_ = self.config.subgoal_frame
        return PlanResult(subgoal=target if frame_ == "absolute" else relative, frame=frame_, relative=relative,
                          absolute=target, pixel=(row, col),
                          covariance=np.zeros((2, 2)), covariance_px=np.zeros((2, 2)), value_map=blank,
                          mask=blank, q=0.0)

    def interface(self) -> InterfaceSpec:
        c = self.config
        inputs = [TensorSpec("pose", (2,), "float32", "agent world xy (m)")]
        if c.obs_dim:
            inputs.append(TensorSpec("observation", (c.obs_dim,), "float32",
                                     "the body's proprioception, laid out as extra.observation"))
        inputs.append(TensorSpec("goal", (2,), "float32", "goal world xy (m)"))
        relative = c.subgoal_frame == "relative"
        box = ((-c.subgoal_bound, c.subgoal_bound),) * 2
        extra: dict[str, Any] = {"method": c.method}
        if c.method == "hiro":
            extra["trained_with"] = ("TD3 at both levels, off-policy goal correction, L2-shaped controller "
                                     "reward (Nachum et al. 2018)")
            extra["replan"] = REPLAN_EVERY_HORIZON
        return InterfaceSpec(
            kind="planner", body=c.body,
            subgoal=SubgoalSpec(dims=("x", "y"), frame=c.subgoal_frame, units="m",
                                bounds=box if relative else c.world_bounds, threshold=c.subgoal_threshold),
            inputs=tuple(inputs),
            outputs=(TensorSpec("subgoal", (2,), "float32",
                                f"subgoal xy relative to the body (m), within ±{c.subgoal_bound:g} m" if relative else
                                f"absolute subgoal xy (m), within ±{c.subgoal_bound:g} m of the body"),),
            grid=GridSpec(cell_size=c.cell_size, pixels_per_cell=c.pixels_per_cell),
            horizon=c.horizon,
            extra={**extra, "reads_grid": False, "observes": list(c.observes),
                   "observation": [[n, s] for n, s in c.observation], "subgoal_box_m": c.subgoal_bound,
                   "hidden": list(c.hidden), "learned": ["reach", "clearance"], "trained_maze": c.maze,
                   "policy": ("tanh(MLP([position, observation, goal])) * subgoal_box_m, relative to the body"
                              if relative else "position + tanh(MLP([position, observation, goal])) * subgoal_box_m")},
        )

"""Configs of the DDPG control layer: :class:`ControllerConfig` (the published policy's shape and
interface) and :class:`DDPGConfig` (learner hyper-parameters); ``q_offset`` of the bounded critic."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np

from hide.configs import config_from_dict


def q_offset(horizon: int, q_init: float = 0.067) -> float:
    """Pre-sigmoid offset: with ``Q = −H·sigmoid(z + off)`` an output ``z = 0`` gives ``Q = −q_init``."""
    if not 0.0 < q_init < horizon:
        raise ValueError(f"q_init must lie in (0, H={horizon}), got {q_init!r}")
    return -math.log(horizon / q_init - 1.0)


def _tuple_pairs(value: Any, what: str) -> tuple[tuple[Any, Any], ...]:
    try:
        return tuple((a, b) for a, b in value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{what}: expected a sequence of pairs, got {value!r}") from exc


@dataclass(frozen=True)
class ControllerConfig:
    """Everything needed to rebuild a :class:`Controller` (JSON via :meth:`to_dict`/:meth:`from_dict`)."""

    obs_dim: int
    """Proprioceptive observation size (0 allowed: a goal-only policy)."""
    action_dim: int
    goal_dim: int = 2
    action_low: float = -1.0
    action_high: float = 1.0
    hidden: tuple[int, ...] = (64, 64, 64)
    horizon: int = 40
    """H: primitive steps per subgoal; also the Q scale (Q ∈ [−H, 0])."""
    body: str = "ball"
    observation: tuple[tuple[str, int], ...] = ()
    """Named slices of the observation, in order; empty → one field ``("obs", obs_dim)``."""
    control_period: float | None = None
    """Seconds per primitive action."""
    goal_threshold: float = 0.5
    """Reach test ``|goal_rel|∞ ≤ threshold`` (goal units)."""
    goal_bounds: tuple[tuple[float, float], ...] = ((-10.0, 10.0), (-10.0, 10.0))
    """The box of relative subgoals the controller was trained on (goal units, per dim)."""
    goal_dims: tuple[str, ...] = ("x", "y")
    goal_frame: Literal["relative", "absolute"] = "relative"
    goal_units: str = "m"
    cell_size: float | None = None
    """Metres per grid cell of the task the controller was trained in (published in the interface's
    ``extra``, where the composer reads it to propose a scale adapter); ``None``: not grid-bound."""
    footprint_radius: float | None = None
    """Metres the controlled object needs between its centre and an obstacle (the arm's pushed cube:
    its half size). Published in ``extra``; the composer grows a planner's obstacles by it when the
    planner was trained for a point-like body at another scale."""
    reach: float | None = None
    """Distance (goal units, Euclidean) up to which the controller was trained to reach subgoals, where
    that is shorter than ``goal_bounds`` say (a HAC controller sees what its co-trained planner hands it:
    mostly near subgoals although the planner's window allows far ones). Published in ``extra``; ``None``:
    the half width of ``goal_bounds``. The composer cuts a planner's farther subgoals to this."""
    free_margin: float | None = None
    """Metres of free floor beyond the task's grid on every side (the arm's table: 12.5 cm past its
    9 × 9 grid); ``None``: the grid is walled or ends the world. Published in ``extra``; the composer
    lets a planner use the whole cells of it that the body fits in (``Adapter.margin``)."""
    normalize: bool = False
    """Keep running mean/std of the ``[obs, goal]`` input and standardise it (saved in the state_dict)."""
    norm_clip: float = 5.0
    norm_max_count: float = 1e6
    """Cap on the normaliser's sample count, so that its statistics keep tracking a changing buffer."""
    observes_position: bool = False
    """The policy also sees the body's world position (``goal_dims``, in ``goal_units``) — the flat HRL
    baselines' controller (HAC: both levels see the same state) and, with ``goal_frame="absolute"``, the
    HiDe-A ablation. The network's input is then ``[position, obs, goal]``; ``obs_dim`` and ``observation``
    stay the proprioception alone, and :class:`~hide.hierarchy.HierarchicalAgent` passes the position
    (declared in the interface: ``extra["observes"]``). Left out of :meth:`to_dict` when off, so the
    controllers published before it existed serialise as before."""

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)
        for k in ("obs_dim", "action_dim", "goal_dim", "horizon"):
            v = getattr(self, k)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool):
                raise ValueError(f"ControllerConfig.{k} must be an int, got {v!r}")
            set_(k, int(v))
        if self.obs_dim < 0 or self.action_dim <= 0 or self.goal_dim <= 0 or self.horizon <= 0:
            raise ValueError(f"ControllerConfig: need obs_dim ≥ 0 and action_dim, goal_dim, horizon > 0; got "
                             f"obs_dim={self.obs_dim}, action_dim={self.action_dim}, "
                             f"goal_dim={self.goal_dim}, horizon={self.horizon}")
        if not float(self.action_low) < float(self.action_high):
            raise ValueError(f"ControllerConfig: action_low {self.action_low!r} must be < action_high "
                             f"{self.action_high!r}")
        set_("action_low", float(self.action_low))
        set_("action_high", float(self.action_high))
        hidden = tuple(int(h) for h in self.hidden)
        if not hidden or any(h <= 0 for h in hidden):
            raise ValueError(f"ControllerConfig.hidden must be non-empty positive sizes, got {self.hidden!r}")
        set_("hidden", hidden)
        pairs = _tuple_pairs(self.observation, "ControllerConfig.observation")
        obs = tuple((str(n), int(s)) for n, s in pairs)
        if not obs and self.obs_dim > 0:
            obs = (("obs", self.obs_dim),)
        if sum(s for _, s in obs) != self.obs_dim:
            raise ValueError(f"ControllerConfig.observation sizes {obs} sum to {sum(s for _, s in obs)}, "
                             f"not obs_dim={self.obs_dim}")
        set_("observation", obs)
        bounds = tuple((float(a), float(b)) for a, b in _tuple_pairs(self.goal_bounds, "goal_bounds"))
        if len(bounds) != self.goal_dim or any(a >= b for a, b in bounds):
            raise ValueError(f"ControllerConfig.goal_bounds {bounds} need {self.goal_dim} pairs low<high")
        set_("goal_bounds", bounds)
        dims = tuple(str(d) for d in self.goal_dims)
        if len(dims) != self.goal_dim:
            raise ValueError(f"ControllerConfig.goal_dims {dims} must name goal_dim={self.goal_dim} dims")
        set_("goal_dims", dims)
        if self.goal_frame not in ("relative", "absolute"):
            raise ValueError(f"ControllerConfig.goal_frame must be 'relative' or 'absolute', got "
                             f"{self.goal_frame!r}")
        if not float(self.goal_threshold) > 0:
            raise ValueError(f"ControllerConfig.goal_threshold must be > 0, got {self.goal_threshold!r}")
        set_("goal_threshold", float(self.goal_threshold))
        if self.control_period is not None:
            set_("control_period", float(self.control_period))
        if self.footprint_radius is not None:
            if not float(self.footprint_radius) >= 0:
                raise ValueError(f"ControllerConfig.footprint_radius must be >= 0 metres, got "
                                 f"{self.footprint_radius!r}")
            set_("footprint_radius", float(self.footprint_radius))
        if self.cell_size is not None:
            if not float(self.cell_size) > 0:
                raise ValueError(f"ControllerConfig.cell_size must be > 0 metres, got {self.cell_size!r}")
            set_("cell_size", float(self.cell_size))
        if self.reach is not None:
            if not float(self.reach) > 0:
                raise ValueError(f"ControllerConfig.reach must be > 0, got {self.reach!r}")
            set_("reach", float(self.reach))
        if not isinstance(self.observes_position, bool):
            raise ValueError(f"ControllerConfig.observes_position must be a bool, got {self.observes_position!r}")
        if self.free_margin is not None:
            if not float(self.free_margin) >= 0:
                raise ValueError(f"ControllerConfig.free_margin must be >= 0 metres, got {self.free_margin!r}")
            set_("free_margin", float(self.free_margin))

    @property
    def position_dim(self) -> int:
        """Width of the position input: ``goal_dim`` when :attr:`observes_position`, else 0."""
        return self.goal_dim if self.observes_position else 0

    @property
    def input_obs_dim(self) -> int:
        """Width of the network's observation input: the position (if observed), then the proprioception."""
        return self.position_dim + self.obs_dim

    @property
    def input_dim(self) -> int:
        return self.input_obs_dim + self.goal_dim

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        for k in ("hidden", "goal_dims"):
            d[k] = list(d[k])
        d["observation"] = [[n, s] for n, s in self.observation]
        d["goal_bounds"] = [[a, b] for a, b in self.goal_bounds]
        if not self.observes_position:
            del d["observes_position"]
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ControllerConfig:
        """Rebuild from :meth:`to_dict`; unknown keys are an error (they would be silently dropped)."""
        return config_from_dict(cls, data)


@dataclass(frozen=True)
class DDPGConfig:
    """Learner hyper-parameters (defaults: the reference implementation's controller)."""

    lr_actor: float = 1e-3
    lr_critic: float = 1e-3
    gamma: float = 0.98
    tau: float = 0.05
    batch_size: int = 1024
    noise: float = 0.1
    """Gaussian exploration std as a fraction of the action half-range ((high − low)/2)."""
    random_action_prob: float = 0.2
    critic_hidden: tuple[int, ...] | None = None
    """Critic hidden sizes; ``None`` → the controller's ``hidden``."""
    q_init: float = 0.067
    """Optimistic initial value: an untrained critic says Q ≈ −q_init."""
    clip_target: bool = True
    warmup: int = 250
    """No gradient steps while the buffer holds fewer transitions (Polyak steps still run, as in HAC)."""
    target_init: Literal["independent", "copy"] = "independent"
    """``independent``: targets start from their own random init (the reference code); ``copy``: θ' = θ."""
    fused_adam: bool = True
    backend: Literal["manual", "autograd"] = "manual"
    """``manual``: hand-written backward passes for the two small MLPs (no autograd graph, fewer ops; checked
    against autograd in the tests); ``autograd``: the plain torch formulation, kept as the reference."""
    seed: int = 0
    """Seeds the critic and target initialisation (the controller is initialised by its creator)."""
    bc_weight: float = 0.0
    """Weight of the Q-filtered behaviour-cloning term on demonstration rows (Nair et al. 2018,
    "Overcoming exploration in RL with demonstrations"): ``λ·mean‖π(s,g) − a_demo‖²`` over the demo
    rows, counting only those where the critic rates the demonstrated action above the actor's. Used
    when ``updates`` is given a demonstration buffer, or an ``expert`` (then toward its labels on every
    row); 0 turns the term off (demonstrations are then plain off-policy data)."""
    demo_batch_size: int = 128
    """Demonstration rows appended to every batch when a demonstration buffer is given."""

    def __post_init__(self) -> None:
        if not 0.0 < self.tau <= 1.0:
            raise ValueError(f"DDPGConfig.tau must be in (0, 1], got {self.tau!r}")
        if not 0.0 <= self.gamma <= 1.0:
            raise ValueError(f"DDPGConfig.gamma must be in [0, 1], got {self.gamma!r}")
        if int(self.batch_size) <= 0:
            raise ValueError(f"DDPGConfig.batch_size must be positive, got {self.batch_size!r}")
        if not 0.0 <= self.random_action_prob <= 1.0:
            raise ValueError(f"DDPGConfig.random_action_prob must be in [0,1]: {self.random_action_prob}")
        if self.noise < 0:
            raise ValueError(f"DDPGConfig.noise must be ≥ 0, got {self.noise!r}")
        if self.target_init not in ("independent", "copy"):
            raise ValueError(f"DDPGConfig.target_init must be independent or copy, got {self.target_init!r}")
        if self.backend not in ("manual", "autograd"):
            raise ValueError(f"DDPGConfig.backend must be manual or autograd, got {self.backend!r}")
        if self.bc_weight < 0 or int(self.demo_batch_size) < 0:
            raise ValueError(f"DDPGConfig: need bc_weight >= 0 and demo_batch_size >= 0, got "
                             f"{self.bc_weight!r}, {self.demo_batch_size!r}")
        if self.critic_hidden is not None:
            object.__setattr__(self, "critic_hidden", tuple(int(h) for h in self.critic_hidden))

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        if d["critic_hidden"] is not None:
            d["critic_hidden"] = list(d["critic_hidden"])
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> DDPGConfig:
        """Rebuild from :meth:`to_dict`; unknown keys are an error."""
        return config_from_dict(cls, data)

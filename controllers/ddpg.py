"""Goal-conditioned DDPG control layer (HiDe's lowest level).

* :class:`Controller` is the published policy: an actor MLP ``[proprio obs, relative goal] → action``
  (ReLU hidden layers, ``tanh`` output scaled to the action bounds), optionally with a running input
  normaliser that is part of its ``state_dict``.
* :class:`DDPGLearner` owns what only training needs: the critic with a bounded Q,
  ``Q = −H·sigmoid(z + q_offset)`` with ``q_offset = −ln(H/q_init − 1)`` (so the untrained critic is
  optimistic, ``Q ≈ −q_init``, and every value lies in ``(−H, 0)``), target networks moved by Polyak
  averaging, Adam optimisers, exploration noise and flat safetensors checkpoints.

Learning (per update, one batch): ``y = clip(r + γ(1−done)·Q'(s', g', π'(s', g')), −H, 0)``; critic MSE
to ``y``; actor maximises ``Q(s, g, π(s, g))`` under the just-updated critic; targets ``θ' ← θ' + τ(θ − θ')``.

Speed matters (the learner bounds training speed): the update uses fused Adam, ``set_to_none`` grads,
an actor backward restricted to the actor's parameters (no critic weight gradients are formed for the
actor loss), in-place ReLU/clamp and one ``torch._foreach_lerp_`` over all target tensors. ``act`` at
batch 1 runs in numpy on views of the parameters (no autograd or dispatcher overhead per env step).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from hide_registry.configs import config_from_dict
from hide_registry.interface import ActionSpec, InterfaceSpec, ObservationField, SubgoalSpec, TensorSpec

__all__ = ["ControllerConfig", "Controller", "Critic", "DDPGConfig", "DDPGLearner", "MLP", "q_offset"]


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


# ============================================================================ configs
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
    normalize: bool = False
    """Keep running mean/std of the ``[obs, goal]`` input and standardise it (saved in the state_dict)."""
    norm_clip: float = 5.0
    norm_max_count: float = 1e6
    """Cap on the normaliser's sample count, so that its statistics keep tracking a changing buffer."""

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

    @property
    def input_dim(self) -> int:
        return self.obs_dim + self.goal_dim

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        for k in ("hidden", "goal_dims"):
            d[k] = list(d[k])
        d["observation"] = [[n, s] for n, s in self.observation]
        d["goal_bounds"] = [[a, b] for a, b in self.goal_bounds]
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


# ============================================================================ networks
class MLP(nn.Module):
    """``in → hidden… → out`` with ReLU. Hidden layers use torch's default init, U(±1/√fan_in) for weight
    and bias; the output layer U(±out_init) so that initial outputs are ≈ 0 (the reference's init)."""

    def __init__(self, in_dim: int, hidden: Sequence[int], out_dim: int, out_init: float = 3e-3) -> None:
        super().__init__()
        sizes = [in_dim, *hidden, out_dim]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(sizes[:-1], sizes[1:], strict=True))
        last = self.layers[-1]
        nn.init.uniform_(last.weight, -out_init, out_init)
        nn.init.uniform_(last.bias, -out_init, out_init)
        if in_dim == 0:
            # a zero-width input has fan_in 0: default init divides by it, so give the bias a plain range
            nn.init.uniform_(self.layers[0].bias, -1.0, 1.0)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        *hidden, last = self.layers
        for layer in hidden:
            # in place: linear's backward needs its input, not its output, so relu_ is safe under autograd
            x = torch.relu_(F.linear(x, layer.weight, layer.bias))
        return F.linear(x, last.weight, last.bias)


# threshold_backward(grad, relu_output, 0) = grad · [output > 0]: the kernel autograd itself uses for ReLU,
# several times faster here than a boolean-mask multiply
_relu_backward = torch.ops.aten.threshold_backward


def _mlp_forward_saving(mlp: MLP, x: torch.Tensor) -> tuple[list[torch.Tensor], torch.Tensor]:
    """Forward without autograd, keeping each layer's input (what the weight gradients need)."""
    inputs = [x]
    *hidden, last = mlp.layers
    for layer in hidden:
        x = torch.addmm(layer.bias, x, layer.weight.t()).relu_()
        inputs.append(x)
    return inputs, torch.addmm(last.bias, x, last.weight.t())


def _mlp_backward(mlp: MLP, inputs: list[torch.Tensor], grad_out: torch.Tensor,
                  weights: bool = True) -> torch.Tensor:
    """Backward of :func:`_mlp_forward_saving`. Returns the gradient w.r.t. the first layer's output
    (its pre-activation); with ``weights`` it also writes ∂/∂W, ∂/∂b into every parameter's ``.grad``
    (overwriting). The input gradient itself is left to the caller, who may need only some columns."""
    d = grad_out
    layers = mlp.layers
    for i in range(len(layers) - 1, -1, -1):
        layer = layers[i]
        if weights:
            torch.mm(d.t(), inputs[i], out=layer.weight.grad)
            torch.sum(d, 0, out=layer.bias.grad)
        if i == 0:
            return d
        d = _relu_backward(d @ layer.weight, inputs[i], 0)
    return d


class Controller(nn.Module):
    """The goal-conditioned actor: ``π(obs, goal_rel) = tanh(MLP([obs, goal])) · scale + offset``."""

    LAYER_TYPE = "hide.controller.ddpg"

    def __init__(self, config: ControllerConfig, seed: int | None = None) -> None:
        super().__init__()
        if not isinstance(config, ControllerConfig):
            raise TypeError(f"Controller needs a ControllerConfig, got {type(config).__name__}")
        self.config = config
        with torch.random.fork_rng(devices=[], enabled=seed is not None):
            if seed is not None:
                torch.manual_seed(seed)
            self.net = MLP(config.input_dim, config.hidden, config.action_dim)
        self.action_scale = (config.action_high - config.action_low) / 2.0
        self.action_offset = (config.action_high + config.action_low) / 2.0
        if config.normalize:
            d = config.input_dim
            self.register_buffer("norm_mean", torch.zeros(d))
            self.register_buffer("norm_var", torch.ones(d))
            self.register_buffer("norm_count", torch.zeros(()))
        self._np_key: tuple[int, ...] | None = None
        self._np_layers: list[tuple[np.ndarray, np.ndarray]] = []
        self._np_norm: tuple[np.ndarray, np.ndarray] | None = None

    # ---------------------------------------------------------------- torch path
    def normalize_input(self, obs: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """``[obs, goal]`` concatenated (and standardised when the config asks for it)."""
        x = torch.cat([obs, goal], dim=-1) if self.config.obs_dim else goal
        if self.config.normalize:
            std = self.norm_var.clamp_min(1e-8).sqrt()
            x = ((x - self.norm_mean) / std).clamp_(-self.config.norm_clip, self.config.norm_clip)
        return x

    def act_input(self, x: torch.Tensor) -> torch.Tensor:
        """The action for an already-prepared input (output of :meth:`normalize_input`)."""
        a = torch.tanh(self.net(x))
        if self.action_scale != 1.0 or self.action_offset != 0.0:
            a = a * self.action_scale + self.action_offset
        return a

    def forward(self, obs: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """Batched greedy action ``(B, action_dim)`` for ``obs (B, obs_dim)`` and ``goal (B, goal_dim)``."""
        return self.act_input(self.normalize_input(obs, goal))

    @torch.no_grad()
    def update_normalizer(self, obs: torch.Tensor, goal: torch.Tensor) -> None:
        """Fold a batch into the running mean/variance (Chan's parallel formula); no-op unless normalising."""
        if not self.config.normalize:
            return
        x = torch.cat([obs, goal], dim=-1) if self.config.obs_dim else goal
        x = x.reshape(-1, self.config.input_dim).float()
        n_b = float(x.shape[0])
        if n_b == 0:
            return
        mean_b = x.mean(0)
        var_b = x.var(0, unbiased=False)
        n_a = float(self.norm_count)
        n = n_a + n_b
        delta = mean_b - self.norm_mean
        new_mean = self.norm_mean + delta * (n_b / n)
        new_var = (self.norm_var * n_a + var_b * n_b + delta.square() * (n_a * n_b / n)) / n
        # copy_ (not rebinding) keeps the numpy views used by act() valid
        self.norm_mean.copy_(new_mean)
        self.norm_var.copy_(new_var)
        self.norm_count.fill_(min(n, self.config.norm_max_count))

    # ---------------------------------------------------------------- numpy path
    def _numpy_params(self) -> list[tuple[np.ndarray, np.ndarray]]:
        tensors = [t for layer in self.net.layers for t in (layer.weight, layer.bias)]
        if self.config.normalize:
            tensors += [self.norm_mean, self.norm_var]
        key = tuple(t.data_ptr() for t in tensors)
        if key != self._np_key:
            # numpy views share memory with the parameters: optimiser steps and load_state_dict write in
            # place, so the views stay current; a rebinding (e.g. .to()) changes a data_ptr and rebuilds.
            if any(t.device.type != "cpu" or t.dtype != torch.float32 for t in tensors):
                raise RuntimeError("Controller.act needs float32 CPU parameters; use forward() otherwise")
            self._np_layers = [(layer.weight.detach().numpy().T, layer.bias.detach().numpy())
                               for layer in self.net.layers]
            self._np_norm = ((self.norm_mean.numpy(), self.norm_var.numpy())
                             if self.config.normalize else None)
            self._np_key = key
        return self._np_layers

    def act(self, obs: Any, goal: Any) -> np.ndarray:
        """Greedy action(s), numpy in and out: ``obs (obs_dim,)`` + ``goal (goal_dim,)`` → ``(action_dim,)``,
        or batched ``(B, ·)`` → ``(B, action_dim)``. ``obs`` may be ``None`` when ``obs_dim == 0``."""
        cfg = self.config
        g = np.asarray(goal, dtype=np.float32)
        single = g.ndim == 1
        g2 = g.reshape(-1, cfg.goal_dim) if g.size or cfg.goal_dim else g
        if g2.shape[-1] != cfg.goal_dim:
            raise ValueError(f"Controller.act: goal has shape {g.shape}, expected (…, {cfg.goal_dim})")
        b = g2.shape[0]
        if cfg.obs_dim:
            o = np.asarray(obs, dtype=np.float32)
            if o.size != b * cfg.obs_dim:
                raise ValueError(f"Controller.act: obs has shape {o.shape}, expected ({b}, {cfg.obs_dim})")
            x = np.concatenate([o.reshape(b, cfg.obs_dim), g2], axis=1)
        else:
            x = g2
        layers = self._numpy_params()
        if self._np_norm is not None:
            mean, var = self._np_norm
            x = np.clip((x - mean) / np.sqrt(np.maximum(var, 1e-8)), -cfg.norm_clip, cfg.norm_clip)
        for w_t, bias in layers[:-1]:
            x = x @ w_t
            x += bias
            np.maximum(x, 0.0, out=x)
        w_t, bias = layers[-1]
        a = np.tanh(x @ w_t + bias)
        if self.action_scale != 1.0 or self.action_offset != 0.0:
            a = a * np.float32(self.action_scale) + np.float32(self.action_offset)
        return a[0] if single else a

    # ---------------------------------------------------------------- registry
    def interface(self) -> InterfaceSpec:
        """The controller's published interface: goal = relative subgoal, proprio observation, action."""
        cfg = self.config
        return InterfaceSpec(
            kind="controller",
            body=cfg.body,
            subgoal=SubgoalSpec(dims=cfg.goal_dims, frame=cfg.goal_frame, units=cfg.goal_units,
                                bounds=cfg.goal_bounds, threshold=cfg.goal_threshold),
            inputs=(TensorSpec("observation", (cfg.obs_dim,), "float32",
                               "proprioceptive observation, laid out as `observation`"),
                    TensorSpec("goal", (cfg.goal_dim,), "float32",
                               f"subgoal ({cfg.goal_frame} to the body position, {cfg.goal_units})")),
            outputs=(TensorSpec("action", (cfg.action_dim,), "float32",
                                f"action in [{cfg.action_low}, {cfg.action_high}]"),),
            observation=tuple(ObservationField(n, s) for n, s in cfg.observation),
            action=ActionSpec(dim=cfg.action_dim, low=cfg.action_low, high=cfg.action_high),
            control_period=cfg.control_period,
            horizon=cfg.horizon,
            extra={"hidden": list(cfg.hidden), "normalize": cfg.normalize,
                   "policy": "tanh(MLP([obs, goal])) * scale + offset",
                   **({} if cfg.cell_size is None else {"cell_size": cfg.cell_size}),
                   **({} if cfg.footprint_radius is None else {"footprint_radius": cfg.footprint_radius})},
        )


class Critic(nn.Module):
    """``Q(x, a) = −H·sigmoid(MLP([x, a]) + q_offset)`` ∈ (−H, 0), ``x`` the controller's prepared input."""

    def __init__(self, input_dim: int, action_dim: int, hidden: Sequence[int], horizon: int,
                 q_init: float = 0.067) -> None:
        super().__init__()
        self.horizon = float(horizon)
        self.offset = q_offset(horizon, q_init)
        self.net = MLP(input_dim + action_dim, hidden, 1)

    def forward(self, x: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        z = self.net(torch.cat([x, action], dim=-1)).squeeze(-1)
        return torch.sigmoid(z + self.offset) * -self.horizon


# ============================================================================ learner
_BATCH_KEYS = ("obs", "goal", "action", "reward", "next_obs", "next_goal", "done")


class DDPGLearner:
    """Trains a :class:`Controller` with DDPG: critic, targets, optimisers, exploration and checkpoints."""

    def __init__(self, controller: Controller, config: DDPGConfig | None = None,
                 augment: Callable[[dict[str, torch.Tensor], np.random.Generator], dict[str, torch.Tensor]]
                 | None = None) -> None:
        self.controller = controller
        self.config = config = config or DDPGConfig()
        self.augment = augment
        """Applied to every batch drawn from the replay buffer (not to demonstrations), e.g. a
        :class:`controllers.symmetry.SymmetryAugmentation`."""
        cc = controller.config
        hidden = config.critic_hidden or cc.hidden
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(config.seed)
            self.critic = Critic(cc.input_dim, cc.action_dim, hidden, cc.horizon, config.q_init)
            self.target_actor = Controller(cc)
            self.target_critic = Critic(cc.input_dim, cc.action_dim, hidden, cc.horizon, config.q_init)
        if config.target_init == "copy":
            self.target_actor.load_state_dict(controller.state_dict())
            self.target_critic.load_state_dict(self.critic.state_dict())
        for p in (*self.target_actor.parameters(), *self.target_critic.parameters()):
            p.requires_grad_(False)
        self.actor_params = list(controller.net.parameters())
        self.critic_params = list(self.critic.parameters())
        self._online = self.actor_params + self.critic_params
        self._targets = list(self.target_actor.net.parameters()) + list(self.target_critic.parameters())
        fused = config.fused_adam or None
        self.actor_opt = torch.optim.Adam(self.actor_params, lr=config.lr_actor, fused=fused)
        self.critic_opt = torch.optim.Adam(self.critic_params, lr=config.lr_critic, fused=fused)
        self.num_updates = 0
        """Gradient steps taken (Polyak-only warm-up steps not counted)."""
        self._sync_target_normalizer()

    # ---------------------------------------------------------------- helpers
    @property
    def horizon(self) -> int:
        return self.controller.config.horizon

    def _sync_target_normalizer(self) -> None:
        # the normaliser is data statistics, not a learned weight: the target actor uses the same one
        if self.controller.config.normalize:
            for name in ("norm_mean", "norm_var", "norm_count"):
                getattr(self.target_actor, name).copy_(getattr(self.controller, name))

    @torch.no_grad()
    def polyak(self) -> None:
        """One soft target step ``θ' ← θ' + τ(θ − θ')`` over all target tensors in one fused call."""
        torch._foreach_lerp_(self._targets, self._online, self.config.tau)

    def _check_batch(self, batch: Mapping[str, torch.Tensor]) -> None:
        missing = [k for k in _BATCH_KEYS if k not in batch]
        if missing:
            raise KeyError(f"DDPG batch is missing {missing}; it needs {list(_BATCH_KEYS)}")

    # ---------------------------------------------------------------- update
    def _update(self, batch: Mapping[str, torch.Tensor], n_demo: int = 0, q_filter: bool = True,
                labels: torch.Tensor | None = None) -> torch.Tensor:
        """One gradient step on critic and actor + Polyak; returns metrics as one detached tensor.

        ``n_demo``: the batch's last rows are demonstrations; ``labels``: an expert's action for every row
        (either makes a behaviour-cloning term, which needs autograd)."""
        cloning = self.config.bc_weight > 0 and (n_demo or labels is not None)
        if self.config.backend == "manual" and not cloning:
            return self._update_manual(batch)
        return self._update_autograd(batch, n_demo, q_filter, labels)

    def _inputs_and_target(self, batch: Mapping[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Normalised inputs ``x`` and the Bellman target ``y = r + γ(1 − done)Q'(s', g', π'(s', g'))``,
        clipped to [−H, 0] (shared by both backends; call under ``no_grad``)."""
        ctrl, cfg, h = self.controller, self.config, float(self.horizon)
        obs, goal = batch["obs"], batch["goal"]
        reward = batch["reward"].reshape(-1).float()
        not_done = 1.0 - batch["done"].reshape(-1).float()
        if ctrl.config.normalize:
            ctrl.update_normalizer(obs, goal)
            self._sync_target_normalizer()
        x_next = self.target_actor.normalize_input(batch["next_obs"], batch["next_goal"])
        q_next = self.target_critic(x_next, self.target_actor.act_input(x_next))
        y = torch.addcmul(reward, not_done, q_next, value=cfg.gamma)
        if cfg.clip_target:
            y.clamp_(-h, 0.0)
        return ctrl.normalize_input(obs, goal), y

    def _update_autograd(self, batch: Mapping[str, torch.Tensor], n_demo: int = 0,
                         q_filter: bool = True, labels: torch.Tensor | None = None) -> torch.Tensor:
        """The update written with autograd (the reference formulation), plus the behaviour-cloning term
        when ``bc_weight > 0``: toward ``labels`` on every row if given (an expert queried on the sampled
        states: DAgger's aggregation, Ross et al. 2011), else toward the demonstrated actions on the last
        ``n_demo`` rows; Q-filtered unless ``q_filter`` is off."""
        ctrl = self.controller
        action = batch["action"]
        with torch.no_grad():
            x, y = self._inputs_and_target(batch)

        q = self.critic(x, action)
        critic_loss = F.mse_loss(q, y)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()

        # actor: maximise Q under the just-updated critic; backward only into the actor's parameters, so the
        # critic's weight gradients (3 matmuls per layer pair) are never formed for this loss
        pi = ctrl.act_input(x)
        actor_loss = -self.critic(x, pi).mean()
        if self.config.bc_weight > 0 and (n_demo or labels is not None):
            if labels is not None:
                xd, ad, pid = x, labels, pi
            else:
                xd, ad, pid = x[-n_demo:], action[-n_demo:], pi[-n_demo:]
            sq = (pid - ad).square().sum(-1)
            if q_filter:
                with torch.no_grad():
                    better = (self.critic(xd, ad) > self.critic(xd, pid)).float()
                sq = sq * better
            bc = sq.mean()
            actor_loss = actor_loss + self.config.bc_weight * bc
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward(inputs=self.actor_params)
        self.actor_opt.step()

        self.polyak()
        self.num_updates += 1
        return torch.stack([critic_loss.detach(), actor_loss.detach(), q.detach().mean(), y.mean()])

    @torch.no_grad()
    def _update_manual(self, batch: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """:meth:`_update_autograd` with the two backward passes written out (same maths, fewer ops).

        With ``Q = −H·s``, ``s = sigmoid(z + off)``: ``∂Q/∂z = −H·s(1 − s)``. Critic loss
        ``mean((Q − y)²)`` → ``∂/∂z = (2/B)(Q − y)·(−H)s(1 − s)``; actor loss ``−mean Q`` →
        ``∂/∂z = (H/B)s(1 − s)``, carried through the critic to its action inputs, then through
        ``a = tanh(u)·scale + offset`` (``∂a/∂u = scale·(1 − tanh²u)``) into the actor."""
        ctrl, h = self.controller, float(self.horizon)
        action = batch["action"]
        x, y = self._inputs_and_target(batch)
        for p in self._online:
            if p.grad is None:                 # after an autograd update (set_to_none) or a fresh start
                p.grad = torch.zeros_like(p)
        critic, off = self.critic, self.critic.offset
        n = float(x.shape[0])

        inputs, z = _mlp_forward_saving(critic.net, torch.cat([x, action], dim=-1))
        s = torch.sigmoid(z.squeeze(-1) + off)
        q = s * -h
        diff = q - y
        critic_loss = diff.square().mean()
        dz = (diff * s * (1.0 - s)).mul_(-2.0 * h / n).unsqueeze(-1)
        _mlp_backward(critic.net, inputs, dz)
        self.critic_opt.step()

        a_inputs, u = _mlp_forward_saving(ctrl.net, x)
        t = torch.tanh(u)
        a = t * ctrl.action_scale + ctrl.action_offset if ctrl.action_scale != 1.0 or ctrl.action_offset else t
        c_inputs, z = _mlp_forward_saving(critic.net, torch.cat([x, a], dim=-1))
        s = torch.sigmoid(z.squeeze(-1) + off)
        actor_loss = s.mean() * h
        dz = (s * (1.0 - s)).mul_(h / n).unsqueeze(-1)
        d_pre1 = _mlp_backward(critic.net, c_inputs, dz, weights=False)
        # only the action columns of the critic's first layer lead back into the actor
        da = d_pre1 @ critic.net.layers[0].weight[:, x.shape[1]:]
        du = da.mul_(1.0 - t * t)
        if ctrl.action_scale != 1.0:
            du.mul_(ctrl.action_scale)
        _mlp_backward(ctrl.net, a_inputs, du)
        self.actor_opt.step()

        self.polyak()
        self.num_updates += 1
        return torch.stack([critic_loss, actor_loss, q.mean(), y.mean()])

    _METRICS = ("critic_loss", "actor_loss", "q_mean", "target_mean")

    def update(self, batch: Mapping[str, torch.Tensor]) -> dict[str, float]:
        """One DDPG update on ``batch`` (tensors ``obs, goal, action, reward, next_obs, next_goal, done``)."""
        self._check_batch(batch)
        m = self._update(batch).tolist()
        return dict(zip(self._METRICS, m, strict=True))

    def updates(self, buffer: Any, n: int, rng: np.random.Generator,
                batch_size: int | None = None, demos: Any = None, q_filter: bool = True,
                expert: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None = None) -> dict[str, float]:
        """``n`` updates on batches sampled uniformly (with replacement) from ``buffer``.

        ``demos``: a buffer of demonstration transitions; ``demo_batch_size`` of its rows join every
        batch (and the behaviour-cloning term reads them). ``expert(obs, goal) → actions``: label every
        row of every batch, and clone those labels instead of the demonstrated actions.
        ``q_filter=False`` clones every label — for while the critic has seen only demonstrations: it then
        rates any other action by its optimistic initial value, and the filter would block all cloning.
        While ``len(buffer) < warmup`` only the Polyak steps run (as in HAC). Returns mean metrics plus
        ``updates`` (gradient steps taken)."""
        bs = int(batch_size or self.config.batch_size)
        if len(buffer) < self.config.warmup:
            for _ in range(n):
                self.polyak()
            return {"updates": 0.0}
        n_demo = self.config.demo_batch_size if demos is not None and len(demos) else 0
        acc = []
        for _ in range(n):
            batch = buffer.sample(bs, rng)
            if self.augment is not None:
                batch = self.augment(batch, rng)
            if n_demo:
                extra = demos.sample(n_demo, rng)
                batch = {k: torch.cat([batch[k], extra[k]]) for k in _BATCH_KEYS}
            if not acc:
                self._check_batch(batch)
            labels = None if expert is None else expert(batch["obs"], batch["goal"])
            acc.append(self._update(batch, n_demo, q_filter, labels))
        means = torch.stack(acc).mean(0).tolist() if acc else [float("nan")] * len(self._METRICS)
        out = dict(zip(self._METRICS, means, strict=True))
        out["updates"] = float(n)
        return out

    # ---------------------------------------------------------------- acting
    def explore(self, action: Any, rng: np.random.Generator) -> np.ndarray:
        """Exploration around a greedy action (per row): with probability ``random_action_prob`` a uniform
        random action, else ``action + N(0, (noise·half_range)²)``; clipped to the bounds."""
        cc, cfg = self.controller.config, self.config
        a = np.asarray(action, dtype=np.float64)
        single = a.ndim == 1
        a2 = a.reshape(-1, cc.action_dim)
        half = (cc.action_high - cc.action_low) / 2.0
        # draw every random number regardless of branch, so the rng stream does not depend on outcomes
        pick_random = rng.random(a2.shape[0]) < cfg.random_action_prob
        noisy = a2 + rng.normal(0.0, cfg.noise * half, size=a2.shape)
        uniform = rng.uniform(cc.action_low, cc.action_high, size=a2.shape)
        out = np.clip(np.where(pick_random[:, None], uniform, noisy), cc.action_low, cc.action_high)
        out = out.astype(np.float32)
        return out[0] if single else out

    @torch.inference_mode()
    def q_value(self, obs: Any, goal: Any, action: Any = None) -> np.ndarray | float:
        """Target-network Q(s, g, a) ∈ [−H, 0], numpy in/out; ``action=None`` → the target actor's action.

        Used by the planner's Q-penalty rule (a subgoal the controller believed reachable but missed)."""
        cc = self.controller.config
        g = torch.as_tensor(np.asarray(goal, dtype=np.float32))
        single = g.ndim == 1
        g = g.reshape(-1, cc.goal_dim)
        o = torch.as_tensor(np.asarray(obs if cc.obs_dim else np.zeros((g.shape[0], 0)), dtype=np.float32))
        o = o.reshape(g.shape[0], cc.obs_dim)
        x = self.target_actor.normalize_input(o, g)
        a = (self.target_actor.act_input(x) if action is None
             else torch.as_tensor(np.asarray(action, dtype=np.float32)).reshape(g.shape[0], cc.action_dim))
        q = self.target_critic(x, a).numpy()
        return float(q[0]) if single else q

    # ---------------------------------------------------------------- checkpoints
    def _modules(self) -> dict[str, nn.Module]:
        return {"actor": self.controller, "critic": self.critic,
                "target_actor": self.target_actor, "target_critic": self.target_critic}

    def _optims(self) -> dict[str, tuple[torch.optim.Optimizer, list[torch.Tensor]]]:
        return {"optim_actor": (self.actor_opt, self.actor_params),
                "optim_critic": (self.critic_opt, self.critic_params)}

    def checkpoint_tensors(self) -> dict[str, torch.Tensor]:
        """Flat ``{name: tensor}`` of networks, targets, Adam moments/steps and the update count —
        ready for ``safetensors.torch.save_file`` (cloned, contiguous, nothing pickled)."""
        out: dict[str, torch.Tensor] = {}
        for prefix, mod in self._modules().items():
            for k, v in mod.state_dict().items():
                out[f"{prefix}/{k}"] = v.detach().clone().contiguous()
        for prefix, (opt, params) in self._optims().items():
            for i, p in enumerate(params):
                for k, v in opt.state.get(p, {}).items():
                    out[f"{prefix}/{i}/{k}"] = torch.as_tensor(v).detach().clone().contiguous()
        out["meta/num_updates"] = torch.tensor(self.num_updates, dtype=torch.int64)
        return out

    def load_checkpoint_tensors(self, tensors: Mapping[str, torch.Tensor]) -> None:
        """Restore :meth:`checkpoint_tensors` output exactly (strict: missing or extra keys are errors)."""
        tensors = dict(tensors)
        seen: set[str] = set()
        for prefix, mod in self._modules().items():
            own = mod.state_dict()
            sub = {k: tensors[f"{prefix}/{k}"] for k in own if f"{prefix}/{k}" in tensors}
            missing = [f"{prefix}/{k}" for k in own if k not in sub]
            if missing:
                raise KeyError(f"DDPG checkpoint is missing {missing}")
            for k, v in sub.items():
                if v.shape != own[k].shape:
                    raise ValueError(f"DDPG checkpoint {prefix}/{k}: shape {tuple(v.shape)}, "
                                     f"expected {tuple(own[k].shape)}")
            mod.load_state_dict(sub, strict=True)
            seen.update(f"{prefix}/{k}" for k in sub)
        for prefix, (opt, params) in self._optims().items():
            state: dict[int, dict[str, torch.Tensor]] = {}
            for key in [k for k in tensors if k.startswith(prefix + "/")]:
                _, idx, name = key.split("/", 2)
                if not idx.isdigit() or int(idx) >= len(params):
                    raise KeyError(f"DDPG checkpoint key {key!r} names no {prefix} parameter")
                state.setdefault(int(idx), {})[name] = tensors[key].clone()
                seen.add(key)
            if state and set(state) != set(range(len(params))):
                raise KeyError(f"DDPG checkpoint {prefix} has state for parameters {sorted(state)}, "
                               f"expected all of 0..{len(params) - 1}")
            opt.state.clear()
            if state:
                opt.load_state_dict({"state": state, "param_groups": opt.state_dict()["param_groups"]})
        if "meta/num_updates" not in tensors:
            raise KeyError("DDPG checkpoint is missing 'meta/num_updates'")
        seen.add("meta/num_updates")
        extra = sorted(set(tensors) - seen)
        if extra:
            raise KeyError(f"DDPG checkpoint has unexpected keys {extra}")
        self.num_updates = int(tensors["meta/num_updates"])
        for p in (*self.target_actor.parameters(), *self.target_critic.parameters()):
            p.requires_grad_(False)

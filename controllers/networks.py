"""Networks of the DDPG control layer: :class:`MLP`, the published policy :class:`Controller` (actor,
optional input normaliser, numpy acting at batch 1) and the bounded :class:`Critic`; the hand-written
MLP forward/backward the learner's manual backend uses."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from hide.controllers.configs import ControllerConfig, q_offset
from hide.interface import ActionSpec, InterfaceSpec, ObservationField, SubgoalSpec, TensorSpec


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


def mlp_forward_saving(mlp: MLP, x: torch.Tensor) -> tuple[list[torch.Tensor], torch.Tensor]:
    """Forward without autograd, keeping each layer's input (what the weight gradients need)."""
    inputs = [x]
    *hidden, last = mlp.layers
    for layer in hidden:
        x = torch.addmm(layer.bias, x, layer.weight.t()).relu_()
        inputs.append(x)
    return inputs, torch.addmm(last.bias, x, last.weight.t())


def mlp_backward(mlp: MLP, inputs: list[torch.Tensor], grad_out: torch.Tensor,
                  weights: bool = True) -> torch.Tensor:
    """Backward of :func:`mlp_forward_saving`. Returns the gradient w.r.t. the first layer's output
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


CONTROLLER_OBSERVES_POSITION = ("position", "proprioception", "goal")
"""``interface.extra["observes"]`` of a controller that sees its world position (absent: proprioception and
goal only, every controller published before the option existed)."""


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
        """``[obs, goal]`` concatenated (and standardised when the config asks for it); ``obs`` is
        ``[position, proprioception]`` (``input_obs_dim`` wide) for a controller that observes its position."""
        x = torch.cat([obs, goal], dim=-1) if self.config.input_obs_dim else goal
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
        x = torch.cat([obs, goal], dim=-1) if self.config.input_obs_dim else goal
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

    def act(self, obs: Any, goal: Any, position: Any = None) -> np.ndarray:
        """Greedy action(s), numpy in and out: ``obs (obs_dim,)`` + ``goal (goal_dim,)`` → ``(action_dim,)``,
        or batched ``(B, ·)`` → ``(B, action_dim)``. ``obs`` may be ``None`` when ``obs_dim == 0``.
        ``position`` (``(goal_dim,)`` or ``(B, goal_dim)``, world): required by a controller that
        :attr:`~ControllerConfig.observes_position`, refused by one that does not."""
        cfg = self.config
        g = np.asarray(goal, dtype=np.float32)
        single = g.ndim == 1
        g2 = g.reshape(-1, cfg.goal_dim) if g.size or cfg.goal_dim else g
        if g2.shape[-1] != cfg.goal_dim:
            raise ValueError(f"Controller.act: goal has shape {g.shape}, expected (…, {cfg.goal_dim})")
        b = g2.shape[0]
        parts = []
        if cfg.observes_position:
            if position is None:
                raise ValueError("Controller.act: this controller observes its position; pass position=")
            p = np.asarray(position, dtype=np.float32)
            if p.size != b * cfg.goal_dim:
                raise ValueError(f"Controller.act: position has shape {p.shape}, expected ({b}, {cfg.goal_dim})")
            parts.append(p.reshape(b, cfg.goal_dim))
        elif position is not None:
            raise ValueError("Controller.act: this controller does not observe its position (position= given)")
        if cfg.obs_dim:
            o = np.asarray(obs, dtype=np.float32)
            if o.size != b * cfg.obs_dim:
                raise ValueError(f"Controller.act: obs has shape {o.shape}, expected ({b}, {cfg.obs_dim})")
            parts.append(o.reshape(b, cfg.obs_dim))
        x = np.concatenate([*parts, g2], axis=1) if parts else g2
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
            inputs=(*((TensorSpec("position", (cfg.goal_dim,), "float32",
                                  f"the body's world position ({', '.join(cfg.goal_dims)}, {cfg.goal_units})"),)
                      if cfg.observes_position else ()),
                    TensorSpec("observation", (cfg.obs_dim,), "float32",
                               "proprioceptive observation, laid out as `observation`"),
                    TensorSpec("goal", (cfg.goal_dim,), "float32",
                               f"subgoal (world position, {cfg.goal_units})" if cfg.goal_frame == "absolute" else
                               f"subgoal ({cfg.goal_frame} to the body position, {cfg.goal_units})")),
            outputs=(TensorSpec("action", (cfg.action_dim,), "float32",
                                f"action in [{cfg.action_low}, {cfg.action_high}]"),),
            observation=tuple(ObservationField(n, s) for n, s in cfg.observation),
            action=ActionSpec(dim=cfg.action_dim, low=cfg.action_low, high=cfg.action_high),
            control_period=cfg.control_period,
            horizon=cfg.horizon,
            extra={"hidden": list(cfg.hidden), "normalize": cfg.normalize,
                   **({"policy": "tanh(MLP([position, obs, goal])) * scale + offset",
                       "observes": list(CONTROLLER_OBSERVES_POSITION)} if cfg.observes_position else
                      {"policy": "tanh(MLP([obs, goal])) * scale + offset"}),
                   **({} if cfg.cell_size is None else {"cell_size": cfg.cell_size}),
                   **{k: getattr(cfg, k) for k in ("footprint_radius", "reach", "free_margin")
                      if getattr(cfg, k) is not None}},
        )


CRITIC_HEADS = ("bounded", "linear")
"""Output heads of :class:`Critic`: ``bounded`` (``Q = −H·sigmoid(z + off)``, the DDPG control layer's, made
for HAC's −1-per-step rewards) and ``linear`` (``Q = z``, TD3's own, for rewards of any scale)."""


class Critic(nn.Module):
    """``Q(x, a) = −H·sigmoid(MLP([x, a]) + q_offset)`` ∈ (−H, 0) (``head="bounded"``), or the plain MLP output
    ``Q(x, a) = MLP([x, a])`` (``head="linear"``); ``x`` the controller's prepared input.

    The bounded head suits rewards of −1 per step and ``H`` of tens: at a bound of thousands (HIRO's L2 rewards
    in metres) its sigmoid starts in its flat tail (``Q ≈ −q_init``) and its slope changes by orders of magnitude
    across the values the critic must learn, which slowed HIRO's controller to a crawl (docs/baselines-hrl.md)."""

    def __init__(self, input_dim: int, action_dim: int, hidden: Sequence[int], horizon: float,
                 q_init: float = 0.067, head: str = "bounded") -> None:
        super().__init__()
        if head not in CRITIC_HEADS:
            raise ValueError(f"Critic head must be one of {CRITIC_HEADS}, got {head!r}")
        self.head = head
        self.horizon = float(horizon)
        self.offset = q_offset(horizon, q_init) if head == "bounded" else 0.0
        self.net = MLP(input_dim + action_dim, hidden, 1)

    def forward(self, x: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        z = self.net(torch.cat([x, action], dim=-1)).squeeze(-1)
        if self.head == "linear":
            return z
        return torch.sigmoid(z + self.offset) * -self.horizon

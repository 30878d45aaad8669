"""TD3 (Fujimoto et al., ICML 2018, "Addressing Function Approximation Error in Actor-Critic Methods") on the
networks of the DDPG control layer — the learner of both HIRO levels (:mod:`hide.training.hiro`).

:class:`TD3Learner` is a :class:`~hide.controllers.learner.DDPGLearner` with TD3's three changes, and
nothing else new: the actor is the published :class:`~hide.controllers.networks.Controller`, the critics are
the bounded :class:`~hide.controllers.networks.Critic`, exploration, replay sampling, ``updates()`` and the
safetensors checkpoints are the DDPG learner's.

1. **Twin critics.** ``Q1``, ``Q2`` and their targets (plain linear outputs, as TD3's; ``critic_head="bounded"``
   gives them the DDPG layer's sigmoid instead); the Bellman target takes the smaller target value,
   ``y = r + γ(1 − done) · min(Q1'(x', ã), Q2'(x', ã))``, clipped to ``[−q_bound, 0]``. Both critics regress
   to the same ``y`` (one Adam over both).
2. **Target policy smoothing.** ``ã = clip(π'(x') + clip(ε, −c, c), low, high)``, ``ε ~ N(0, σ²)`` with
   ``σ = policy_noise · half_range`` and ``c = noise_clip · half_range`` (``half_range`` = half the action
   range).
3. **Delayed actor updates.** The actor (ascending ``Q1(x, π(x))``) and all targets (Polyak, ``tau``) move
   only on every ``policy_delay``-th critic step.

The value bound is ``q_bound`` (``None``: the controller's horizon, as DDPG's): HIRO's rewards are not
HAC's −1 per step, so its trainer sets the bound that its rewards imply; the targets are clipped to it.
Its :class:`TD3Config` is a :class:`~hide.controllers.configs.DDPGConfig` with TD3's knobs; DDPG's own config
and learner are untouched (every DDPG run, test and published artifact is as before).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from hide.controllers.configs import DDPGConfig
from hide.controllers.learner import DDPGLearner
from hide.controllers.networks import CRITIC_HEADS, Controller, Critic


@dataclass(frozen=True)
class TD3Config(DDPGConfig):
    """TD3 hyper-parameters: DDPG's fields plus TD3's own. Defaults: γ, τ and the smoothing/delay knobs are
    the TD3 paper's; the learning rates HIRO's; Gaussian-only exploration."""

    lr_actor: float = 1e-4
    lr_critic: float = 1e-3
    gamma: float = 0.99
    tau: float = 0.005
    noise: float = 0.1
    """Gaussian exploration std as a fraction of the action half-range."""
    random_action_prob: float = 0.0
    """TD3 explores with Gaussian noise only."""
    target_init: Literal["independent", "copy"] = "copy"
    backend: Literal["manual", "autograd"] = "autograd"
    """TD3's update is written with autograd only."""
    policy_noise: float = 0.2
    """Target policy smoothing: std of ε as a fraction of the action half-range."""
    noise_clip: float = 0.5
    """Target policy smoothing: |ε| ≤ this fraction of the action half-range, per dim."""
    policy_delay: int = 2
    """The actor and the targets move on every ``policy_delay``-th critic step."""
    q_bound: float | None = None
    """|Q| ≤ this: the Bellman targets are clipped to ``[−q_bound, 0]`` (``clip_target``) and, with the
    ``bounded`` head, it is the critic's scale (``Q = −q_bound·sigmoid(z + off)``); ``None``: the controller's
    horizon."""
    critic_head: Literal["bounded", "linear"] = "linear"
    """The critics' output (:class:`~hide.controllers.networks.Critic`): ``linear``, TD3's own plain output,
    or ``bounded``, the DDPG control layer's sigmoid (what every HIRO run before 2026-12-24 05:57 UTC used)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.backend != "autograd":
            raise ValueError(f"TD3Config.backend must be autograd (TD3 has no manual backward), got {self.backend!r}")
        if self.bc_weight:
            raise ValueError("TD3Config.bc_weight must be 0: the TD3 learner has no behaviour-cloning term")
        if self.policy_noise < 0 or self.noise_clip < 0:
            raise ValueError(f"TD3Config: need policy_noise >= 0 and noise_clip >= 0, got {self.policy_noise!r}, "
                             f"{self.noise_clip!r}")
        if isinstance(self.policy_delay, bool) or not isinstance(self.policy_delay, int) or self.policy_delay < 1:
            raise ValueError(f"TD3Config.policy_delay must be a whole number >= 1, got {self.policy_delay!r}")
        if self.critic_head not in CRITIC_HEADS:
            raise ValueError(f"TD3Config.critic_head must be one of {CRITIC_HEADS}, got {self.critic_head!r}")
        if self.q_bound is not None:
            if not float(self.q_bound) > self.q_init:
                raise ValueError(f"TD3Config.q_bound must exceed q_init={self.q_init}, got {self.q_bound!r}")
            object.__setattr__(self, "q_bound", float(self.q_bound))


class TD3Learner(DDPGLearner):
    """Trains a :class:`Controller` with TD3 (see the module docstring)."""

    def __init__(self, controller: Controller, config: TD3Config | None = None,
                 augment: Callable[[dict[str, torch.Tensor], np.random.Generator], dict[str, torch.Tensor]]
                 | None = None) -> None:
        config = config or TD3Config()
        if not isinstance(config, TD3Config):
            raise TypeError(f"TD3Learner needs a TD3Config, got {type(config).__name__}")
        self.controller = controller
        self.config = config
        self.augment = augment
        """Applied to every batch drawn from the replay buffer (HIRO's off-policy goal correction)."""
        cc = controller.config
        hidden = config.critic_hidden or cc.hidden
        bound = self.q_bound
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(config.seed)
            self.critic = Critic(cc.input_dim, cc.action_dim, hidden, bound, config.q_init, config.critic_head)
            self.critic2 = Critic(cc.input_dim, cc.action_dim, hidden, bound, config.q_init, config.critic_head)
            self.target_actor = Controller(cc)
            self.target_critic = Critic(cc.input_dim, cc.action_dim, hidden, bound, config.q_init, config.critic_head)
            self.target_critic2 = Critic(cc.input_dim, cc.action_dim, hidden, bound, config.q_init, config.critic_head)
        if config.target_init == "copy":
            self.target_actor.load_state_dict(controller.state_dict())
            self.target_critic.load_state_dict(self.critic.state_dict())
            self.target_critic2.load_state_dict(self.critic2.state_dict())
        for p in (*self.target_actor.parameters(), *self.target_critic.parameters(),
                  *self.target_critic2.parameters()):
            p.requires_grad_(False)
        self.actor_params = list(controller.net.parameters())
        self.critic_params = list(self.critic.parameters()) + list(self.critic2.parameters())
        self._online = self.actor_params + self.critic_params
        self._targets = (list(self.target_actor.net.parameters()) + list(self.target_critic.parameters())
                         + list(self.target_critic2.parameters()))
        fused = config.fused_adam or None
        self.actor_opt = torch.optim.Adam(self.actor_params, lr=config.lr_actor, fused=fused)
        self.critic_opt = torch.optim.Adam(self.critic_params, lr=config.lr_critic, fused=fused)
        self.num_updates = 0
        """Critic steps taken; the actor has moved on every ``policy_delay``-th of them."""
        self._last_actor_loss = torch.zeros(())
        self._sync_target_normalizer()

    @property
    def q_bound(self) -> float:
        """|Q| ≤ this: :attr:`TD3Config.q_bound`, else the controller's horizon."""
        bound = self.config.q_bound
        return float(self.controller.config.horizon if bound is None else bound)

    @property
    def horizon(self) -> float:  # type: ignore[override]
        """The critic's bound (DDPG's ``horizon`` is its Q scale; TD3's is :attr:`q_bound`)."""
        return self.q_bound

    # ---------------------------------------------------------------- TD3's pieces
    @torch.no_grad()
    def target_action(self, x_next: torch.Tensor, noise: torch.Tensor | None = None) -> torch.Tensor:
        """Target policy smoothing: ``clip(π'(x') + clip(ε, −c, c), low, high)``; ``noise``: ε itself (drawn
        from ``N(0, (policy_noise·half_range)²)`` with torch's generator when ``None``)."""
        cc, cfg = self.controller.config, self.config
        half = (cc.action_high - cc.action_low) / 2.0
        a = self.target_actor.act_input(x_next)
        eps = torch.randn_like(a) * (cfg.policy_noise * half) if noise is None else noise
        eps = eps.clamp(-cfg.noise_clip * half, cfg.noise_clip * half)
        return (a + eps).clamp_(cc.action_low, cc.action_high)

    @torch.no_grad()
    def bellman_target(self, reward: torch.Tensor, done: torch.Tensor, x_next: torch.Tensor,
                       action_next: torch.Tensor) -> torch.Tensor:
        """``y = r + γ(1 − done)·min(Q1'(x', a'), Q2'(x', a'))``, clipped to ``[−q_bound, 0]``."""
        q_next = torch.minimum(self.target_critic(x_next, action_next), self.target_critic2(x_next, action_next))
        y = torch.addcmul(reward.reshape(-1).float(), 1.0 - done.reshape(-1).float(), q_next,
                          value=self.config.gamma)
        if self.config.clip_target:
            y.clamp_(-self.q_bound, 0.0)
        return y

    def _update(self, batch: Mapping[str, torch.Tensor], n_demo: int = 0, q_filter: bool = True,
                labels: torch.Tensor | None = None) -> torch.Tensor:
        """One TD3 step: both critics; the actor and the targets on every ``policy_delay``-th step."""
        if n_demo or labels is not None:
            raise ValueError("the TD3 learner takes no demonstrations or expert labels")
        ctrl = self.controller
        with torch.no_grad():
            if ctrl.config.normalize:
                ctrl.update_normalizer(batch["obs"], batch["goal"])
                self._sync_target_normalizer()
            x = ctrl.normalize_input(batch["obs"], batch["goal"])
            x_next = self.target_actor.normalize_input(batch["next_obs"], batch["next_goal"])
            y = self.bellman_target(batch["reward"], batch["done"], x_next, self.target_action(x_next))
        action = batch["action"]
        q1, q2 = self.critic(x, action), self.critic2(x, action)
        critic_loss = F.mse_loss(q1, y) + F.mse_loss(q2, y)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()
        self.num_updates += 1
        if self.num_updates % self.config.policy_delay == 0:
            actor_loss = -self.critic(x, ctrl.act_input(x)).mean()
            self.actor_opt.zero_grad(set_to_none=True)
            actor_loss.backward(inputs=self.actor_params)
            self.actor_opt.step()
            self.polyak()
            self._last_actor_loss = actor_loss.detach()
        return torch.stack([critic_loss.detach(), self._last_actor_loss, q1.detach().mean(), y.mean()])

    # ---------------------------------------------------------------- checkpoints
    def _modules(self) -> dict[str, nn.Module]:
        return {**super()._modules(), "critic2": self.critic2, "target_critic2": self.target_critic2}

    def load_checkpoint_tensors(self, tensors: Mapping[str, torch.Tensor]) -> None:
        super().load_checkpoint_tensors(tensors)
        for p in self.target_critic2.parameters():
            p.requires_grad_(False)


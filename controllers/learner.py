"""The DDPG learner (:class:`DDPGLearner`): critic and targets, Adam, the two backward passes (manual and
autograd), exploration, behaviour cloning, and its flat safetensors checkpoints."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from hide.controllers.configs import DDPGConfig
from hide.controllers.networks import Controller, Critic, mlp_backward, mlp_forward_saving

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
        :class:`hide.controllers.symmetry.SymmetryAugmentation`."""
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

        inputs, z = mlp_forward_saving(critic.net, torch.cat([x, action], dim=-1))
        s = torch.sigmoid(z.squeeze(-1) + off)
        q = s * -h
        diff = q - y
        critic_loss = diff.square().mean()
        dz = (diff * s * (1.0 - s)).mul_(-2.0 * h / n).unsqueeze(-1)
        mlp_backward(critic.net, inputs, dz)
        self.critic_opt.step()

        a_inputs, u = mlp_forward_saving(ctrl.net, x)
        t = torch.tanh(u)
        a = t * ctrl.action_scale + ctrl.action_offset if ctrl.action_scale != 1.0 or ctrl.action_offset else t
        c_inputs, z = mlp_forward_saving(critic.net, torch.cat([x, a], dim=-1))
        s = torch.sigmoid(z.squeeze(-1) + off)
        actor_loss = s.mean() * h
        dz = (s * (1.0 - s)).mul_(h / n).unsqueeze(-1)
        d_pre1 = mlp_backward(critic.net, c_inputs, dz, weights=False)
        # only the action columns of the critic's first layer lead back into the actor
        da = d_pre1 @ critic.net.layers[0].weight[:, x.shape[1]:]
        du = da.mul_(1.0 - t * t)
        if ctrl.action_scale != 1.0:
            du.mul_(ctrl.action_scale)
        mlp_backward(ctrl.net, a_inputs, du)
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
        width = cc.input_obs_dim  # [position, proprioception] for a controller that observes its position
        o = torch.as_tensor(np.asarray(obs if width else np.zeros((g.shape[0], 0)), dtype=np.float32))
        o = o.reshape(g.shape[0], width)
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

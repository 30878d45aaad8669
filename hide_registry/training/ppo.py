"""On-policy locomotion: PPO over many arena copies of a legged body, for its goal-conditioned controller.

``hide train humanoid --method ppo`` trains the same controller as ``--method locomotion`` (TD3, one env) — the
same task, reward, falls and exported :class:`~hide.controllers.networks.Controller` — with the recipe that
scales with environments instead of gradient steps:

1. **The collector**: ``n_envs`` bodies in the open arena (:class:`~hide.agents.vec_arena.VecArena`), stepped
   together on ``threads`` worker threads; each holds a relative goal drawn uniformly in ``± subgoal_bound`` m per
   axis for ``horizon`` steps (3 s for the humanoid), then a new one; a fall (``flipped``) ends that env's episode
   and it restarts at a random free cell, as does an episode that reaches ``episode_step_cap`` steps.
2. **The reward** is :func:`hide.training.locomotion.step_reward` (velocity toward the target, the alive bonus,
   the control cost): one definition for both trainers. A fall is terminal (no bootstrap); a goal switch and the
   step cap are truncations (bootstrapped from the value of the last state under the old goal).
3. **PPO** (Schulman et al. 2017): the policy is ``N(tanh(MLP(x)), σ)`` in the normalised action box, clipped to
   it and scaled to the motors; its mean *is* the exported controller (``x``: the standardised ``[proprioception,
   target − xy]``, the controller's own input normaliser). GAE(λ) advantages, the clipped surrogate, a value MLP,
   rewards scaled by the running standard deviation of the discounted return, one Adam over all of it.
4. **Every part of the state is small**: weights, Adam moments, normalisers, σ, the return scale, every env's
   physics state (:meth:`VecArena.get_state`), their targets and step counts, the RNGs and counters — a few MB,
   no replay. A checkpoint goes on the wall clock (``checkpoint_every_s``) and at every stop, so a run moves to a
   fresh clone with its run folder and goes on with the same command.
5. **Evaluation by env steps**: a greedy probe (:func:`~hide.training.locomotion.arena_probe`: ``probe_goals``
   goals at once) every ``probe_every_steps`` env steps; every ``eval_every`` iterations append a row of training
   statistics to ``progress.csv``.

    hide train humanoid --method ppo --seed 0 --set max_env_steps=20000000
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np
import torch
from torch import nn

from hide.configs import check_overrides, config_from_dict
from hide.training.checkpoint import prefixed
from hide.training.locomotion import LEGGED, arena_controller, arena_probe, step_reward
from hide.training.loop import EpisodeReport, TrainingLoop


# --- the learner ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PPOConfig:
    """PPO's knobs (``--set controller.KNOB=value``)."""

    lr: float = 3e-4
    epochs: int = 10
    """Passes over each rollout."""
    minibatch: int = 1024
    clip: float = 0.2
    """The surrogate's ratio clip ε."""
    gamma: float = 0.99
    gae_lambda: float = 0.95
    vf_coef: float = 0.5
    ent_coef: float = 0.0
    max_grad_norm: float = 0.5
    init_log_std: float = -0.5
    """log σ at the start, in the normalised action box [−1, 1]."""
    critic_hidden: tuple[int, ...] = (256, 256)
    seed: int = 0
    target_kl: float | None = None
    """Stop an update's epochs early once a minibatch's approximate KL to the rollout's policy passes 1.5 × this
    (SB3's ``target_kl``); ``None``: always ``epochs`` passes. As σ shrinks the same step in the mean moves the
    policy further, so a fixed learning rate alone lets the KL grow."""

    def __post_init__(self) -> None:
        if self.target_kl is not None and not (math.isfinite(self.target_kl) and self.target_kl > 0):
            raise ValueError(f"PPOConfig.target_kl must be > 0 (or None), got {self.target_kl!r}")
        for name in ("epochs", "minibatch"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"PPOConfig.{name} must be a whole number >= 1, got {value!r}")
        for name in ("lr", "clip", "max_grad_norm"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"PPOConfig.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("gamma", "gae_lambda"):
            if not 0 < getattr(self, name) <= 1:
                raise ValueError(f"PPOConfig.{name} must be in (0, 1], got {getattr(self, name)!r}")
        for name in ("vf_coef", "ent_coef"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"PPOConfig.{name} must be >= 0, got {getattr(self, name)!r}")
        hidden = tuple(int(h) for h in self.critic_hidden)
        if not hidden or min(hidden) < 1:
            raise ValueError(f"PPOConfig.critic_hidden must be one or more sizes >= 1, got {self.critic_hidden!r}")
        object.__setattr__(self, "critic_hidden", hidden)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["critic_hidden"] = list(self.critic_hidden)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PPOConfig:
        return config_from_dict(cls, data)


class RunningScale:
    """The running variance of each env's discounted return; rewards are divided by its square root (the
    reward scaling of SB3's ``VecNormalize``), so the critic's targets stay near unit scale at any reward size."""

    def __init__(self, n_envs: int, gamma: float) -> None:
        self.gamma = gamma
        self.returns = np.zeros(n_envs)
        self.mean, self.var, self.count = 0.0, 1.0, 1e-4

    def scale(self, rewards: np.ndarray, ended: np.ndarray) -> np.ndarray:
        """Fold one step of rewards ``(n_envs,)`` into the returns (reset where ``ended``); the scaled rewards."""
        self.returns = self.returns * self.gamma + rewards
        b_mean, b_var, n = float(self.returns.mean()), float(self.returns.var()), self.returns.size
        delta, total = b_mean - self.mean, self.count + n
        self.mean += delta * n / total
        self.var = (self.var * self.count + b_var * n + delta**2 * self.count * n / total) / total
        self.count = total
        self.returns[ended] = 0.0
        return rewards / math.sqrt(self.var + 1e-8)

    def state_tensors(self) -> dict[str, torch.Tensor]:
        return {"returns": torch.from_numpy(self.returns.copy()),
                "moments": torch.tensor([self.mean, self.var, self.count], dtype=torch.float64)}

    def load_state_tensors(self, t: dict[str, torch.Tensor]) -> None:
        self.returns = t["returns"].numpy().astype(np.float64).copy()
        self.mean, self.var, self.count = (float(x) for x in t["moments"])


class PPOLearner:
    """The Gaussian policy around a :class:`~hide.controllers.networks.Controller`'s mean, a value MLP on the
    controller's prepared input, and one Adam over both (and log σ)."""

    def __init__(self, controller: Any, config: PPOConfig) -> None:
        from hide.controllers.networks import MLP

        self.controller, self.config = controller, config
        cfg = controller.config
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(config.seed + 1)
            self.critic = MLP(cfg.input_dim, config.critic_hidden, 1, out_init=1.0 / math.sqrt(
                config.critic_hidden[-1]))
        self.log_std = nn.Parameter(torch.full((cfg.action_dim,), float(config.init_log_std)))
        self.params = [*controller.net.parameters(), self.log_std, *self.critic.parameters()]
        self.optimizer = torch.optim.Adam(self.params, lr=config.lr, eps=1e-5)
        self.scale = torch.as_tensor(controller.action_scale, dtype=torch.float32)
        self.offset = torch.as_tensor(controller.action_offset, dtype=torch.float32)
        self.updates = 0

    # --- acting -----------------------------------------------------------------------------------
    @torch.no_grad()
    def act(self, obs: np.ndarray, goal: np.ndarray, rng: np.random.Generator
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """A sampled step for a batch: ``(motor action, u (the unclipped normalised sample), log π(u), V)``.
        The noise comes from ``rng`` (numpy), so the same seed samples the same actions."""
        x = self.controller.normalize_input(torch.from_numpy(obs), torch.from_numpy(goal))
        mean = torch.tanh(self.controller.net(x))
        std = self.log_std.exp()
        noise = torch.from_numpy(rng.standard_normal(mean.shape).astype(np.float32))
        u = mean + std * noise
        logp = (-0.5 * noise.square() - self.log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
        value = self.critic(x).squeeze(-1)
        action = u.clamp(-1.0, 1.0) * self.scale + self.offset
        return action.numpy(), u.numpy(), logp.numpy(), value.numpy()

    @torch.no_grad()
    def value(self, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        x = self.controller.normalize_input(torch.from_numpy(obs), torch.from_numpy(goal))
        return self.critic(x).squeeze(-1).numpy()

    # --- learning ---------------------------------------------------------------------------------
    def update(self, batch: dict[str, torch.Tensor], rng: np.random.Generator) -> dict[str, float]:
        """``epochs`` passes of minibatch PPO over one rollout (``obs``, ``goal``, ``u``, ``logp``,
        ``advantage``, ``ret``, flat over time × envs)."""
        c = self.config
        n = batch["obs"].shape[0]
        x_all = self.controller.normalize_input(batch["obs"], batch["goal"]).detach()
        stats: dict[str, list[float]] = {"policy_loss": [], "value_loss": [], "clip_fraction": [],
                                         "approx_kl": []}
        stopped = False
        for _ in range(c.epochs):
            if stopped:
                break
            order = torch.from_numpy(rng.permutation(n))
            for start in range(0, n, c.minibatch):
                idx = order[start:start + c.minibatch]
                x, u, old_logp = x_all[idx], batch["u"][idx], batch["logp"][idx]
                adv = batch["advantage"][idx]
                adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                mean = torch.tanh(self.controller.net(x))
                logp = (-0.5 * ((u - mean) / self.log_std.exp()).square() - self.log_std
                        - 0.5 * math.log(2 * math.pi)).sum(-1)
                log_ratio = logp - old_logp
                ratio = log_ratio.exp()
                if c.target_kl is not None:
                    with torch.no_grad():
                        if float(((ratio - 1) - log_ratio).mean()) > 1.5 * c.target_kl:
                            stopped = True
                            break
                policy_loss = -torch.min(ratio * adv, ratio.clamp(1 - c.clip, 1 + c.clip) * adv).mean()
                value_loss = 0.5 * (self.critic(x).squeeze(-1) - batch["ret"][idx]).square().mean()
                entropy = (self.log_std + 0.5 * math.log(2 * math.pi * math.e)).sum()
                loss = policy_loss + c.vf_coef * value_loss - c.ent_coef * entropy
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                nn.utils.clip_grad_norm_(self.params, c.max_grad_norm)
                self.optimizer.step()
                self.updates += 1
                with torch.no_grad():
                    stats["policy_loss"].append(float(policy_loss))
                    stats["value_loss"].append(float(value_loss))
                    stats["clip_fraction"].append(float(((ratio - 1).abs() > c.clip).float().mean()))
                    stats["approx_kl"].append(float(((ratio - 1) - log_ratio).mean()))
        out = {k: float(np.mean(v)) if v else float("nan") for k, v in stats.items()}
        out["std"] = float(self.log_std.detach().exp().mean())
        if c.target_kl is not None:
            out["minibatches"] = float(len(stats["approx_kl"]))  # how many steps the KL limit let through
        return out

    # --- checkpoints ------------------------------------------------------------------------------
    def checkpoint_tensors(self) -> dict[str, torch.Tensor]:
        out = {f"controller/{k}": v for k, v in self.controller.state_dict().items()}
        out.update({f"critic/{k}": v for k, v in self.critic.state_dict().items()})
        out["log_std"] = self.log_std.detach().clone()
        out["updates"] = torch.tensor(self.updates)
        for i, p in enumerate(self.params):
            for name, t in self.optimizer.state.get(p, {}).items():
                out[f"adam/{i}/{name}"] = t
        return out

    def load_checkpoint_tensors(self, t: dict[str, torch.Tensor]) -> None:
        self.controller.load_state_dict(prefixed(t, "controller"), strict=True)
        self.critic.load_state_dict(prefixed(t, "critic"), strict=True)
        with torch.no_grad():
            self.log_std.copy_(t["log_std"])
        self.updates = int(t["updates"])
        adam = prefixed(t, "adam")
        for i, p in enumerate(self.params):
            state = prefixed(adam, str(i))
            if state:
                self.optimizer.state[p] = {k: v.clone() for k, v in state.items()}


# --- the trainer ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PPOLocomotionConfig:
    """Everything that defines an on-policy locomotion run (recorded in checkpoints and manifests)."""

    METHOD: ClassVar[str] = "ppo"
    LEARNER_CONFIGS: ClassVar[dict[str, type]] = {"controller_learner": PPOConfig}

    body: str = "humanoid"
    seed: int = 0
    episodes: int = 100_000_000
    """Iterations budget (one rollout and its update each; the run stops at ``max_env_steps``)."""
    max_env_steps: int = 20_000_000
    n_envs: int = 64
    rollout_steps: int = 64
    """Steps per env per iteration: each update sees ``n_envs · rollout_steps`` steps."""
    threads: int = 2
    """Worker threads stepping the envs (one per core); with ``collector="ray"``, threads per actor."""
    collector: Literal["threads", "ray"] = "threads"
    """Where the envs run: this process's ``threads`` (:class:`~hide.agents.vec_arena.VecArena`), or
    ``collector_workers`` Ray actors (:class:`~hide.training.collectors.RayArena`, ``hide[ray]``). Either gives the
    same trajectories for the same seed, so a run may switch between them when it resumes."""
    collector_workers: int = 2
    ray_address: str | None = None
    """A Ray cluster to join (``ray://host:10001`` or ``auto``); ``None``: a local Ray."""
    horizon: int = 200
    """Steps per goal (3 s for the humanoid), the controller's interface horizon."""
    episode_step_cap: int = 1000
    subgoal_bound: float = 2.0
    subgoal_threshold: float = 0.5
    progress_weight: float = 1.25
    alive_bonus: float = 5.0
    ctrl_cost: float = 0.1
    hidden: tuple[int, ...] = (256, 256)
    """The controller's hidden layers."""
    probe_every_steps: int = 500_000
    probe_goals: int = 64
    eval_every: int = 5
    """Iterations per ``progress.csv`` row (a probe joins the row once ``probe_every_steps`` have passed)."""
    checkpoint_every_s: float = 600.0
    target_success: float = 0.8
    """Probe reach at which ``reached_target_at`` is recorded (the walking milestone: 80 %)."""
    controller_learner: dict[str, Any] = field(default_factory=dict)
    """Other :class:`PPOConfig` fields (``--set controller.lr=1e-4``)."""

    def __post_init__(self) -> None:
        if self.body not in LEGGED:
            raise ValueError(f"--method ppo trains a legged body ({', '.join(LEGGED)}), not {self.body!r}")
        if self.collector not in ("threads", "ray"):
            raise ValueError(f"collector must be 'threads' or 'ray', got {self.collector!r}")
        if isinstance(self.collector_workers, bool) or not isinstance(self.collector_workers, int) or not (
                1 <= self.collector_workers <= self.n_envs):
            raise ValueError(f"collector_workers must be a whole number in 1..n_envs, got {self.collector_workers!r}")
        for name in ("episodes", "max_env_steps", "n_envs", "rollout_steps", "threads", "horizon",
                     "episode_step_cap", "probe_every_steps", "probe_goals", "eval_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a whole number >= 1, got {value!r}")
        for name in ("subgoal_bound", "subgoal_threshold", "checkpoint_every_s"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not self.subgoal_bound > 2 * self.subgoal_threshold:
            raise ValueError(f"subgoal_bound must exceed twice subgoal_threshold, got {self.subgoal_bound!r} "
                             f"and {self.subgoal_threshold!r}")
        for name in ("progress_weight", "alive_bonus", "ctrl_cost"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        hidden = tuple(int(h) for h in self.hidden)
        if not hidden or min(hidden) < 1:
            raise ValueError(f"hidden must be one or more layer sizes >= 1, got {self.hidden!r}")
        object.__setattr__(self, "hidden", hidden)
        check_overrides("controller_learner", self.controller_learner, PPOConfig, set_here=("seed",))

    def learner_config(self) -> PPOConfig:
        return PPOConfig.from_dict({**self.controller_learner, "seed": self.seed})

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        return d

    SCHEDULE_FIELDS: ClassVar[tuple[str, ...]] = ("controller_learner.lr", "controller_learner.target_kl")
    """Learner knobs a resumed run may change (a schedule: each change is recorded in the counters' ``schedule``)."""
    EXECUTION_FIELDS: ClassVar[tuple[str, ...]] = ("threads", "collector", "collector_workers", "ray_address")
    """How a run executes, not what it computes (the same trajectories for any value: ``tests/test_ppo.py``,
    ``tests/test_collectors.py``): a resumed run may change them, e.g. on a machine with more cores."""

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PPOLocomotionConfig:
        return config_from_dict(cls, data)

    def train_command(self) -> str:
        from hide.training.export import option_texts

        head = f"hide train {self.body} --method ppo --seed {self.seed}"
        return " ".join([head, *option_texts(self, given=("body", "seed"))])


@dataclass
class PPOCounters:
    episode: int = 0
    """Iterations done (the loop's episode counter)."""
    env_steps: int = 0
    wall_clock_s: float = 0.0
    controller_updates: int = 0
    falls: int = 0
    segments: int = 0
    segments_reached: int = 0
    next_probe_at: int = 0
    reached_target_at: dict[str, float] | None = None
    time_split_s: dict[str, float] = field(default_factory=lambda: {"env": 0.0, "policy": 0.0, "update": 0.0,
                                                                    "probe": 0.0})
    history: list[dict[str, Any]] = field(default_factory=list)
    schedule: list[dict[str, Any]] = field(default_factory=list)
    """Each change of a :attr:`PPOLocomotionConfig.SCHEDULE_FIELDS` knob at a resume: when, from what, to what."""


class PPOLocomotionTrainer(TrainingLoop):
    """Owns the vectorised arena, the controller and its PPO learner (see the module docstring)."""

    CHECKPOINT_VERSION: ClassVar[int] = 1
    CHECKPOINT_AT_EVALUATION: ClassVar[bool] = False

    def __init__(self, config: PPOLocomotionConfig, run_dir: str | Path) -> None:
        from hide.agents.vec_arena import VecArena

        if not isinstance(config, PPOLocomotionConfig):
            raise TypeError(f"PPOLocomotionTrainer needs a PPOLocomotionConfig, got {type(config).__name__}")
        super().__init__(run_dir)
        self.config = c = config
        torch.set_num_threads(1)
        torch.manual_seed(c.seed)
        self.rng = np.random.default_rng(c.seed)
        if c.collector == "ray":
            from hide.training.collectors import RayArena

            self.arena: Any = RayArena(c.body, c.n_envs, workers=c.collector_workers, threads_per_worker=c.threads,
                                       address=c.ray_address)
        else:
            self.arena = VecArena(c.body, c.n_envs, threads=c.threads)
        self.body, spec = self.arena.body, self.arena.spec
        self.spec = spec
        self.controller = arena_controller(c, spec, self.body.footprint_radius, self.arena.cell_size, normalize=True)
        self.learner = PPOLearner(self.controller, c.learner_config())
        self.return_scale = RunningScale(c.n_envs, self.learner.config.gamma)
        self.counters = PPOCounters()
        self.arena.reset(range(c.n_envs), self.rng)
        self.target = np.zeros((c.n_envs, 2))
        self.segment_step = np.zeros(c.n_envs, dtype=np.int64)
        self.episode_step = np.zeros(c.n_envs, dtype=np.int64)
        _, xy, _ = self.arena.observe()
        self.target = xy + self.rng.uniform(-c.subgoal_bound, c.subgoal_bound, size=(c.n_envs, 2))
        self.load_checkpoint()

    def reward(self, xy: np.ndarray, xy_next: np.ndarray, target: np.ndarray, action: np.ndarray) -> np.ndarray:
        c = self.config
        return step_reward(xy, xy_next, target, action, control_period=self.spec.control_period,
                           progress_weight=c.progress_weight, alive_bonus=c.alive_bonus, ctrl_cost=c.ctrl_cost)

    # --- one iteration: a rollout of every env, then PPO --------------------------------------------------
    def train_episode(self) -> EpisodeReport:
        c, k, lc = self.config, self.counters, self.learner.config
        T, N = c.rollout_steps, c.n_envs
        obs_b = np.zeros((T, N, self.spec.obs_dim), np.float32)
        goal_b = np.zeros((T, N, 2), np.float32)
        u_b = np.zeros((T, N, self.spec.action_dim), np.float32)
        logp_b, value_b, reward_b = (np.zeros((T, N), np.float32) for _ in range(3))
        done_b, cut_b = np.zeros((T, N), bool), np.zeros((T, N), bool)
        boot_b = np.zeros((T, N), np.float32)
        raw_return, falls, segments, reached = 0.0, 0, 0, 0
        split = k.time_split_s
        proprio, xy, _ = self.arena.observe()
        for t in range(T):
            t0 = time.perf_counter()
            goal = (self.target - xy).astype(np.float32)
            action, u, logp, value = self.learner.act(proprio, goal, self.rng)
            t1 = time.perf_counter()
            self.arena.step(action)
            next_proprio, next_xy, fell = self.arena.observe()
            t2 = time.perf_counter()
            r = self.reward(xy, next_xy, self.target, action)
            self.segment_step += 1
            self.episode_step += 1
            capped = self.episode_step >= c.episode_step_cap
            switch = self.segment_step >= c.horizon
            cut = (switch | capped) & ~fell
            if cut.any():  # bootstrap a truncated segment from its last state under its own goal
                rows = np.flatnonzero(cut)
                boot_b[t, rows] = self.learner.value(next_proprio[rows],
                                                     (self.target[rows] - next_xy[rows]).astype(np.float32))
            ended_segment = switch | capped | fell
            seg_reached = np.max(np.abs(self.target - next_xy), axis=1) <= c.subgoal_threshold
            segments += int(ended_segment.sum())
            reached += int((ended_segment & seg_reached).sum())
            falls += int(fell.sum())
            raw_return += float(r.sum())
            obs_b[t], goal_b[t], u_b[t], logp_b[t], value_b[t] = proprio, goal, u, logp, value
            reward_b[t] = self.return_scale.scale(r, fell | cut)
            done_b[t], cut_b[t] = fell, cut
            restart = np.flatnonzero(fell | capped)
            if restart.size:
                self.arena.reset(restart, self.rng)
                self.episode_step[restart] = 0
            new_goal = np.flatnonzero(ended_segment)
            if new_goal.size:
                self.segment_step[new_goal] = 0
            if restart.size:
                next_proprio, next_xy, _ = self.arena.observe()
            if new_goal.size:
                self.target[new_goal] = next_xy[new_goal] + self.rng.uniform(
                    -c.subgoal_bound, c.subgoal_bound, size=(new_goal.size, 2))
            proprio, xy = next_proprio, next_xy
            split["policy"] += t1 - t0
            split["env"] += t2 - t1
        t0 = time.perf_counter()
        last_value = self.learner.value(proprio, (self.target - xy).astype(np.float32))
        advantage = np.zeros((T, N), np.float32)
        gae = np.zeros(N, np.float32)
        for t in range(T - 1, -1, -1):
            next_value = last_value if t == T - 1 else value_b[t + 1]
            next_value = np.where(cut_b[t], boot_b[t], next_value)
            alive = 1.0 - done_b[t]
            delta = reward_b[t] + lc.gamma * next_value * alive - value_b[t]
            gae = delta + lc.gamma * lc.gae_lambda * alive * (1.0 - cut_b[t]) * gae
            advantage[t] = gae
        flat = {"obs": obs_b, "goal": goal_b, "u": u_b, "logp": logp_b, "advantage": advantage,
                "ret": advantage + value_b}
        batch = {key: torch.from_numpy(v.reshape(T * N, *v.shape[2:])) for key, v in flat.items()}
        losses = {f"controller/{key}": v for key, v in self.learner.update(batch, self.rng).items()}
        # after the update, which must see the input as the rollout saw it; the next rollout uses the new stats
        self.controller.update_normalizer(batch["obs"], batch["goal"])
        split["update"] += time.perf_counter() - t0
        k.env_steps += T * N
        k.falls += falls
        k.segments += segments
        k.segments_reached += reached
        k.controller_updates = self.learner.updates
        k.episode += 1
        return EpisodeReport(steps=T * N, losses=losses,
                             rolling={"fell": falls / (T * N), "reach": reached / max(segments, 1),
                                      "reward": raw_return / (T * N)})

    # --- the loop's hooks ---------------------------------------------------------------------------------
    @property
    def title(self) -> str:
        return f"{self.config.body}/ppo s{self.config.seed}"

    def budget_left(self) -> bool:
        return bool(self.counters.env_steps < self.config.max_env_steps)

    def probe(self) -> dict[str, float]:
        c = self.config
        return arena_probe(self.controller, c.body, goals=c.probe_goals, horizon=c.horizon, bound=c.subgoal_bound,
                           threshold=c.subgoal_threshold, threads=c.threads)

    def evaluate(self, losses: dict[str, float], rolling: dict[str, float]) -> dict[str, Any]:
        k, c = self.counters, self.config
        row: dict[str, Any] = {"train_fall_per_step": rolling.get("fell"), "train_reach": rolling.get("reach"),
                               "train_reward_per_step": rolling.get("reward"), **losses}
        if k.env_steps >= k.next_probe_at or not self.budget_left():
            t0 = time.perf_counter()
            probe = self.probe()
            k.time_split_s["probe"] += time.perf_counter() - t0
            k.next_probe_at = (k.env_steps // c.probe_every_steps + 1) * c.probe_every_steps
            if k.reached_target_at is None and probe["eval_reached_upright"] >= c.target_success:
                k.reached_target_at = {"episode": k.episode, "env_steps": k.env_steps,
                                       "wall_clock_s": round(k.wall_clock_s, 2)}
            row.update(probe)
        row.update({f"time_{key}_s": round(v, 2) for key, v in k.time_split_s.items()})
        return row

    def progress_metrics(self, report: EpisodeReport, rolling: dict[str, float]) -> list[str]:
        nan = float("nan")
        k = self.counters
        last = next((r for r in reversed(k.history) if "eval_reached" in r), None)
        probe = [] if last is None else [f"probe {last.get('eval_reached_upright', last['eval_reached']):.0%} "
                                         f"upright"]
        return [f"{k.env_steps:,} steps", *probe, f"reach {rolling.get('reach', nan):.0%}",
                f"r/step {rolling.get('reward', nan):.2f}"]

    def checkpoint_parts(self) -> dict[str, dict[str, torch.Tensor]]:
        return {"learner": self.learner.checkpoint_tensors(),
                "return_scale": self.return_scale.state_tensors(),
                "arena": {"state": torch.from_numpy(self.arena.get_state()),
                          "target": torch.from_numpy(self.target.copy()),
                          "segment_step": torch.from_numpy(self.segment_step.copy()),
                          "episode_step": torch.from_numpy(self.episode_step.copy())}}

    def restore_parts(self, parts: dict[str, torch.Tensor]) -> None:
        self.learner.load_checkpoint_tensors(prefixed(parts, "learner"))
        self.return_scale.load_state_tensors(prefixed(parts, "return_scale"))
        arena = prefixed(parts, "arena")
        self.arena.set_state(arena["state"].numpy())
        self.target = arena["target"].numpy().copy()
        self.segment_step = arena["segment_step"].numpy().copy()
        self.episode_step = arena["episode_step"].numpy().copy()

    def after_resume(self, saved_config: Any) -> None:
        """Record a change of a schedule knob (:attr:`PPOLocomotionConfig.SCHEDULE_FIELDS`) made at this resume."""
        was, now = saved_config.learner_config().to_dict(), self.config.learner_config().to_dict()
        changed = {f: [was.get(f.partition(".")[2]), now.get(f.partition(".")[2])]
                   for f in self.config.SCHEDULE_FIELDS if was.get(f.partition(".")[2]) != now.get(f.partition(".")[2])}
        if changed:
            k = self.counters
            k.schedule.append({"episode": k.episode, "env_steps": k.env_steps, "changed": changed})

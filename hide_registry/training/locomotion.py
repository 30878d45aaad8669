"""Training a legged body's goal-conditioned controller in the open arena with a dense reward: the humanoid's
control layer (issue #23), which the sparse subgoal reward of the maze trainer cannot teach to walk.

A random humanoid falls within 20–40 steps (docs/humanoid.md), so HAC's −1-until-reached reward almost never
says anything. This trainer gives the controller what locomotion learning needs, and nothing of the map:

1. **The open arena** (:func:`hide.agents.maze_env.arena_layout`), a random start, and a **relative goal** drawn
   uniformly in ``± subgoal_bound`` m (per axis) every ``horizon`` steps, held fixed in the world: the controller
   sees ``target − xy`` and its proprioception only, exactly what it sees under a planner.
2. **A dense reward** per step (``Humanoid-v5``'s terms, with its forward velocity replaced by the velocity
   toward the target): ``progress_weight · (d − d′) / control_period + alive_bonus − ctrl_cost · ‖a‖²``, with
   ``d``, ``d′`` the distances to the target before and after the step (:func:`step_reward`).
3. **A fall** (``info["flipped"]``: the torso below 1 m) ends the episode, ``done``: the alive bonus it loses is
   the penalty, as in ``Humanoid-v5``'s termination.
4. **TD3** (:class:`~hide.controllers.td3.TD3Learner`, linear critics, no target clip: the rewards are
   positive) on a :class:`~hide.controllers.networks.Controller`, after ``random_steps`` of uniform random
   actions, ``updates_per_step`` gradient steps per environment step (taken after each episode).
5. **Hindsight goals** (HER's ``future`` strategy): each step is also stored ``her_copies`` times with the target
   replaced by a position the body reached later in the same segment, its reward recomputed by
   :func:`step_reward` — the reward is a function of the two positions, the action and the fall.

A ``progress.csv`` row of training statistics every ``eval_every`` episodes; a greedy probe (:func:`arena_probe`:
``eval_goals`` arena episodes of one segment each, all stepped at once, a goal in ``± subgoal_bound``) every
``probe_every_steps`` env steps, reporting how many came within ``subgoal_threshold`` (L∞, the maze trainer's
reach test), the mean final distance and the falls. Checkpoints (the replay included) go on the wall clock and at
every stop, never at a row. The exported controller's interface says what it was trained for: the goal box, the
horizon, the control period and the footprint.

    hide train humanoid --method locomotion --seed 0 --set max_env_steps=3000000
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch

from hide.configs import check_overrides, config_from_dict
from hide.controllers.td3 import TD3Config
from hide.training.checkpoint import prefixed
from hide.training.loop import EpisodeReport, TrainingLoop

LEGGED = ("humanoid", "ant")
"""Bodies this trainer accepts (the ball rolls without falling; its sparse-reward arena training works)."""
LEARNER_SET_HERE = ("batch_size", "clip_target", "critic_head", "seed")
"""TD3Config fields that :class:`LocomotionTrainConfig` sets itself."""


def step_reward(xy: np.ndarray, xy_next: np.ndarray, target: np.ndarray, action: np.ndarray, *,
                control_period: float, progress_weight: float, alive_bonus: float, ctrl_cost: float) -> np.ndarray:
    """The dense reward of one step (or of rows of steps, the last axis xy): velocity toward ``target``
    (m/s, ``(d − d′) / control_period``) times ``progress_weight``, plus ``alive_bonus``, minus
    ``ctrl_cost · ‖action‖²``."""
    d = np.linalg.norm(np.asarray(target) - np.asarray(xy), axis=-1)
    d_next = np.linalg.norm(np.asarray(target) - np.asarray(xy_next), axis=-1)
    effort = np.square(np.asarray(action, dtype=np.float64)).sum(-1)
    return progress_weight * (d - d_next) / control_period + alive_bonus - ctrl_cost * effort


def arena_controller(config: Any, spec: Any, footprint_radius: float | None, cell_size: float, *,
                     normalize: bool = False) -> Any:
    """The goal-conditioned controller both locomotion trainers train, with the interface it is trained for: the
    ``± subgoal_bound`` m goal box, ``subgoal_threshold``, ``horizon``, the body's control period and footprint, and
    the arena's cell size (``config``: a :class:`LocomotionTrainConfig` or its PPO twin)."""
    from hide.controllers.ddpg import Controller, ControllerConfig

    c = config
    box = ((-c.subgoal_bound, c.subgoal_bound),) * 2
    return Controller(ControllerConfig(
        obs_dim=spec.obs_dim, goal_dim=2, action_dim=spec.action_dim, action_low=spec.action_low,
        action_high=spec.action_high, hidden=c.hidden, horizon=c.horizon, body=c.body,
        observation=tuple(spec.observation), control_period=spec.control_period,
        goal_threshold=c.subgoal_threshold, goal_bounds=box, goal_frame="relative",
        footprint_radius=footprint_radius, cell_size=cell_size, normalize=normalize), seed=c.seed)


# --- the probe (both locomotion trainers) -----------------------------------------------------------------------------
def arena_probe(controller: Any, body: str, *, goals: int, horizon: int, bound: float, threshold: float,
                seed: int = 10_000, threads: int = 1) -> dict[str, float]:
    """The controller's greedy reach: ``goals`` bodies at once, each from the arena's centre toward a target
    uniform in ``± bound`` m per axis (more than ``2 · threshold`` away on one axis), for ``horizon`` steps.
    Reached: within ``threshold`` (L∞) at some step; **upright**: reached before any fall (a body on the floor
    still rolls and lunges, so a reach after a fall is not walking there). Returns the reached and the
    upright-reached fractions, the fraction that fell before reaching, the mean final distance (at the reach,
    else at the end), the mean steps to reach, and the upright share of the goals **behind** the body (more than
    135° from the +x the bodies face at the start: reaching them needs a turn on the spot)."""
    from hide.agents.vec_arena import VecArena

    arena = VecArena(body, goals, threads=threads)
    rng = np.random.default_rng(seed)
    arena.reset(range(goals), rng, start=(0.0, 0.0))  # the arena's centre
    offsets = np.zeros((goals, 2))
    for i in range(goals):
        while np.max(np.abs(offsets[i])) <= 2 * threshold:
            offsets[i] = rng.uniform(-bound, bound, size=2)
    proprio, xy, _ = arena.observe()
    target = xy + offsets
    reached_at = np.full(goals, -1)
    final = np.linalg.norm(offsets, axis=1)
    fell = np.zeros(goals, dtype=bool)
    upright = np.zeros(goals, dtype=bool)
    for t in range(horizon):
        active = reached_at < 0
        if not active.any():
            break
        arena.step(controller.act(proprio, (target - xy).astype(np.float32)))
        proprio, xy, fallen = arena.observe()
        fell |= fallen & active
        dist = np.linalg.norm(target - xy, axis=1)
        final[active] = dist[active]
        hit = active & (np.max(np.abs(target - xy), axis=1) <= threshold)
        reached_at[hit] = t + 1
        upright |= hit & ~fell
    arena.close()
    reached = reached_at >= 0
    behind = np.abs(np.arctan2(offsets[:, 1], offsets[:, 0])) > 0.75 * np.pi
    return {"eval_reached": float(reached.mean()), "eval_reached_upright": float(upright.mean()),
            "eval_reached_upright_behind": float(upright[behind].mean()) if behind.any() else float("nan"),
            "eval_falls": float(fell.mean()),
            "eval_final_distance_m": float(final.mean()),
            "eval_steps_to_reach": float(reached_at[reached].mean()) if reached.any() else float("nan")}


@dataclass(frozen=True)
class LocomotionTrainConfig:
    """Everything that defines a locomotion-controller run (recorded in checkpoints and manifests)."""

    METHOD: ClassVar[str] = "locomotion"
    LEARNER_CONFIGS: ClassVar[dict[str, type]] = {"controller_learner": TD3Config}

    body: str = "humanoid"
    seed: int = 0
    episodes: int = 1_000_000
    """Episode budget (the run usually stops at ``max_env_steps``)."""
    max_env_steps: int = 3_000_000
    horizon: int = 200
    """Steps per goal (the humanoid's 15 ms: 3 s), the controller's interface horizon."""
    episode_step_cap: int = 1000
    subgoal_bound: float = 2.0
    """Goals are drawn uniformly in ``xy ± subgoal_bound`` m per axis: the controller's trained goal box."""
    subgoal_threshold: float = 0.5
    """The reach test ``|target − xy|∞ ≤ this`` (m) of the evaluation and the interface."""
    progress_weight: float = 1.25
    """Reward per m/s toward the target (``Humanoid-v5``'s forward-velocity weight)."""
    alive_bonus: float = 5.0
    """Reward per step not fallen (``Humanoid-v5``'s healthy reward)."""
    ctrl_cost: float = 0.1
    """Cost per unit ``‖a‖²`` (``Humanoid-v5``'s control cost weight)."""
    her_copies: int = 2
    """Hindsight copies of every step (targets reached later in its segment); 0: none."""
    random_steps: int = 10_000
    """Environment steps of uniform random actions before the policy acts (TD3's start steps)."""
    updates_per_step: float = 1.0
    batch_size: int = 256
    buffer: int = 1_000_000
    hidden: tuple[int, ...] = (256, 256)
    """The controller's (and critics') hidden layers."""
    eval_every: int = 50
    """Episodes per ``progress.csv`` row (training statistics; cheap)."""
    probe_every_steps: int = 50_000
    """Env steps between greedy probes (a probe joins the next row once they have passed, and at the end)."""
    eval_goals: int = 16
    checkpoint_every_s: float = 1800.0
    """Wall clock between checkpoints (the replay is most of one: ~450 MB for the humanoid's million steps); a
    checkpoint is also written at every stop, never at a ``progress.csv`` row."""
    torch_threads: int = 1
    target_success: float = 0.9
    controller_learner: dict[str, Any] = field(default_factory=dict)
    """Other :class:`~hide.controllers.td3.TD3Config` fields (``--set controller.lr_actor=3e-4``)."""

    def __post_init__(self) -> None:
        if self.body not in LEGGED:
            raise ValueError(f"--method locomotion trains a legged body ({', '.join(LEGGED)}), not {self.body!r}")
        for name in ("episodes", "max_env_steps", "horizon", "episode_step_cap", "batch_size", "buffer",
                     "eval_every", "probe_every_steps", "eval_goals", "torch_threads"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a whole number >= 1, got {value!r}")
        for name in ("her_copies", "random_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name} must be a whole number >= 0, got {value!r}")
        for name in ("subgoal_bound", "subgoal_threshold"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"{name} must be > 0 metres, got {getattr(self, name)!r}")
        if not self.subgoal_bound > 2 * self.subgoal_threshold:
            raise ValueError(f"subgoal_bound must exceed twice subgoal_threshold (the probe's goals lie beyond it), "
                             f"got {self.subgoal_bound!r} and {self.subgoal_threshold!r}")
        for name in ("progress_weight", "alive_bonus", "ctrl_cost", "updates_per_step"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        hidden = tuple(int(h) for h in self.hidden)
        if not hidden or min(hidden) < 1:
            raise ValueError(f"hidden must be one or more layer sizes >= 1, got {self.hidden!r}")
        object.__setattr__(self, "hidden", hidden)
        check_overrides("controller_learner", self.controller_learner, TD3Config, set_here=LEARNER_SET_HERE)

    def learner_config(self) -> TD3Config:
        return TD3Config.from_dict({**self.controller_learner, "batch_size": self.batch_size, "clip_target": False,
                                    "critic_head": "linear", "seed": self.seed})

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LocomotionTrainConfig:
        return config_from_dict(cls, data)

    def train_command(self) -> str:
        """The ``hide train`` command line that reproduces this run (defaults left out)."""
        from hide.training.export import option_texts

        head = f"hide train {self.body} --method locomotion --seed {self.seed}"
        return " ".join([head, *option_texts(self, given=("body", "seed"))])


@dataclass
class LocomotionCounters:
    episode: int = 0
    env_steps: int = 0
    wall_clock_s: float = 0.0
    controller_updates: int = 0
    falls: int = 0
    next_probe_at: int = 0
    reached_target_at: dict[str, float] | None = None
    history: list[dict[str, float]] = field(default_factory=list)


class LocomotionTrainer(TrainingLoop):
    """Owns the arena env, the controller, its TD3 learner and replay (see the module docstring)."""

    CHECKPOINT_AT_EVALUATION: ClassVar[bool] = False

    def __init__(self, config: LocomotionTrainConfig, run_dir: str | Path) -> None:
        from hide.agents.bodies import get_body
        from hide.agents.maze_env import MazeEnv, arena_layout
        from hide.controllers.hindsight import controller_replay
        from hide.controllers.td3 import TD3Learner

        if not isinstance(config, LocomotionTrainConfig):
            raise TypeError(f"LocomotionTrainer needs a LocomotionTrainConfig, got {type(config).__name__}")
        super().__init__(run_dir)
        self.config = c = config
        torch.set_num_threads(c.torch_threads)
        torch.manual_seed(c.seed)
        self.rng = np.random.default_rng(c.seed)
        self.body = get_body(c.body)
        self.env = MazeEnv(body=self.body, layouts=arena_layout(), max_steps=c.episode_step_cap)
        spec = self.env.unwrapped.body_spec
        self.spec = spec
        self.controller = arena_controller(c, spec, self.body.footprint_radius, self.env.unwrapped.cell_size)
        self.controller_learner = TD3Learner(self.controller, c.learner_config())
        self.controller_replay = controller_replay(spec.obs_dim, spec.action_dim, c.buffer)
        self.counters = LocomotionCounters()
        self.load_checkpoint()

    # --- the reward, one definition ------------------------------------------------------------
    def reward(self, xy: np.ndarray, xy_next: np.ndarray, target: np.ndarray, action: np.ndarray) -> np.ndarray:
        c = self.config
        return step_reward(xy, xy_next, target, action, control_period=self.spec.control_period,
                           progress_weight=c.progress_weight, alive_bonus=c.alive_bonus, ctrl_cost=c.ctrl_cost)

    def draw_target(self, xy: np.ndarray) -> np.ndarray:
        b = self.config.subgoal_bound
        return np.asarray(xy, dtype=np.float64) + self.rng.uniform(-b, b, size=2)

    # --- one training episode ------------------------------------------------------------------
    def train_episode(self) -> EpisodeReport:
        c, k = self.config, self.counters
        obs, _ = self.env.reset(seed=int(c.seed * 1_000_003 + k.episode))
        xy = np.asarray(obs["achieved_goal"], dtype=np.float64)
        proprio = np.asarray(obs["observation"], dtype=np.float32)
        steps, fell, reached, segments, ret = 0, False, 0, 0, 0.0
        dims = self.spec.action_dim
        low, high = np.broadcast_to(self.spec.action_low, dims), np.broadcast_to(self.spec.action_high, dims)
        while steps < c.episode_step_cap and not fell:
            target = self.draw_target(xy)
            seg_obs, seg_xy, seg_act = [proprio], [xy], []
            for _ in range(c.horizon):
                if k.env_steps + steps < c.random_steps:
                    action = self.rng.uniform(low, high).astype(np.float32)
                else:
                    action = self.controller_learner.explore(
                        self.controller.act(proprio, (target - xy).astype(np.float32)), self.rng)
                obs, _, _, truncated, info = self.env.step(action)
                steps += 1
                xy = np.asarray(obs["achieved_goal"], dtype=np.float64)
                proprio = np.asarray(obs["observation"], dtype=np.float32)
                fell = bool(info.get("flipped", False))
                seg_obs.append(proprio)
                seg_xy.append(xy)
                seg_act.append(np.asarray(action, dtype=np.float32))
                if fell or truncated or steps >= c.episode_step_cap:
                    break
            ret += self._store_segment(np.stack(seg_obs), np.stack(seg_xy), np.stack(seg_act), target, fell)
            segments += 1
            reached += bool(np.max(np.abs(target - xy)) <= c.subgoal_threshold)
            if truncated:
                break
        k.env_steps += steps
        k.falls += int(fell)
        k.episode += 1
        losses: dict[str, float] = {}
        n = int(round(steps * c.updates_per_step))
        if k.env_steps >= c.random_steps and len(self.controller_replay) >= c.batch_size and n > 0:
            stats = self.controller_learner.updates(self.controller_replay, n, self.rng)
            k.controller_updates += n
            losses = {f"controller/{key}": v for key, v in stats.items()}
        return EpisodeReport(steps=steps, losses=losses, note="random" if k.env_steps < c.random_steps else "",
                             rolling={"fell": float(fell), "reach": reached / max(segments, 1),
                                      "steps": float(steps), "return": ret})

    def _store_segment(self, obs: np.ndarray, xy: np.ndarray, actions: np.ndarray, target: np.ndarray,
                       fell: bool) -> float:
        """Store one segment's steps (``obs``, ``xy``: ``n + 1`` rows; ``actions``: ``n``) for its own target and
        ``her_copies`` hindsight targets each; the fall, if any, is the last step's ``done``. Returns the
        segment's reward for its own target."""
        n = len(actions)
        done = np.zeros(n, dtype=np.float32)
        done[-1] = float(fell)
        rows = [(np.arange(n), np.broadcast_to(target, (n, 2)))]
        for _ in range(self.config.her_copies):
            later = self.rng.integers(np.arange(n) + 1, n + 1)          # a position reached after step t
            rows.append((np.arange(n), xy[later]))
        own = 0.0
        for i, (idx, targets) in enumerate(rows):
            reward = self.reward(xy[idx], xy[idx + 1], targets, actions[idx]).astype(np.float32)
            if i == 0:
                own = float(reward.sum())
            self.controller_replay.add_batch(obs=obs[idx], goal=(targets - xy[idx]).astype(np.float32),
                                             action=actions[idx], reward=reward, next_obs=obs[idx + 1],
                                             next_goal=(targets - xy[idx + 1]).astype(np.float32), done=done)
        return own

    # --- evaluation ----------------------------------------------------------------------------
    def greedy_probe(self, goals: int | None = None, seed: int = 10_000) -> dict[str, float]:
        """:func:`arena_probe` of the controller: ``goals`` greedy arena episodes of one segment each, all at
        once."""
        c = self.config
        return arena_probe(self.controller, c.body, goals=goals or c.eval_goals, horizon=c.horizon,
                           bound=c.subgoal_bound, threshold=c.subgoal_threshold, seed=seed)

    # --- the loop's hooks ----------------------------------------------------------------------
    @property
    def title(self) -> str:
        return f"{self.config.body}/locomotion s{self.config.seed}"

    def budget_left(self) -> bool:
        return bool(self.counters.env_steps < self.config.max_env_steps)

    def evaluate(self, losses: dict[str, float], rolling: dict[str, float]) -> dict[str, Any]:
        k, c = self.counters, self.config
        row = {"train_fell": rolling.get("fell"), "train_reach": rolling.get("reach"),
               "train_steps": rolling.get("steps"), "train_return": rolling.get("return"), **losses}
        if k.env_steps >= k.next_probe_at or not self.budget_left() or k.episode >= c.episodes:
            probe = self.greedy_probe()
            k.next_probe_at = (k.env_steps // c.probe_every_steps + 1) * c.probe_every_steps
            if k.reached_target_at is None and probe["eval_reached_upright"] >= c.target_success:
                k.reached_target_at = {"episode": k.episode, "env_steps": k.env_steps,
                                       "wall_clock_s": round(k.wall_clock_s, 2)}
            row.update(probe)
        return row

    def progress_metrics(self, report: EpisodeReport, rolling: dict[str, float]) -> list[str]:
        out = [f"{self.counters.env_steps:,} steps"]
        if report.note:
            out.append(report.note)
        nan = float("nan")
        return out + [f"fell {rolling.get('fell', nan):.0%}", f"reach {rolling.get('reach', nan):.0%}",
                      f"len {rolling.get('steps', nan):.0f}"]

    def checkpoint_parts(self) -> dict[str, dict[str, torch.Tensor]]:
        return {"controller_learner": self.controller_learner.checkpoint_tensors(),
                "controller_replay": self.controller_replay.state_tensors()}

    def restore_parts(self, parts: dict[str, torch.Tensor]) -> None:
        self.controller_learner.load_checkpoint_tensors(prefixed(parts, "controller_learner"))
        self.controller_replay.load_state_tensors(prefixed(parts, "controller_replay"))

"""Joint HiDe training on the 3-DoF reacher: ``planner/reacher3d`` (3-D DQN over voxels) and
``controller/reacher3d`` (goal-conditioned DDPG + hindsight on joint positions/velocities).

The maze trainer's episode (:mod:`hide.training.hac`), one rank up, on the same machinery: the loop,
its checkpoints (safetensors, resumable, Ctrl-C safe) and progress are :class:`TrainingLoop`'s; the controller
learns with :class:`hide.controllers.ddpg.DDPGLearner` from :func:`hide.controllers.hindsight.add_hindsight_segment`
(asked-for, future and final goals); the planner with :class:`hide.planners.learner.PlannerLearner` (double DQN,
Bellman + likelihood window loss) from a rank-3 :class:`hide.planners.learner.PlannerReplay`. One episode:

1. a training task (a pool of ``pool_sets`` × 5 tasks from training seeds, disjoint from the test and
   validation seeds); the planner sees the task's joint-space voxel map, the configuration and the target
   configuration and proposes a subgoal voxel (explored: a random voxel of the window's support with
   ``planner_random_prob``), the controller gets it relative to the configuration;
2. the controller acts for at most ``horizon`` steps (DDPG exploration noise) until the subgoal, the target,
   a collision or the step cap;
3. stored: the controller's segment with hindsight goals; for the planner the hindsight-action transitions for
   the task's target and two hindsight goals, and a −H penalty for a subgoal whose attempt failed although the
   controller believed it reachable — or that ended in a **collision** (the planner's job is to keep the
   obstacle-blind controller off the obstacles);
4. ``controller_updates`` and ``planner_updates`` gradient steps.

    hide train reacher3d --seed 0 --episodes 400 [--stop-after MINUTES] [--set planner_updates=1]
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from hide.configs import check_overrides, config_from_dict
from hide.training.loop import JointTrainingLoop

TRAIN_SEED_BASE = 1_000
"""Training pools come from seeds ``TRAIN_SEED_BASE + seed`` (test: 24000, validation: 24500)."""


@dataclass(frozen=True)
class Reacher3DTrainConfig:
    """Everything that defines a reacher training run (recorded in checkpoints and manifests)."""

    seed: int = 0
    episodes: int = 400
    max_env_steps: int = 2_000_000
    horizon: int = 25
    """H: primitive steps per subgoal, and planner attempts per episode."""
    episode_step_cap: int = 300
    subgoal_threshold: float = 0.1
    """Controller reach test |subgoal − q|∞ ≤ this (rad)."""
    goal_threshold: float = 0.1
    """The env's success test (rad)."""
    pool_sets: int = 20
    """Obstacle sets in the training pool (5 tasks each)."""
    controller_updates: int = 20
    planner_updates: int = 4
    controller_batch: int = 256
    planner_batch: int = 32
    warmup_transitions: int = 250
    controller_buffer: int = 300_000
    planner_buffer: int = 20_000
    planner_random_prob: float = 0.2
    penalty_margin: float = 2.0
    window: str = "learned"
    window_loss: str = "both"
    eval_every: int = 50
    eval_episodes: int = 10
    checkpoint_every_s: float = 120.0
    torch_threads: int = 1
    target_success: float = 0.9
    controller_learner: dict[str, Any] = field(default_factory=dict)
    planner_learner: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        from hide.controllers.ddpg import DDPGConfig
        from hide.planners.learner import PlannerLearnerConfig

        if self.episodes < 1 or self.horizon < 1 or self.pool_sets < 1:
            raise ValueError(f"episodes, horizon and pool_sets must be >= 1, got {self.episodes}, {self.horizon}, "
                             f"{self.pool_sets}")
        check_overrides("controller_learner", self.controller_learner, DDPGConfig, set_here=("batch_size",))
        check_overrides("planner_learner", self.planner_learner, PlannerLearnerConfig,
                        set_here=("batch_size", "window_loss", "min_buffer"))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def train_command(self) -> str:
        """The ``hide train reacher3d`` command line that reproduces this run (defaults left out)."""
        from hide.training.export import LEARNER_PREFIX

        default, mine = Reacher3DTrainConfig().to_dict(), self.to_dict()
        parts = [f"hide train reacher3d --seed {self.seed}"]
        if self.episodes != default["episodes"]:
            parts.append(f"--episodes {self.episodes}")
        for key in sorted(mine):
            if key in ("seed", "episodes") or mine[key] == default[key]:
                continue
            if key in LEARNER_PREFIX:
                parts += [f"--set {LEARNER_PREFIX[key]}.{k}={v}" for k, v in mine[key].items()]
            else:
                parts.append(f"--set {key}={mine[key]}")
        return " ".join(parts)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Reacher3DTrainConfig:
        return config_from_dict(cls, data)


@dataclass
class Reacher3DCounters:
    episode: int = 0
    env_steps: int = 0
    wall_clock_s: float = 0.0
    controller_updates: int = 0
    planner_updates: int = 0
    reached_target_at: dict[str, float] | None = None
    history: list[dict[str, float]] = field(default_factory=list)


class Reacher3DTrainer(JointTrainingLoop):
    """Owns the env, both layers, their learners and buffers (see the module docstring)."""

    def __init__(self, config: Reacher3DTrainConfig, run_dir: str | Path) -> None:
        from hide.agents.bodies.reacher3 import JOINT_NAMES, SPEC
        from hide.agents.reacher3d.env import Reacher3DEnv
        from hide.controllers.ddpg import Controller, ControllerConfig, DDPGConfig, DDPGLearner
        from hide.controllers.hindsight import controller_replay
        from hide.planners.learner import PlannerLearner, PlannerLearnerConfig, PlannerReplay
        from hide.planners.planner3d import HiDePlanner3D, Planner3DConfig

        super().__init__(run_dir)
        self.config = c = config
        torch.set_num_threads(c.torch_threads)
        torch.manual_seed(c.seed)
        self.rng = np.random.default_rng(c.seed)
        self.env = Reacher3DEnv(max_steps=c.episode_step_cap, threshold=c.goal_threshold)
        self.frame = self.env.frame
        self.planner = HiDePlanner3D(Planner3DConfig(window=c.window, horizon=c.horizon,
                                                     subgoal_threshold=c.subgoal_threshold))
        self.planner_learner = PlannerLearner(self.planner, PlannerLearnerConfig.from_dict(
            {**c.planner_learner, "batch_size": c.planner_batch, "window_loss": c.window_loss,
             "min_buffer": c.warmup_transitions}))
        self.planner_replay = PlannerReplay(c.planner_buffer, rank=3)
        bounds = self.planner.interface().subgoal.bounds
        self.controller = Controller(ControllerConfig(
            obs_dim=SPEC.obs_dim, goal_dim=3, action_dim=SPEC.action_dim, action_low=SPEC.action_low,
            action_high=SPEC.action_high, horizon=c.horizon, body=SPEC.name, observation=tuple(SPEC.observation),
            control_period=SPEC.control_period, goal_threshold=c.subgoal_threshold, goal_bounds=bounds,
            goal_dims=JOINT_NAMES, goal_units="rad"))
        self.controller_learner = DDPGLearner(self.controller, DDPGConfig.from_dict(
            {**c.controller_learner, "batch_size": c.controller_batch}))
        self.controller_replay = controller_replay(SPEC.obs_dim, SPEC.action_dim, c.controller_buffer, goal_dim=3)
        self.counters = Reacher3DCounters()
        self._pool: list[Any] | None = None
        self.load_checkpoint()

    # --- tasks ------------------------------------------------------------------------------------
    @property
    def pool(self) -> list[Any]:
        """The training tasks (generated on first use: ~0.5 s of collision checks per obstacle set)."""
        if self._pool is None:
            from hide.agents.reacher3d.tasks import generate_tasks

            self._pool = generate_tasks(5 * self.config.pool_sets, TRAIN_SEED_BASE + self.config.seed)
        return self._pool

    def _voxel(self, q: np.ndarray) -> np.ndarray:
        return np.clip(self.frame.voxel_index(q), 0, np.asarray(self.frame.shape) - 1)

    def _pos(self, q: np.ndarray) -> np.ndarray:
        """Continuous voxel coordinates of ``q``, moved onto the grid (joint limits are soft in MuJoCo)."""
        return self.frame.to_voxel(self.frame.clip_inside(q))

    # --- one training episode ---------------------------------------------------------------------
    def run_episode(self) -> dict[str, float]:
        from hide.controllers.hindsight import add_hindsight_segment

        c, k = self.config, self.counters
        H = c.horizon
        task = self.pool[int(self.rng.integers(len(self.pool)))]
        obs, _ = self.env.reset(seed=int(c.seed * 1_000_003 + k.episode), options={"task": task})
        grid = self.env.occupancy
        grid_id = self.planner_replay.add_grid(grid)
        grid_t = torch.tensor(grid)[None]
        goal = np.asarray(obs["desired_goal"], dtype=np.float64)
        goal_vox = self._voxel(goal)
        q = np.asarray(obs["achieved_goal"], dtype=np.float64)
        attempts: list[tuple[np.ndarray, np.ndarray, np.ndarray, bool]] = []
        steps, success = 0, False
        for _ in range(H):
            vox = self.planner.explore(grid_t, torch.from_numpy(goal_vox)[None],
                                       torch.from_numpy(self._pos(q)).float()[None], self.rng,
                                       random_prob=c.planner_random_prob)[0].numpy()
            subgoal = goal.copy() if np.array_equal(vox, goal_vox) else self.frame.voxel_center(vox)
            q0, obs0 = q.copy(), np.asarray(obs["observation"], dtype=np.float32)
            believed = self.controller_learner.q_value(obs0, (subgoal - q0).astype(np.float32))
            seg_obs, seg_q, seg_act = [obs0], [q0], []
            reached = collided = truncated = False
            for _ in range(H):
                rel = (subgoal - q).astype(np.float32)
                action = self.controller_learner.explore(self.controller.act(seg_obs[-1], rel), self.rng)
                obs, _, _, truncated, info = self.env.step(action)
                steps += 1
                q = np.asarray(obs["achieved_goal"], dtype=np.float64)
                seg_act.append(np.asarray(action, dtype=np.float32))
                seg_obs.append(np.asarray(obs["observation"], dtype=np.float32))
                seg_q.append(q)
                collided = bool(info["collision"])
                reached = not collided and bool(np.max(np.abs(subgoal - q)) <= c.subgoal_threshold)
                success = bool(info["is_success"])
                if reached or success or collided or truncated or steps >= c.episode_step_cap:
                    break
            add_hindsight_segment(self.controller_replay, np.stack(seg_obs), np.stack(seg_q), np.stack(seg_act),
                                  subgoal, c.subgoal_threshold, self.rng)
            attempts.append((q0, subgoal, q.copy(), reached))
            failed = not reached and len(seg_act) >= H and believed >= -H + c.penalty_margin
            if collided or failed:
                self._store_planner(grid_id, q0, subgoal, q, goal, reward=-float(H), done=True)
            if success or collided or truncated or steps >= c.episode_step_cap:
                break
        self._store_planner_attempts(grid_id, attempts, goal)
        k.env_steps += steps
        return {"success": float(success), "steps": float(steps),
                "subgoal_reach": float(np.mean([a[3] for a in attempts]))}

    def _store_planner(self, grid_id: int, q0: np.ndarray, action_q: np.ndarray, q1: np.ndarray, goal: np.ndarray,
                       reward: float, done: bool) -> None:
        to_v = self._pos
        self.planner_replay.add(grid_id, goal_rc=self._voxel(goal), pos_rc=to_v(q0), action_rc=self._voxel(action_q),
                                reward=reward, next_pos_rc=to_v(q1), done=done, achieved_disp=to_v(q1) - to_v(q0))

    def _store_planner_attempts(self, grid_id: int, attempts: list, goal: np.ndarray) -> None:
        """Hindsight-action transitions for the task's target and two hindsight goals per attempt."""
        from hide.training.hac import planner_hindsight

        for t in planner_hindsight(attempts, goal, self.config.goal_threshold, self.rng):
            q0, _, q1, _ = attempts[t.attempt]
            self._store_planner(grid_id, q0, t.action, q1, t.goal, reward=t.reward, done=t.done)

    def update(self) -> dict[str, float]:
        c, out = self.config, {}
        if len(self.controller_replay) >= c.warmup_transitions:
            stats = self.controller_learner.updates(self.controller_replay, c.controller_updates, self.rng)
            self.counters.controller_updates += c.controller_updates
            out.update({f"controller/{key}": v for key, v in stats.items()})
        if len(self.planner_replay) >= c.warmup_transitions and c.planner_updates > 0:
            for _ in range(c.planner_updates):
                stats = self.planner_learner.update(self.planner_replay.sample(c.planner_batch, self.rng))
            self.counters.planner_updates += c.planner_updates
            out.update({f"planner/{key}": v for key, v in stats.items()})
        return out

    def greedy_eval(self, tasks: list[Any] | None = None, seed: int = 10_000) -> Any:
        """Greedy episodes of the pair on ``tasks`` (default: the first ``eval_episodes`` validation tasks)."""
        from hide.agents.reacher3d.env import Reacher3DEnv
        from hide.agents.reacher3d.tasks import VALIDATION_FILE, load_tasks
        from hide.hierarchy import HierarchicalAgent, evaluate_tasks

        c = self.config
        tasks = tasks or load_tasks(VALIDATION_FILE)[:c.eval_episodes]
        agent = HierarchicalAgent(self.planner, self.controller, horizon=c.horizon)
        return evaluate_tasks(agent, tasks, seed=seed, max_steps=c.episode_step_cap,
                              env=Reacher3DEnv(max_steps=c.episode_step_cap, threshold=c.goal_threshold))

    # --- the loop's hooks ---------------------------------------------------------------------------
    @property
    def title(self) -> str:
        return f"reacher3d s{self.config.seed}"

    def evaluation_columns(self, result: Any) -> dict[str, Any]:
        return {"eval_causes": str(result.causes)}

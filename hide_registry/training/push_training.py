"""Training the arm's push controller on the empty table (no obstacles, no planner) — HER with demonstrations.

The control layer for :class:`~hide.agents.arm.push_env.ArmPushEnv` learns "move the cube by this relative
displacement": it sees the arm's proprioception and the cube relative to the end effector
(:data:`~hide.agents.arm.push_env.ARM_OBSERVATION`) plus the subgoal relative to the cube, and never an
obstacle — the paper's point that a control layer trained in an empty space transfers under any
planner. One training episode:

1. reset the empty table with the cube at a random cell;
2. ``subgoals_per_episode`` times: draw a subgoal ``U(±max_displacement)`` (L∞) from the cube,
   kept inside the grid, and act for at most ``H`` steps until the cube is within ``threshold``;
3. store every attempt with hindsight goals (:mod:`hide.controllers.hindsight`), update DDPG.

Pushing needs the arm to get *behind* the cube first — a long detour that random exploration almost
never finds in the sparse reward. So the first ``demo_episodes`` episodes are driven by the
hand-written :class:`~hide.agents.arm.scripted.ScriptedPusher` (it decides from the controller's own
inputs); their transitions go to a demonstration buffer that joins every batch. A behaviour-cloning
term (Nair et al. 2018; :attr:`hide.controllers.ddpg.DDPGConfig.bc_weight`, unfiltered unless
:attr:`PushTrainConfig.q_filter`) pulls the policy toward the pusher's action on every sampled state,
its own visits included (:attr:`PushTrainConfig.bc_labels`). The learned policy is then trained on its
own experience (and the demonstrations) by DDPG + HER.

Resumable: run the same ``hide train arm`` command again (checkpoint every ``checkpoint_every_s``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from hide.configs import check_overrides, config_from_dict
from hide.controllers.ddpg import DDPGConfig
from hide.training.checkpoint import prefixed
from hide.training.loop import EpisodeReport, TrainingLoop

CHECKPOINT_VERSION = TrainingLoop.CHECKPOINT_VERSION

TABLE_SCALE_THRESHOLD = 0.5 * 0.05 / 4.0
"""The ball planner's 0.5 m reach threshold on 4 m cells, at the table's 5 cm cells (6.25 mm): the arm
controller is trained to this precision so that the composer's threshold check passes unweakened."""


BC_LABELS = ("demonstrations", "pusher")
LEARNER_SET_HERE = ("batch_size", "demo_batch_size", "bc_weight", "seed", "warmup")
"""DDPGConfig fields that PushTrainConfig sets itself."""


@dataclass(frozen=True)
class PushTrainConfig:
    """Everything that defines a push-controller run (recorded in checkpoints and manifests)."""

    seed: int = 0
    episodes: int = 1000
    subgoals_per_episode: int = 4
    horizon: int = 40
    """H: steps per subgoal (0.05 s each: 2 s), also the Q scale."""
    subgoal_threshold: float = TABLE_SCALE_THRESHOLD
    """Reach test ``|subgoal − cube xy|∞ ≤ this`` (metres)."""
    max_displacement: float = 0.08
    """Subgoals are drawn uniformly in ``cube ± this`` (L∞, metres): the ball planner's window reach
    (±7 px of 1 m) at table scale is ±8.75 cm."""
    subgoal_limit: float = 0.15
    """Subgoals stay within ``±subgoal_limit`` of the grid centre (the grid is ±0.225 m)."""
    demo_episodes: int = 200
    """Episodes driven by the scripted pusher at the start (their transitions also join every batch)."""
    demo_noise: float = 0.1
    """Std of Gaussian noise on the scripted pusher's actions (variety in the demonstrations)."""
    updates_per_step: float = 0.25
    batch_size: int = 512
    demo_batch_size: int = 128
    bc_weight: float = 20.0
    """Behaviour-cloning weight: at 1 the actor's −Q term (Q ∈ (−H, 0)) swamped cloning in a tuning run
    (after 100 demonstration episodes the greedy policy's median distance left to its subgoals was
    3.4–3.7 cm over 3 seeds, against 2.8 cm for a policy fitted to the same demonstrations by cloning
    alone); at 20 it was 2.5–3.2 cm after the 200 demonstration episodes."""
    q_filter: bool = False
    """``True``: clone a demonstrated action only where the critic rates it above the policy's (Nair et al.'s
    Q-filter; demonstration episodes always clone unfiltered). ``False`` (default): clone every
    demonstration throughout. On the empty table the filtered policy learns to sweep round the cube low, a
    shortcut that runs into obstacles once the table is cluttered; the pusher it was shown lifts over the
    cube, and unfiltered cloning keeps that lift (``scripts/arm_travel_height.py``; both variants'
    results are in docs/results/arm.md)."""
    bc_labels: str = "pusher"
    """What the behaviour-cloning term clones. ``"pusher"`` (default): the scripted pusher's action for
    every row of every batch — the states the policy itself visited and the hindsight goals included (the
    pusher decides from the controller's own inputs, so it can label any stored transition; DAgger's
    aggregation, Ross et al. 2011), so the policy learns what the pusher would do where the policy
    actually goes, not only along the pusher's own paths. ``"demonstrations"``: the (noisy) actions of
    the demonstration episodes, on the demonstration rows of each batch (the recipe before; runs recorded
    before this field existed read as that). Both variants' results are in docs/results/arm.md."""
    warmup: int = 250
    """No gradient step until the buffer holds this many transitions."""
    hidden: tuple[int, ...] = (128, 128, 128)
    buffer: int = 300_000
    eval_every: int = 100
    eval_episodes: int = 10
    """Greedy evaluation: this many episodes × ``subgoals_per_episode`` subgoals, fixed seeds."""
    checkpoint_every_s: float = 120.0
    torch_threads: int = 1
    controller_learner: dict[str, Any] = field(default_factory=dict)
    """Any other :class:`~hide.controllers.ddpg.DDPGConfig` field (``--set controller.lr_actor=3e-4``); the
    fields above set ``batch_size``, ``demo_batch_size``, ``bc_weight``, ``seed`` and ``warmup``."""

    def __post_init__(self) -> None:
        if self.bc_labels not in BC_LABELS:
            raise ValueError(f"PushTrainConfig.bc_labels must be one of {BC_LABELS}, got {self.bc_labels!r}")
        check_overrides("controller_learner", self.controller_learner, DDPGConfig, set_here=LEARNER_SET_HERE)

    def learner_config(self) -> DDPGConfig:
        """The controller learner's config."""
        return DDPGConfig.from_dict({**self.controller_learner, "batch_size": self.batch_size,
                                     "demo_batch_size": self.demo_batch_size, "bc_weight": self.bc_weight,
                                     "seed": self.seed, "warmup": self.warmup})

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PushTrainConfig:
        """Rebuild from :meth:`to_dict` (runs recorded before ``bc_labels`` existed cloned demonstrations)."""
        return config_from_dict(cls, {"bc_labels": "demonstrations", **data})


@dataclass
class PushCounters:
    episode: int = 0
    env_steps: int = 0
    wall_clock_s: float = 0.0
    controller_updates: int = 0
    history: list[dict[str, float]] = field(default_factory=list)


class PushTrainer(TrainingLoop):
    """Owns the table env, the controller and its learner, both buffers; the loop is :class:`TrainingLoop`'s."""

    def __init__(self, config: PushTrainConfig, run_dir: str | Path) -> None:
        from hide.agents.arm.push_env import ARM_OBSERVATION, CUBE_HALF_SIZE, TABLE_SIZE, ArmPushEnv
        from hide.agents.arm.table import CELL_SIZE, GRID_CELLS
        from hide.controllers.ddpg import Controller, ControllerConfig, DDPGLearner
        from hide.controllers.hindsight import controller_replay

        super().__init__(run_dir)
        self.config = c = config
        torch.set_num_threads(c.torch_threads)
        torch.manual_seed(c.seed)
        self.rng = np.random.default_rng(c.seed)
        self.env = ArmPushEnv(random_start_goal=True, max_steps=10**9)
        obs_dim = sum(size for _, size in ARM_OBSERVATION)
        bound = c.max_displacement  # the box the subgoals are drawn from: what the interface declares
        free_margin = round((TABLE_SIZE[0] - GRID_CELLS * CELL_SIZE) / 2, 6)  # table floor past the grid: 12.5 cm
        self.controller = Controller(ControllerConfig(
            obs_dim=obs_dim, goal_dim=2, action_dim=3, horizon=c.horizon, body="arm", observation=ARM_OBSERVATION,
            control_period=self.env.control_period, goal_threshold=c.subgoal_threshold, hidden=c.hidden,
            goal_bounds=((-bound, bound), (-bound, bound)), cell_size=CELL_SIZE, footprint_radius=CUBE_HALF_SIZE,
            free_margin=free_margin, normalize=True))
        self.learner = DDPGLearner(self.controller, c.learner_config())
        self.replay = controller_replay(obs_dim, 3, c.buffer)
        self.demos = controller_replay(obs_dim, 3, c.buffer)
        self.counters = PushCounters()
        self._expert = _pusher_labels if c.bc_labels == "pusher" else None
        self.load_checkpoint()

    # --- episodes ------------------------------------------------------------------------------
    def draw_subgoal(self, cube: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        c = self.config
        return np.clip(cube + rng.uniform(-c.max_displacement, c.max_displacement, size=2),
                       -c.subgoal_limit, c.subgoal_limit)

    def run_episode(self, seed: int, mode: str, rng: np.random.Generator,
                    store: bool = True) -> dict[str, float]:
        """One episode; ``mode`` is ``demo`` (scripted), ``explore`` (policy + noise) or ``greedy``."""
        from hide.agents.arm.scripted import ScriptedPusher
        from hide.controllers.hindsight import add_hindsight_segment

        c, env = self.config, self.env
        obs, _ = env.reset(seed=seed)
        reached, steps, off_table, final_err = 0, 0, False, []
        for _ in range(c.subgoals_per_episode):
            subgoal = self.draw_subgoal(env.cube_xy, rng)
            pusher = ScriptedPusher(target=subgoal)
            seg_obs = [np.asarray(obs["observation"], np.float32)]
            seg_xy = [np.asarray(obs["achieved_goal"], np.float64)]
            actions = []
            hit = False
            for _ in range(c.horizon):
                if mode == "demo":
                    a = np.clip(pusher.act(env) + rng.normal(0.0, c.demo_noise, 3), -1.0, 1.0).astype(np.float32)
                else:
                    a = self.controller.act(seg_obs[-1], (subgoal - seg_xy[-1]).astype(np.float32))
                    if mode == "explore":
                        a = self.learner.explore(a, rng)
                obs, _, terminated, _, info = env.step(a)
                steps += 1
                actions.append(np.asarray(a, np.float32))
                seg_obs.append(np.asarray(obs["observation"], np.float32))
                seg_xy.append(np.asarray(obs["achieved_goal"], np.float64))
                hit = bool(np.max(np.abs(subgoal - seg_xy[-1])) <= c.subgoal_threshold)
                off_table = bool(info["cube_off_table"])
                if hit or terminated:
                    break
            reached += hit
            final_err.append(float(np.max(np.abs(subgoal - seg_xy[-1]))))
            if store:
                args = (np.stack(seg_obs), np.stack(seg_xy), np.stack(actions), subgoal, c.subgoal_threshold, rng)
                add_hindsight_segment(self.replay, *args)
                if mode == "demo":
                    add_hindsight_segment(self.demos, *args)
            if off_table:
                break
        return {"reach": reached / c.subgoals_per_episode, "steps": float(steps), "off_table": float(off_table),
                "final_error": float(np.mean(final_err))}

    def greedy_eval(self, episodes: int | None = None, seed: int = 10_000) -> dict[str, float]:
        """Greedy reach rate on fixed-seed episodes (subgoals drawn from a fixed generator)."""
        rng = np.random.default_rng(seed)
        n = episodes or self.config.eval_episodes
        rows = [self.run_episode(seed + i, "greedy", rng, store=False) for i in range(n)]
        errors = np.array([r["final_error"] for r in rows])
        return {"eval_reach": float(np.mean([r["reach"] for r in rows])),
                "eval_final_error_m": float(np.median(errors)),
                "eval_off_table": float(np.mean([r["off_table"] for r in rows]))}

    # --- the loop's hooks ------------------------------------------------------------------------
    @property
    def title(self) -> str:
        return f"arm push s{self.config.seed}"

    def train_episode(self) -> EpisodeReport:
        """Demonstration episodes first (the scripted pusher), then the policy's own with exploration."""
        c, k = self.config, self.counters
        mode = "demo" if k.episode < c.demo_episodes else "explore"
        stats = self.run_episode(int(c.seed * 1_000_003 + k.episode), mode, self.rng)
        k.env_steps += int(stats["steps"])
        n_updates = int(round(c.updates_per_step * stats["steps"]))
        # While only demonstrations were seen, the critic's optimism about unseen actions would make
        # the Q-filter block all cloning: clone unfiltered until the policy acts itself.
        losses = self.learner.updates(self.replay, n_updates, self.rng, demos=self.demos,
                                      q_filter=mode != "demo" and c.q_filter, expert=self._expert)
        k.controller_updates += int(losses.get("updates", 0))
        k.episode += 1
        return EpisodeReport(steps=int(stats["steps"]), losses=losses, note=mode,
                             rolling={"reach": stats["reach"]} if mode == "explore" else {})

    def evaluate(self, losses: dict[str, float], rolling: dict[str, float]) -> dict[str, Any]:
        return {**self.greedy_eval(), **losses, "train_reach": rolling.get("reach", float("nan"))}

    def checkpoint_parts(self) -> dict[str, dict[str, torch.Tensor]]:
        return {"learner": self.learner.checkpoint_tensors(), "replay": self.replay.state_tensors(),
                "demos": self.demos.state_tensors()}

    def restore_parts(self, parts: dict[str, torch.Tensor]) -> None:
        self.learner.load_checkpoint_tensors(prefixed(parts, "learner"))
        self.replay.load_state_tensors(prefixed(parts, "replay"))
        self.demos.load_state_tensors(prefixed(parts, "demos"))


def _pusher_labels(obs: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
    """The scripted pusher's actions for a batch of controller inputs (raw observations, relative goals)."""
    from hide.agents.arm.scripted import ScriptedPusher

    actions = ScriptedPusher().act_observations(obs.numpy(), goal.numpy())
    return torch.from_numpy(actions.astype(np.float32))

"""The flat HRL baseline of the paper's Table I: HAC (Levy et al., ICLR 2019) on our bodies and mazes.

Two levels that see the same state and no map — the opposite of HiDe's functional decomposition:

1. the **top level** (:class:`~hide.planners.flat.FlatPlanner`) sees the body's world xy, its
   proprioception (``planner_observes_proprioception``) and the end goal, and proposes a subgoal within
   ``± subgoal_bound`` metres of the body (a DDPG actor; explored with the learner's Gaussian / uniform
   action noise);
2. the **controller** (:class:`~hide.controllers.networks.Controller` with ``observes_position`` and
   absolute goals) sees the same world xy and proprioception plus the absolute subgoal, and acts for at
   most ``H`` steps, until it reaches the subgoal or the end goal;
3. after each attempt the controller stores its primitive transitions with hindsight goals
   (:func:`~hide.controllers.hindsight.add_hindsight_segment`, absolute goals); with probability
   ``subgoal_test_prob`` the attempt is a **subgoal test** (the controller acts greedily) and a tested
   subgoal it misses gives the top level the **penalty** transition ``(s, g, subgoal, −H, done)``;
4. after the episode the top level stores HAC's **hindsight action** transitions (the subgoal if
   reached, else where the body got) for the episode's goal and two **hindsight goals**
   (:func:`hide.training.hac.planner_hindsight`, shared with HiDe's trainer), and both levels are updated
   with DDPG (Q ∈ [−H, 0] at both: the bounded critic of :mod:`hide.controllers`).

Where HiDe's trainer (:mod:`hide.training.hac`) trains a DQN over the map's pixels at the top, this
one trains a DDPG actor over subgoal offsets; the rest is the same machinery, and the same loop
(:class:`~hide.training.loop.JointTrainingLoop`: pauses, checkpoints in safetensors, ``progress.csv``).
``hide train ball --method hac`` runs it; :func:`hide.training.export.export_run` exports its layers.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch

from hide.agents.grid import GridFrame
from hide.agents.maze import Layout
from hide.configs import check_overrides, config_from_dict
from hide.controllers.ddpg import DDPGConfig
from hide.hierarchy import HierarchicalAgent, evaluate
from hide.training.hac import (
    BODIES,
    LEGACY_ANT_PHYSICS,
    Attempt,
    Counters,
    Segment,
    _training_layout,
    planner_hindsight,
)
from hide.training.loop import JointTrainingLoop

METHODS = ("hac", "hiro")
"""Flat HRL methods ``hide train --method`` runs: ``hac`` here, ``hiro`` in :mod:`hide.training.hiro`."""
MAZES = ("simple", "complex")
LEARNER_SET_HERE = ("batch_size", "warmup")
"""DDPGConfig fields the config sets itself (``*_batch``, ``warmup_transitions``)."""


@dataclass(frozen=True)
class FlatTrainConfig:
    """Everything that defines a flat HRL training run (recorded in checkpoints and manifests)."""

    method: str = "hac"
    """The flat HRL method: ``hac`` (this config; ``hiro``: :class:`hide.training.hiro.HiroTrainConfig`)."""
    body: str = "ball"
    """Body to train: ``ball``, ``ant`` or ``humanoid``."""
    maze: str = "complex"
    """Suite whose ``training`` layout is trained on (``simple`` / ``complex``), as the paper's Table I."""
    seed: int = 0
    episodes: int = 300
    max_env_steps: int = 2_000_000
    horizon: int = 40
    """H: primitive steps per subgoal, and subgoals per training episode (both levels' Q scale)."""
    episode_step_cap: int = 1000
    subgoal_threshold: float = 0.5
    """Controller reach test |subgoal − xy|∞ ≤ this (metres)."""
    goal_threshold: float = 1.0
    """End-goal test |goal − xy|∞ ≤ this (metres) — the paper's success test."""
    subgoal_bound: float = 8.0
    """Metres: the top level's subgoals lie within ± this of the body, per axis (two 4 m cells)."""
    subgoal_test_prob: float = 0.3
    """Probability that an attempt is a subgoal test (HAC's λ): the controller acts greedily, and a missed
    subgoal is penalised (−H) at the top level."""
    planner_observes_proprioception: bool = True
    """The top level sees the body's proprioception as well as its xy (HAC: both levels see the same
    state); off: world xy and goal only."""
    controller_updates: int = 40
    planner_updates: int = 40
    controller_batch: int = 1024
    planner_batch: int = 1024
    warmup_transitions: int = 250
    """No gradient step until a buffer holds this many transitions."""
    controller_buffer: int = 1_000_000
    planner_buffer: int = 200_000
    eval_every: int = 100
    eval_episodes: int = 10
    checkpoint_every_s: float = 120.0
    flip_ends_episode: bool = False
    """Training only: a body that flips (the ant on its back) ends its episode, the step into the flip stored as
    a −H failure for every goal — as :attr:`hide.training.hac.TrainConfig.flip_ends_episode` (HiDe's ant runs
    use it; give the HAC ant the same)."""
    physics: str = ""
    """The body's integration scheme (``""``: the body's own), as :class:`hide.training.hac.TrainConfig`."""
    torch_threads: int = 1
    target_success: float = 0.9
    controller_learner: dict[str, Any] = field(default_factory=dict)
    """Other :class:`~hide.controllers.ddpg.DDPGConfig` fields for the controller (``--set controller.X=…``)."""
    planner_learner: dict[str, Any] = field(default_factory=dict)
    """Other :class:`~hide.controllers.ddpg.DDPGConfig` fields for the top level (``--set planner.X=…``)."""

    LEARNER_CONFIGS: ClassVar[dict[str, type]] = {"controller_learner": DDPGConfig, "planner_learner": DDPGConfig}
    """The config class of each ``--set PREFIX.knob`` group (both levels learn with DDPG)."""
    METHOD: ClassVar[str] = "hac"
    """The one ``method`` this config class trains."""
    LEARNER_SET_HERE: ClassVar[tuple[str, ...]] = LEARNER_SET_HERE

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"unknown flat HRL method {self.method!r}; expected one of {', '.join(METHODS)}")
        if self.method != self.METHOD:
            raise ValueError(f"{type(self).__name__} trains --method {self.METHOD}, not {self.method!r}")
        if self.body not in BODIES:
            raise ValueError(f"unknown body {self.body!r}; expected one of {', '.join(BODIES)}")
        if self.maze not in MAZES:
            raise ValueError(f"unknown maze {self.maze!r}; flat HRL trains on a suite's training layout: "
                             f"{', '.join(MAZES)}")
        for name in ("episodes", "eval_every", "horizon"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 0.0 <= self.subgoal_test_prob <= 1.0:
            raise ValueError(f"subgoal_test_prob must be in [0, 1], got {self.subgoal_test_prob!r}")
        if not self.subgoal_bound > 0:
            raise ValueError(f"subgoal_bound must be > 0 metres, got {self.subgoal_bound!r}")
        for name, cls in self.LEARNER_CONFIGS.items():
            check_overrides(name, getattr(self, name), cls, set_here=self.LEARNER_SET_HERE)

    def learner_config(self, level: str, **set_here: Any) -> Any:
        """The learner config of ``level`` (``controller`` or ``planner``): a :class:`DDPGConfig` here;
        ``set_here``: more fields the trainer sets itself (named in :attr:`LEARNER_SET_HERE`)."""
        overrides = self.controller_learner if level == "controller" else self.planner_learner
        batch = self.controller_batch if level == "controller" else self.planner_batch
        cls = self.LEARNER_CONFIGS[f"{level}_learner"]
        return cls.from_dict({**overrides, "batch_size": batch, "warmup": self.warmup_transitions, **set_here})

    def train_command(self) -> str:
        """The ``hide train`` command line that reproduces this config (defaults left out)."""
        from hide.training.export import option_texts

        head = f"hide train {self.body} --method {self.method} --maze {self.maze} --seed {self.seed}"
        return " ".join([head, *option_texts(self, given=("method", "body", "maze", "seed"))])

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FlatTrainConfig:
        if "physics" not in data and data.get("body") == "ant":
            data = {**data, "physics": LEGACY_ANT_PHYSICS}
        return config_from_dict(cls, data)


def world_bounds(layout: Layout, cell_size: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """The maze's world box ``((x_lo, x_hi), (y_lo, y_hi))`` in metres (origin at its centre)."""
    half_x, half_y = layout.n_cols * cell_size / 2.0, layout.n_rows * cell_size / 2.0
    return (-half_x, half_x), (-half_y, half_y)


def flat_controller_config(c: FlatTrainConfig, spec: Any, footprint_radius: float | None, goal_frame: str,
                           box: tuple[tuple[float, float], tuple[float, float]] | None = None, *,
                           cell_size: float | None = None, observes_position: bool = True) -> Any:
    """The flat baselines' controller config for body ``spec`` (a ``BodySpec``): goals in ``goal_frame``
    (``absolute``: within the maze's world ``box``; ``relative``: within ± ``subgoal_bound``), the body's world
    position observed (``observes_position``; ``False`` only for diagnostics)."""
    from hide.controllers.ddpg import ControllerConfig

    return ControllerConfig(
        obs_dim=sum(size for _, size in spec.observation), goal_dim=2, action_dim=spec.action_dim,
        action_low=spec.action_low, action_high=spec.action_high, horizon=c.horizon, body=c.body,
        observation=tuple(spec.observation), control_period=spec.control_period, goal_threshold=c.subgoal_threshold,
        goal_bounds=box if goal_frame == "absolute" else ((-c.subgoal_bound, c.subgoal_bound),) * 2,
        goal_frame=goal_frame, observes_position=observes_position, cell_size=cell_size,
        footprint_radius=footprint_radius)


class FlatTrainer(JointTrainingLoop):
    """Owns the environment, both levels, their DDPG learners and replay buffers; the loop is shared."""

    PLANNER_METHOD: ClassVar[dict[str, str]] = {}
    """:class:`FlatPlannerConfig` fields that say how the top level was trained (HAC: the defaults); the
    controller's goal frame follows the planner's ``subgoal_frame``."""

    def __init__(self, config: FlatTrainConfig, run_dir: str | Path) -> None:
        from hide.agents.bodies import get_body
        from hide.agents.maze_env import MazeEnv
        from hide.controllers.ddpg import Controller
        from hide.controllers.hindsight import controller_replay
        from hide.planners.flat import FlatPlanner, FlatPlannerConfig

        super().__init__(run_dir)
        self.config = c = config
        torch.set_num_threads(c.torch_threads)
        torch.manual_seed(c.seed)
        self.rng = np.random.default_rng(c.seed)
        self.layout = _training_layout(c.maze)
        body = get_body(c.body, c.physics)
        self.env = MazeEnv(body=body, layouts=self.layout, max_steps=c.episode_step_cap)
        spec = self.env.unwrapped.body_spec
        self.cell_size = self.env.unwrapped.cell_size
        box = world_bounds(self.layout, self.cell_size)
        obs_dim = sum(size for _, size in spec.observation)
        sees = c.planner_observes_proprioception
        self.planner = FlatPlanner(FlatPlannerConfig(
            body=c.body, obs_dim=obs_dim if sees else 0, observation=tuple(spec.observation) if sees else (),
            horizon=c.horizon, subgoal_bound=c.subgoal_bound, world_bounds=box, cell_size=self.cell_size,
            subgoal_threshold=c.subgoal_threshold, maze=self.layout.name or c.maze, **self.PLANNER_METHOD))
        goal_frame = self.PLANNER_METHOD.get("subgoal_frame", "absolute")
        self.controller = Controller(flat_controller_config(c, spec, body.footprint_radius, goal_frame, box,
                                                            cell_size=self.cell_size))
        self.frame = GridFrame.for_layout(self.layout, self.cell_size, self.planner.config.pixels_per_cell)
        """The training maze's grid frame: subgoals are kept on it, as :meth:`FlatPlanner.plan` keeps them."""
        self.planner_learner, self.controller_learner = self.make_learners()
        self.planner_replay = self.make_planner_replay()
        self.controller_replay = controller_replay(self.controller.config.input_obs_dim, spec.action_dim,
                                                   c.controller_buffer)
        self.counters = Counters()
        self.load_checkpoint()

    def make_learners(self) -> tuple[Any, Any]:
        """The top level's and the controller's learners (HAC: DDPG at both)."""
        from hide.controllers.ddpg import DDPGLearner

        c = self.config
        return (DDPGLearner(self.planner.actor, c.learner_config("planner")),
                DDPGLearner(self.controller, c.learner_config("controller")))

    def make_planner_replay(self) -> Any:
        """The top level's replay buffer (HAC: DDPG's transition fields)."""
        from hide.controllers.hindsight import controller_replay

        return controller_replay(self.planner.actor.config.input_obs_dim, 2, self.config.planner_buffer)

    # --- what each level sees ------------------------------------------------------------------
    def _top_input(self, xy: np.ndarray, proprio: np.ndarray) -> np.ndarray:
        """The top level's observation row: ``[xy, proprioception]`` (xy alone if it sees no proprioception)."""
        parts = [xy.astype(np.float32)]
        if self.config.planner_observes_proprioception:
            parts.append(proprio)
        return np.concatenate(parts)

    @staticmethod
    def _controller_input(xy: np.ndarray, proprio: np.ndarray) -> np.ndarray:
        """The controller's observation row: ``[xy, proprioception]``."""
        return np.concatenate([xy.astype(np.float32), proprio])

    def propose_subgoal(self, xy: np.ndarray, proprio: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Explored top-level decision: an absolute subgoal within ± ``subgoal_bound`` of ``xy``, kept on the
        maze's grid (as in evaluation)."""
        offset = self.planner.offset(xy, goal, proprio if self.config.planner_observes_proprioception else None)
        explored = self.planner_learner.explore(offset, self.rng).astype(np.float64)
        return self.frame.clip_inside(xy + explored)

    # --- one training episode ----------------------------------------------------------------
    def run_episode(self) -> dict[str, float]:
        """One explored training episode on the training maze (see the module docstring)."""
        c, k, env, H = self.config, self.counters, self.env, self.config.horizon
        obs, _ = env.reset(seed=int(c.seed * 1_000_003 + k.episode))
        goal = np.asarray(obs["desired_goal"], dtype=np.float64)
        xy = np.asarray(obs["achieved_goal"], dtype=np.float64)
        proprio = np.asarray(obs["observation"], dtype=np.float32)
        attempts: list[Attempt] = []
        top_inputs: list[tuple[np.ndarray, np.ndarray]] = []  # the top level's observation at issue / at the end
        steps, success, tests = 0, False, 0
        for _attempt in range(H):
            subgoal = self.propose_subgoal(xy, proprio, goal)
            offset = subgoal - xy  # the top level's action, as stored for its penalty
            testing = bool(self.rng.random() < c.subgoal_test_prob)
            tests += testing
            xy0, top0 = xy.copy(), self._top_input(xy, proprio)
            seg = Segment(obs=[self._controller_input(xy, proprio)], xy=[xy0])
            reached = flipped = False
            for _ in range(H):
                action = self.controller.act(proprio, subgoal.astype(np.float32), position=xy.astype(np.float32))
                if not testing:
                    action = self.controller_learner.explore(action, self.rng)
                obs, _, _terminated, truncated, info = env.step(action)
                steps += 1
                xy = np.asarray(obs["achieved_goal"], dtype=np.float64)
                proprio = np.asarray(obs["observation"], dtype=np.float32)
                seg.actions.append(np.asarray(action, dtype=np.float32))
                seg.obs.append(self._controller_input(xy, proprio))
                seg.xy.append(xy)
                flipped = c.flip_ends_episode and bool(info.get("flipped", False))
                reached = not flipped and bool(np.max(np.abs(subgoal - xy)) <= c.subgoal_threshold)
                success = not flipped and bool(info.get("is_success", False))
                if reached or success or flipped or truncated or steps >= c.episode_step_cap:
                    break
            self._store_controller_segment(seg, subgoal, fell=flipped)
            top1 = self._top_input(xy, proprio)
            if testing and not reached and not success:  # HAC's subgoal-testing penalty
                self.planner_replay.add(obs=top0, goal=goal.astype(np.float32), action=offset.astype(np.float32),
                                        reward=-float(H), next_obs=top1, next_goal=goal.astype(np.float32), done=1.0)
            attempts.append((xy0, subgoal, xy.copy(), reached))
            top_inputs.append((top0, top1))
            if success or flipped or steps >= c.episode_step_cap:
                break
        self._store_planner_attempts(attempts, top_inputs, goal)
        k.env_steps += steps
        return {"success": float(success), "steps": float(steps),
                "subgoal_reach": float(np.mean([a[3] for a in attempts])), "tests": float(tests)}

    # --- transitions -------------------------------------------------------------------------
    def _store_controller_segment(self, seg: Segment, subgoal: np.ndarray, fell: bool = False) -> None:
        """Primitive transitions toward the absolute ``subgoal`` plus hindsight copies (future, final);
        ``fell``: the segment ended with the body flipping over (a −H failure)."""
        from hide.controllers.hindsight import add_hindsight_segment

        add_hindsight_segment(self.controller_replay, np.stack(seg.obs), np.stack(seg.xy), np.stack(seg.actions),
                              subgoal, self.config.subgoal_threshold, self.rng,
                              fell=float(self.config.horizon) if fell else None, goal_frame="absolute")

    def _store_planner_attempts(self, attempts: list[Attempt], top_inputs: list[tuple[np.ndarray, np.ndarray]],
                                goal: np.ndarray) -> None:
        """HAC's hindsight action and goal transitions of the top level (offsets clipped to its box)."""
        bound = self.config.subgoal_bound
        for t in planner_hindsight(attempts, goal, self.config.goal_threshold, self.rng):
            xy0 = attempts[t.attempt][0]
            top0, top1 = top_inputs[t.attempt]
            g = t.goal.astype(np.float32)
            self.planner_replay.add(obs=top0, goal=g, action=np.clip(t.action - xy0, -bound, bound).astype(np.float32),
                                    reward=t.reward, next_obs=top1, next_goal=g, done=float(t.done))

    # --- learning ----------------------------------------------------------------------------
    def update(self) -> dict[str, float]:
        c, k, out = self.config, self.counters, {}
        for name, learner, replay, n in (("controller", self.controller_learner, self.controller_replay,
                                          c.controller_updates),
                                         ("planner", self.planner_learner, self.planner_replay, c.planner_updates)):
            if n <= 0:
                continue
            stats = learner.updates(replay, n, self.rng)
            if stats.get("updates"):
                setattr(k, f"{name}_updates", getattr(k, f"{name}_updates") + n)
                out.update({f"{name}/{key}": v for key, v in stats.items()})
        return out

    def greedy_eval(self, layouts: list[Layout] | None = None, episodes: int | None = None,
                    seed: int = 10_000) -> Any:
        """Greedy episodes of the composed agent (:class:`HierarchicalAgent`, as ``hide eval``)."""
        from hide.agents.bodies import get_body
        from hide.agents.maze_env import MazeEnv

        c = self.config
        agent = HierarchicalAgent(self.planner, self.controller, horizon=c.horizon)
        env = MazeEnv(body=get_body(c.body, c.physics), layouts=self.layout, max_steps=c.episode_step_cap)
        return evaluate(agent, c.body, layouts or [self.layout], episodes or c.eval_episodes, seed=seed,
                        max_steps=c.episode_step_cap, env=env)

    # --- the loop's hooks ----------------------------------------------------------------------
    @property
    def title(self) -> str:
        c = self.config
        return f"{c.method} {c.body}/{c.maze} s{c.seed}"

"""Joint HiDe training of a planner and a controller with HAC machinery — how an episode runs.

Read top to bottom: :class:`TrainConfig` (every knob, documented), then :class:`Trainer`, whose
``run_episode`` is one training episode of the two-level hierarchy:

1. the **planner** sees the occupancy grid, the body's world xy and the end goal, and proposes a
   subgoal pixel (explored in training); the controller gets it *relative* to its position;
2. the **controller** sees only proprioception + the relative subgoal and acts for at most ``H``
   steps, until the subgoal or the end goal is reached;
3. after each controller attempt we store, for the controller, every primitive transition plus two
   **hindsight goal** copies (future, final); for the planner, the **hindsight action** transition
   (the subgoal if reached, else where the body actually got), two hindsight goal copies, and the
   **penalty** transition when the controller failed a subgoal it believed reachable
   (the reference's ``Q_penalize`` rule, which stands in for subgoal testing at the top level);
4. after the episode both layers are updated (jointly, every episode).

The paper's ablations (Table III, ``docs/ablations.md``) are options of the same episode: ``window=fixed3|5|9``
(a fixed attention window), ``subgoals=absolute`` (HiDe-A: the controller gets world subgoals and observes its
world position) and ``planner_from=planner/rrt@1`` (HiDe-RRT: a frozen published planner proposes the subgoals,
only the controller learns).

Training state (weights, optimisers, replay buffers, RNGs, counters) is checkpointed atomically to
``<run_dir>/checkpoint.safetensors`` + ``checkpoint.json``; running the same command again resumes.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from safetensors.torch import save_file

from hide.agents.grid import GridFrame, grow_obstacles, occupancy
from hide.agents.maze import Layout
from hide.configs import check_overrides, config_from_dict
from hide.controllers.ddpg import DDPGConfig
from hide.hierarchy import HierarchicalAgent, evaluate, shorten
from hide.planners.learner import PlannerLearnerConfig
from hide.training.checkpoint import load_checkpoint, prefixed
from hide.training.loop import EpisodeReport, JointTrainingLoop

CHECKPOINT_VERSION = JointTrainingLoop.CHECKPOINT_VERSION


@dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run (recorded in checkpoints and published manifests)."""

    body: str = "ball"
    """Body to train: ``ball``, ``ant`` or ``humanoid``; or ``arm``: a planner over the robosuite table's grid
    on top of a frozen push controller (``controller_from``), on a random table layout every episode
    (``maze=random``, :func:`hide.agents.arm.table.random_table_layout`: no fence)."""
    maze: str = "complex"
    """Suite whose ``training`` layout is trained on (``simple`` / ``complex``), or ``arena``: the open
    10 × 10-cell room with a random start and goal every episode — controller pre-training (use it
    with ``planner_random_prob=1`` so subgoals are random, and ``planner_updates=0``), or ``random``: a
    fresh random layout every episode (:func:`hide.agents.generator.random_layout`, ``random_size`` cells a
    side, free with probability ``random_p_free``), drawn from the run's seed — never an evaluation set's."""
    seed: int = 0
    """Seeds numpy, torch, the environment resets and exploration."""
    episodes: int = 300
    """Training episodes in total (the run stops at this many, or at ``max_env_steps``)."""
    max_env_steps: int = 2_000_000
    """Hard budget on primitive environment steps."""
    horizon: int = 40
    """H: primitive steps per subgoal, and planner attempts per training episode."""
    episode_step_cap: int = 1000
    """Primitive steps per episode (reference: 1000 for the complex maze)."""
    subgoal_threshold: float = 0.5
    """Controller reach test |subgoal − xy|∞ ≤ this (metres)."""
    goal_threshold: float = 1.0
    """End-goal test |goal − xy|∞ ≤ this (metres) — the paper's success test."""
    controller_updates: int = 40
    """Controller gradient steps after each episode."""
    planner_updates: int = 40
    """Planner gradient steps after each episode."""
    controller_batch: int = 1024
    planner_batch: int = 256
    warmup_transitions: int = 250
    """No gradient step until a buffer holds this many transitions."""
    controller_buffer: int = 1_000_000
    planner_buffer: int = 66_500
    planner_random_prob: float = 0.2
    """Probability of a uniformly random subgoal (a free pixel inside the window's support)."""
    planner_noise: float = 0.5
    """Std (metres) of the Gaussian noise added to the greedy subgoal in training."""
    penalty_margin: float = 2.0
    """Penalise a failed subgoal when the controller's Q at issue time was ≥ −H + this."""
    window: str = "learned"
    """Attention window: ``learned`` or a fixed variant (``fixed3``, ``fixed5``, ``fixed9``, ``none``)."""
    window_loss: str = "both"
    """How the learned window is trained: ``bellman`` (the Bellman error through the soft mask),
    ``likelihood`` (Σ fitted to the displacements the controller achieved) or ``both`` — which the
    ablation in docs/results/ball.md found robust across seeds; ``frozen``: the window keeps the weights it
    starts with (``planner_init``'s, e.g. fitted to the controller's probes)."""
    eval_every: int = 100
    """Episodes between greedy evaluations on the training layout."""
    eval_episodes: int = 10
    checkpoint_every_s: float = 120.0
    """Seconds of wall-clock between checkpoints (also written at every evaluation and at the end)."""
    flip_ends_episode: bool = False
    """Training only (evaluation keeps the paper's rule: flipping never ends an episode): a body that
    flips (``info["flipped"]``, the ant on its back) ends its training episode, and the step into the
    flip is stored as a −H failure for every goal, so hindsight never rewards reaching a point upside
    down and no steps are spent flailing on its back."""
    physics: str = ""
    """The body's integration scheme, ``INTEGRATOR:TIMESTEP:SUBSTEPS`` (the ant only; ``""`` = the body's
    own, for the ant the reference's ``RK4:0.02:10``). A continued run may change it (cheap physics
    first, then the reference's); each change is recorded in the checkpoint's ``config_changes``."""
    rehearsal_every: int = 0
    """Controller rehearsal during joint training: after every ``k``-th maze episode, one extra episode
    in the open arena (random start, goal and subgoals, as in arena pre-training) that trains the
    controller only — so it keeps walking in every direction instead of only along the training
    maze's route. The planner learns from maze episodes only. 0 = off (the paper's protocol). A
    continued run may change it (recorded in ``config_changes``)."""
    controller_symmetry: bool = False
    """Augment every controller batch with the body's symmetries (the ant: rotations by 90° and
    reflections, :mod:`hide.controllers.symmetry`): each row is replaced by its image under a random one, so
    maze transitions teach every heading, not only the training route's. Off = the paper's protocol."""
    start_noise: float = 0.0
    """Training episodes start with extra uniform velocity noise ``U(−n, n)`` per degree of freedom (the paper's
    RRT-S+LL*: more start noise for more robust controllers); evaluation never adds it."""
    controller_init: str = ""
    controller_from: str = ""
    """A published controller (registry ref, e.g. ``controller/ball@2``) that the planner is trained on
    top of, **frozen**: it is not updated, acts greedily, and stores no transitions — every subgoal is a
    test (HAC's subgoal testing): a subgoal it misses in H steps is penalised (−H) whatever it believed."""
    random_size: int = 8
    """``maze=random``: cells a side (the wall fence included)."""
    random_p_free: float = 0.75
    """``maze=random``: probability that an interior cell is free."""
    random_min_distance: int = 3
    """``maze=random``: shortest start-goal path (moves + 1) a layout needs."""
    planner_config: dict[str, Any] = field(default_factory=dict)
    """Any other :class:`~hide.planners.planner.PlannerConfig` field of the trained planner (``--set
    planner_layer.line_of_sight=false``, ``--set planner_layer.reach_map=true``); ``body``, ``horizon``,
    ``window``, ``cell_size`` and ``subgoal_threshold`` come from this config."""
    """A run directory whose checkpointed controller learner (actor, critic, targets, optimisers)
    starts this run — e.g. an ``arena`` pre-training run; the hierarchy is then trained jointly."""
    torch_threads: int = 1
    """Intra-op threads for torch (1 is fastest for these small networks on a 2-core machine)."""
    target_success: float = 0.9
    """Success rate whose first crossing (env steps, wall-clock) is reported."""
    controller_learner: dict[str, Any] = field(default_factory=dict)
    """Any other :class:`~hide.controllers.ddpg.DDPGConfig` field for the controller's learner (``--set
    controller.lr_actor=3e-4``); ``batch_size`` is ``controller_batch``. Empty: the learner's defaults."""
    planner_learner: dict[str, Any] = field(default_factory=dict)
    """Any other :class:`~hide.planners.learner.PlannerLearnerConfig` field (``--set planner.lr=3e-4``);
    ``batch_size``, ``window_loss`` and ``min_buffer`` come from the fields above."""
    subgoals: Literal["relative", "absolute"] = "relative"
    """How the planner's subgoal reaches the controller: ``relative`` (HiDe: subgoal − position; the controller
    sees its proprioception only) or ``absolute`` — the paper's **HiDe-A** ablation (Table III): the subgoal as a
    world position, and the controller also observes its own world position
    (``ControllerConfig(observes_position=True, goal_frame="absolute")``), with absolute hindsight goals; the
    planner publishes absolute subgoals (``PlannerConfig.subgoal_frame``). Left out of :meth:`to_dict` when
    ``relative``, so the runs made before it existed record the same config."""
    planner_init: str = ""
    """A published planner (registry ref, e.g. ``planner/ball@6``) whose weights and layer config start the trained
    planner — fine-tuning it on this run's body and layouts. The fields this config sets (``body``, ``horizon``,
    ``window``, ``cell_size``, ``subgoal_threshold``, ``subgoal_frame``) and ``planner_config`` override its
    config; the networks are pixel-based, so a planner trained on 4 m cells starts one on 5 cm cells. Left out
    of :meth:`to_dict` when empty."""
    margin: int = 0
    """Free cells around each layout that the planner plans on (:meth:`hide.agents.maze.Layout.padded`): the arm's
    table reaches past its grid, as the composed agent's adapter ``margin`` says. Left out of :meth:`to_dict` at 0."""
    clearance: float = 0.0
    """Metres by which the planner's obstacles are grown (:func:`hide.agents.grid.grow_obstacles`), as the composed
    agent's adapter ``clearance`` does: the footprint of a body that is not a point at the planner's scale (the
    arm's cube, 2.5 cm, which ``hide compose`` derives from the controller's interface). Left out of
    :meth:`to_dict` at 0."""
    controller_reach: float = 0.0
    """Metres: a subgoal farther than this is handed to the controller as the point this far along the way to it
    (:func:`hide.hierarchy.shorten`, the adapter's ``reach``) — for a frozen controller trained on nearer
    subgoals than the planner emits (the arm's ±8 cm). 0: unchanged. Left out of :meth:`to_dict` at 0."""
    planner_from: str = ""
    """A published planner (registry ref, e.g. ``planner/rrt@1``) that proposes every subgoal instead of a learned
    one, **frozen** and greedy, exactly as it plans under :class:`~hide.hierarchy.HierarchicalAgent` — the paper's
    **HiDe-RRT** ablation (Table III): only the controller learns (no planner transitions, updates or
    checkpointed planner state). In rehearsal episodes its subgoals are random free pixels inside its declared
    subgoal box. Left out of :meth:`to_dict` when empty."""

    miss_label: Literal["any", "contact"] = "any"
    """Which missed subgoals label the planner's passability (``reach_map``) *unreachable*: ``any`` (every subgoal
    the controller missed in H steps, the subgoal test's own verdict) or ``contact`` (only a miss during which the
    body touched an obstacle, ``info["arm_hits_obstacle"]``: the arm, whose push controller also misses in the
    open while it gets behind the cube). A miss without contact gets no passability label; the −H penalty of the
    subgoal test is the same for both. Left out of :meth:`to_dict` at ``any``."""
    miss_test: Literal["any", "jam"] = "any"
    """Which missed subgoals *fail the subgoal test* (the −H penalty that ends the planner's transition, and the
    passability label ``miss_label`` then gives): ``any`` (every subgoal the controller missed in H steps, HiDe's
    test) or ``jam`` (only a miss during which the end effector was stuck against an obstacle,
    ``info["ee_stuck"]`` with ``info["arm_hits_obstacle"]``, the evaluation's ``ee_stuck`` failure: the arm). Any
    other miss is kept only as the hindsight transition to where the controller got, as a reached subgoal is.
    Left out of :meth:`to_dict` at ``any``."""

    def __post_init__(self) -> None:
        from hide.agents.layouts import SUITES

        if self.body not in BODIES:
            raise ValueError(f"unknown body {self.body!r}; expected one of {', '.join(BODIES)}")
        for name in ("episodes", "eval_every", "horizon"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        mazes = (*SUITES, ARENA, RANDOM)
        if self.maze not in mazes:
            raise ValueError(f"unknown maze {self.maze!r}; expected one of {', '.join(mazes)}")
        check_overrides("controller_learner", self.controller_learner, DDPGConfig, set_here=CONTROLLER_SET_HERE)
        check_overrides("planner_learner", self.planner_learner, PlannerLearnerConfig, set_here=PLANNER_SET_HERE)
        from hide.planners.planner import PlannerConfig

        check_overrides("planner_config", self.planner_config, PlannerConfig, set_here=PLANNER_LAYER_SET_HERE)
        if self.subgoals not in SUBGOAL_FRAMES:
            raise ValueError(f"subgoals must be one of {', '.join(SUBGOAL_FRAMES)}, got {self.subgoals!r}")
        if self.subgoals == ABSOLUTE and self.controller_symmetry:
            raise ValueError("controller_symmetry maps relative goals and proprioception; it cannot map the world "
                             "position an absolute-subgoal controller (subgoals=absolute) observes")
        if self.planner_from and (self.planner_config or self.window != "learned"):
            what = f"planner_config {sorted(self.planner_config)}" if self.planner_config else f"window={self.window}"
            raise ValueError(f"{what} configures a learned planner; planner_from={self.planner_from!r} uses a "
                             "published one as it is")
        if self.body == ARM and (not self.controller_from or self.maze != RANDOM or self.planner_from):
            raise ValueError("body=arm trains a planner on random table layouts (maze=random) on top of a frozen "
                             "push controller (controller_from=controller/arm); the controller itself is trained "
                             "by `hide train arm` on the empty table")
        if self.margin < 0 or not all(np.isfinite(v) and v >= 0 for v in (self.controller_reach, self.clearance)):
            raise ValueError(f"margin must be >= 0 cells, controller_reach and clearance >= 0 metres, got "
                             f"{self.margin}, {self.controller_reach} and {self.clearance}")
        if self.miss_label not in MISS_LABELS:
            raise ValueError(f"miss_label must be one of {', '.join(MISS_LABELS)}, got {self.miss_label!r}")
        if self.miss_label == "contact" and self.body != ARM:
            raise ValueError(f"miss_label=contact needs a body whose env reports contact with obstacles "
                             f"(info['arm_hits_obstacle']: the arm); body={self.body} does not")
        if self.miss_test not in MISS_TESTS:
            raise ValueError(f"miss_test must be one of {', '.join(MISS_TESTS)}, got {self.miss_test!r}")
        if self.miss_test == "jam" and self.body != ARM:
            raise ValueError(f"miss_test=jam needs a body whose env reports a jammed end effector "
                             f"(info['ee_stuck'] and info['arm_hits_obstacle']: the arm); body={self.body} does not")
        if self.planner_init and self.planner_from:
            raise ValueError("planner_init starts a learned planner; planner_from uses a published one frozen: "
                             "give one of them")
        if self.maze == RANDOM:
            from hide.agents.generator import _check_args

            _check_args(self.random_size, self.random_p_free, self.random_min_distance)

    def controller_learner_config(self) -> DDPGConfig:
        """The controller learner's :class:`~hide.controllers.ddpg.DDPGConfig`."""
        return DDPGConfig.from_dict({**self.controller_learner, "batch_size": self.controller_batch})

    def planner_learner_config(self) -> PlannerLearnerConfig:
        """The planner learner's :class:`~hide.planners.learner.PlannerLearnerConfig`."""
        return PlannerLearnerConfig.from_dict({
            **self.planner_learner, "batch_size": self.planner_batch, "window_loss": self.window_loss,
            "min_buffer": self.warmup_transitions})

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        for name, default in OMITTED_WHEN_DEFAULT.items():
            if out[name] == default:
                del out[name]
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        """Rebuild from :meth:`to_dict` (also of runs recorded before later fields existed)."""
        if "physics" not in data and data.get("body") == "ant":
            # Written before the field existed, when the ant integrated with Euler at 0.02 s.
            data = {**data, "physics": LEGACY_ANT_PHYSICS}
        return config_from_dict(cls, data)


ARM = "arm"
BODIES = ("ball", "ant", "humanoid", ARM)
ARENA = "arena"
RANDOM = "random"
PLANNER_LAYER_SET_HERE = ("body", "horizon", "window", "cell_size", "subgoal_threshold", "subgoal_frame")
"""PlannerConfig fields that TrainConfig sets itself (``subgoal_frame``: from ``subgoals``)."""
RELATIVE, ABSOLUTE = "relative", "absolute"
SUBGOAL_FRAMES = (RELATIVE, ABSOLUTE)
"""``TrainConfig.subgoals``: HiDe's relative subgoals, or HiDe-A's absolute ones."""
MISS_LABELS = ("any", "contact")
"""``TrainConfig.miss_label``: which missed subgoals label the passability unreachable."""
MISS_TESTS = ("any", "jam")
"""``TrainConfig.miss_test``: which missed subgoals fail the subgoal test (−H)."""
OMITTED_WHEN_DEFAULT = {"subgoals": RELATIVE, "planner_from": "", "planner_init": "", "margin": 0,
                        "controller_reach": 0.0, "clearance": 0.0, "miss_label": "any",
                        "miss_test": "any"}
"""The ablation fields (Table III), left out of ``TrainConfig.to_dict`` at their defaults: a default run's
checkpoint and manifests stay byte-identical to those written before the fields existed."""
RANDOM_LAYOUT_SEED = 900_000
"""``maze=random`` draws its layouts from ``default_rng([RANDOM_LAYOUT_SEED + seed, ...])``: other streams
than the bundled sets' generator seeds (2000-8000)."""
CONTROLLER_SET_HERE = ("batch_size",)
"""DDPGConfig fields that TrainConfig sets itself (``controller_batch``)."""
PLANNER_SET_HERE = ("batch_size", "window_loss", "min_buffer")
"""PlannerLearnerConfig fields that TrainConfig sets itself (``planner_batch``, ``window_loss``,
``warmup_transitions``)."""


LEGACY_ANT_PHYSICS = "Euler:0.02:10"
"""The ant's integration scheme before 2026-12-14 (runs checkpointed then carry no ``physics`` field)."""


@dataclass
class Counters:
    episode: int = 0
    env_steps: int = 0
    wall_clock_s: float = 0.0
    controller_updates: int = 0
    planner_updates: int = 0
    reached_target_at: dict[str, float] | None = None
    history: list[dict[str, float]] = field(default_factory=list)
    rehearsal_episodes: int = 0
    """Arena rehearsal episodes run (``rehearsal_every``); not counted in ``episode``."""
    config_changes: list[dict[str, Any]] = field(default_factory=list)
    """``{"episode", "env_steps", "field", "from", "to"}`` for each resume under another ``physics`` or
    ``rehearsal_every``."""


@dataclass
class _Arena:
    """The open arena of rehearsal episodes: its env, occupancy grid and grid frame."""

    env: Any
    grid_t: torch.Tensor
    frame: GridFrame


@dataclass
class Segment:
    """One controller attempt toward one subgoal (the unit of the controller's hindsight)."""

    obs: list[np.ndarray] = field(default_factory=list)
    xy: list[np.ndarray] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)


Attempt = tuple[np.ndarray, np.ndarray, np.ndarray, bool]
"""One planner decision of an episode: ``(position at issue, subgoal, position at its end, reached)``."""


@dataclass(frozen=True)
class PlannerHindsight:
    """One top-level transition HAC's hindsight makes from an episode's attempts (:func:`planner_hindsight`)."""

    attempt: int
    """Index of the attempt it is made from."""
    action: np.ndarray
    """The hindsight action: the subgoal if the controller reached it, else where the body got."""
    goal: np.ndarray
    """The episode's goal, or a hindsight goal (where a later attempt, or the last one, ended)."""
    reward: float
    """0 when the attempt ended within the goal threshold of ``goal``, else −1."""
    done: bool
    first: bool
    """The transition for the episode's own goal (the one a reachability label goes with)."""


def planner_hindsight(attempts: list[Attempt], goal: np.ndarray, goal_threshold: float,
                      rng: np.random.Generator) -> list[PlannerHindsight]:
    """HAC's hindsight for the top level: every attempt, as the hindsight action that was achieved, for the
    episode's goal and two hindsight goals (the end of a random later-or-same attempt, and of the last one)."""
    n, out = len(attempts), []
    for k, (_xy0, subgoal, xy1, reached) in enumerate(attempts):
        action = subgoal if reached else xy1
        goals = [goal, attempts[int(rng.integers(k, n))][2]]
        if n > 1:
            goals.append(attempts[-1][2])
        for j, g in enumerate(goals):
            hit = bool(np.max(np.abs(g - xy1)) <= goal_threshold)
            out.append(PlannerHindsight(k, action, g, 0.0 if hit else -1.0, hit, j == 0))
    return out


def _table_env(config: TrainConfig, layouts: list[Layout]) -> Any:
    """The arm's robosuite table task for ``layouts``, its obstacle pool sized for every interior cell of a
    ``random_size`` table, so that no layout of the run rebuilds it."""
    from hide.agents.arm.push_env import ArmPushEnv

    return ArmPushEnv(layouts, max_steps=config.episode_step_cap, max_obstacles=(config.random_size - 2) ** 2)


def _scheme(config: TrainConfig) -> tuple[str, float, int] | None:
    """The integration scheme a config's body runs under (``physics=""`` resolved to the body's own); ``None``
    for the arm (robosuite's)."""
    from hide.agents.bodies import get_body

    if config.body == ARM:
        return None

    spec = get_body(config.body, config.physics).spec
    return spec.integrator, spec.timestep, spec.frame_skip


def _limit_numba_threads(n: int) -> None:
    """Keep numba's parallel MVProp kernels from spinning threads that starve torch's updates."""
    import numba

    numba.set_num_threads(max(1, min(n, numba.config.NUMBA_NUM_THREADS)))


def _training_layout(maze: str) -> Layout:
    """The suite's ``training`` layout — the only one HiDe trains on (the paper's protocol) — or the
    open arena for controller pre-training."""
    from hide.agents.layouts import get_layout
    from hide.agents.maze_env import arena_layout

    return arena_layout() if maze == ARENA else get_layout(maze, "training")


def random_training_layout(config: TrainConfig, index: int, evaluation: bool = False) -> Layout:
    """Layout ``index`` of a ``maze=random`` run: episode ``index``'s, or (``evaluation``) greedy evaluation
    layout ``index`` — a pure function of (seed, index), so a resumed run draws the same layouts."""
    from hide.agents.generator import random_layout

    rng = np.random.default_rng([RANDOM_LAYOUT_SEED + config.seed, int(evaluation), index])
    kind = "eval" if evaluation else "train"
    if config.body == ARM:  # the table: no fence, the arm reaches round every side
        from hide.agents.arm.table import random_table_layout

        return random_table_layout(rng, config.random_size, config.random_p_free, config.random_min_distance,
                                   name=f"table-random-{kind}-s{config.seed}-{index}")
    return random_layout(rng, config.random_size, config.random_p_free, config.random_min_distance,
                         name=f"random-{kind}-s{config.seed}-{index}")


class Trainer(JointTrainingLoop):
    """Owns the environment, both layers, their learners and buffers; the loop is :class:`TrainingLoop`'s."""

    def __init__(self, config: TrainConfig, run_dir: str | Path) -> None:
        from hide.agents.bodies import get_body
        from hide.agents.maze_env import MazeEnv
        from hide.controllers.ddpg import Controller, ControllerConfig
        from hide.planners.learner import PlannerLearner, PlannerReplay
        from hide.planners.planner import HiDePlanner, PlannerConfig

        super().__init__(run_dir)
        self.config = c = config
        # One intra-op thread: the batches are small, and on 2 shared cores extra threads only spin.
        torch.set_num_threads(c.torch_threads)
        _limit_numba_threads(c.torch_threads)
        torch.manual_seed(c.seed)
        self.rng = np.random.default_rng(c.seed)

        self.layout = random_training_layout(c, 0) if c.maze == RANDOM else _training_layout(c.maze)
        if c.body == ARM:
            self.env: Any = _table_env(c, [self.layout])
            spec = None  # the controller is a published one (controller_from)
        else:
            self.env = MazeEnv(body=get_body(c.body, c.physics), layouts=self.layout, max_steps=c.episode_step_cap,
                               random_start_goal=c.maze == ARENA, start_noise=c.start_noise)
            spec = self.env.unwrapped.body_spec
        self.cell_size = self.env.unwrapped.cell_size

        self.planner: Any
        self.planner_learner: PlannerLearner | None = None
        """``None`` when the planner is a frozen, published one (``planner_from``): it learns nothing."""
        self.planner_replay: PlannerReplay | None = None
        if c.planner_from:
            self.planner = self._published_planner(c.planner_from)
        else:
            start = self._initial_planner(c.planner_init) if c.planner_init else None
            self.planner = HiDePlanner(PlannerConfig.from_dict({
                **({} if start is None else start.config.to_dict()),
                **c.planner_config, "body": c.body, "horizon": c.horizon, "window": c.window,
                "cell_size": self.cell_size, "subgoal_threshold": c.subgoal_threshold, "subgoal_frame": c.subgoals}))
            if start is not None:
                self.planner.load_state_dict(start.state_dict())
            self.planner_learner = PlannerLearner(self.planner, c.planner_learner_config())
            self.planner_replay = PlannerReplay(c.planner_buffer)
        self.ppc = self.planner.config.pixels_per_cell
        self._use_layout(self.layout)

        if spec is None:
            self.controller = self._published_controller(c.controller_from)
            self._init_learners(c)
            return
        obs_dim = sum(size for _, size in spec.observation)
        # The controller sees the subgoals its co-trained planner proposes: the planner's subgoal box.
        # (absolute subgoals, HiDe-A: the planner's box of world positions; the controller observes its own)
        bounds = self.planner.interface().subgoal.bounds
        absolute = {"observes_position": True, "goal_frame": ABSOLUTE} if c.subgoals == ABSOLUTE else {}
        self.controller = Controller(ControllerConfig(
            obs_dim=obs_dim, goal_dim=2, action_dim=spec.action_dim, action_low=spec.action_low,
            action_high=spec.action_high, horizon=c.horizon, body=c.body,
            observation=tuple(spec.observation), control_period=spec.control_period,
            goal_threshold=c.subgoal_threshold, goal_bounds=bounds, cell_size=self.cell_size,
            footprint_radius=get_body(c.body).footprint_radius, **absolute))
        augment = None
        if c.controller_symmetry:
            from hide.controllers.symmetry import SymmetryAugmentation

            augment = SymmetryAugmentation(get_body(c.body, c.physics).symmetries())
        if c.controller_from:
            self.controller = self._published_controller(c.controller_from)
        self._init_learners(c, augment)

    def _init_learners(self, c: TrainConfig, augment: Any = None) -> None:
        """The controller's learner and replay, the counters; then the checkpoint, if the run has one."""
        from hide.controllers.ddpg import DDPGLearner
        from hide.controllers.hindsight import controller_replay

        self.controller_learner = DDPGLearner(self.controller, c.controller_learner_config(), augment=augment)
        self.controller_replay = controller_replay(self.controller.config.input_obs_dim,
                                                   self.controller.config.action_dim, c.controller_buffer)
        self.counters = Counters()
        self._arena_cache: _Arena | None = None
        if not self.load_checkpoint() and c.controller_init:
            self._init_controller(Path(c.controller_init))

    # --- the planner's view ------------------------------------------------------------------
    def _pixel(self, xy: np.ndarray, frame: GridFrame | None = None) -> np.ndarray:
        frame = frame or self.frame
        rc = frame.pixel_index(xy)
        return np.clip(rc, 0, [frame.height - 1, frame.width - 1])

    def _pose_pixel(self, xy: np.ndarray, frame: GridFrame | None = None) -> np.ndarray:
        """Continuous pixel coordinates of a position, moved onto the grid first: a pushed cube can leave it, and
        is then planned from the grid's edge (as :class:`~hide.hierarchy.HierarchicalAgent` does)."""
        frame = frame or self.frame
        return frame.world_to_pixel(frame.clip_inside(xy))

    def propose_subgoal(self, xy: np.ndarray, goal: np.ndarray, rehearsal: bool = False) -> np.ndarray:
        """Explored planner decision: an absolute subgoal (world metres) at a pixel centre; in a
        rehearsal episode a uniformly random free pixel of the arena inside the planner's window.
        A frozen published planner (``planner_from``) plans greedily, as under ``HierarchicalAgent``."""
        c = self.config
        grid_t, frame = (self._arena.grid_t, self._arena.frame) if rehearsal else (self.grid_t, self.frame)
        if self.planner_learner is None:
            if rehearsal:
                return self._random_subgoal(xy, grid_t[0].numpy(), frame)
            result = self.planner.plan(self.grid, frame, frame.clip_inside(xy), frame.clip_inside(goal))
            return np.asarray(result.absolute, dtype=np.float64)
        pixel = self.planner.explore(
            grid_t, torch.from_numpy(self._pixel(goal, frame))[None],
            torch.from_numpy(self._pose_pixel(xy, frame)).float()[None], self.rng,
            random_prob=1.0 if rehearsal else c.planner_random_prob,
            noise_px=c.planner_noise / frame.metres_per_pixel)
        return frame.pixel_center(pixel[0].numpy())

    def _random_subgoal(self, xy: np.ndarray, grid: np.ndarray, frame: GridFrame) -> np.ndarray:
        """A uniformly random free pixel's centre inside the frozen planner's declared subgoal box around ``xy``
        (where nothing is free, ``xy`` itself)."""
        (x_lo, x_hi), (y_lo, y_hi) = self.planner.interface().subgoal.bounds
        centres = frame.pixel_center(np.argwhere(grid > 0.5))
        offset = centres - xy
        inside = centres[(offset[:, 0] >= x_lo) & (offset[:, 0] <= x_hi) & (offset[:, 1] >= y_lo)
                         & (offset[:, 1] <= y_hi)]
        return inside[int(self.rng.integers(len(inside)))] if len(inside) else np.asarray(xy, dtype=np.float64)

    # --- what the controller sees -------------------------------------------------------------
    @property
    def _absolute(self) -> bool:
        """HiDe-A (``subgoals=absolute``): the controller gets world subgoals and observes its world position."""
        return self.controller.config.goal_frame == ABSOLUTE

    def _controller_obs(self, xy: np.ndarray, proprio: np.ndarray) -> np.ndarray:
        """The controller's observation row as its replay stores it: the proprioception, or (HiDe-A)
        ``[world xy, proprioception]``."""
        return np.concatenate([xy.astype(np.float32), proprio]) if self._absolute else proprio

    def _controller_goal(self, subgoal: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """The subgoal as the controller gets it at ``xy``: relative (HiDe), or the world point (HiDe-A)."""
        return subgoal.astype(np.float32) if self._absolute else (subgoal - xy).astype(np.float32)

    def _act(self, proprio: np.ndarray, xy: np.ndarray, subgoal: np.ndarray) -> np.ndarray:
        """The controller's greedy action toward ``subgoal``, handed what its interface declares (a subgoal
        farther than ``controller_reach`` as the point that far along the way)."""
        if self.config.controller_reach:
            subgoal = xy + shorten(subgoal - xy, self.config.controller_reach)
        if self._absolute:
            return self.controller.act(proprio, self._controller_goal(subgoal, xy), position=xy.astype(np.float32))
        return self.controller.act(proprio, self._controller_goal(subgoal, xy))

    @property
    def _arena(self) -> _Arena:
        """The open arena of rehearsal episodes (built on first use)."""
        if self._arena_cache is None:
            from hide.agents.bodies import get_body
            from hide.agents.maze_env import MazeEnv, arena_layout

            layout = arena_layout()
            grid = occupancy(layout, self.ppc)
            self._arena_cache = _Arena(
                MazeEnv(body=get_body(self.config.body, self.config.physics), layouts=layout,
                        max_steps=self.config.episode_step_cap, random_start_goal=True),
                torch.from_numpy(grid)[None], GridFrame.for_layout(layout, self.cell_size, self.ppc))
        return self._arena_cache

    # --- one training episode ----------------------------------------------------------------
    def run_episode(self, rehearsal: bool = False) -> dict[str, float]:
        """One explored training episode on the training maze; ``rehearsal``: in the open arena with
        random subgoals, storing controller transitions only (see ``TrainConfig.rehearsal_every``)."""
        c = self.config
        env = self._arena.env if rehearsal else self.env
        H = c.horizon
        k = self.counters
        frozen = bool(c.controller_from)
        planner_learns = self.planner_learner is not None
        episode_seed = int(c.seed * 1_000_003 + (2_000_000_000 + k.rehearsal_episodes if rehearsal else k.episode))
        if c.maze == RANDOM and not rehearsal:
            self._use_layout(random_training_layout(c, k.episode))
            obs, _ = env.reset(seed=episode_seed, options={"layout": self.layout})
        else:
            obs, _ = env.reset(seed=episode_seed)
        goal = np.asarray(obs["desired_goal"], dtype=np.float64)
        xy = np.asarray(obs["achieved_goal"], dtype=np.float64)
        attempts: list[Attempt] = []
        steps, success = 0, False

        for _attempt in range(H):
            subgoal = self.propose_subgoal(xy, goal, rehearsal)
            proprio = np.asarray(obs["observation"], dtype=np.float32)
            xy0, obs0 = xy.copy(), self._controller_obs(xy, proprio)
            believed = (0.0 if frozen or not planner_learns else
                        self.controller_learner.q_value(obs0, self._controller_goal(subgoal, xy0)))
            seg = Segment(obs=[obs0], xy=[xy0])
            reached = flipped = touched = jammed = False
            for _ in range(H):
                action = self._act(proprio, xy, subgoal)
                if not frozen:
                    action = self.controller_learner.explore(action, self.rng)
                obs, _, terminated, truncated, info = env.step(action)
                steps += 1
                xy = np.asarray(obs["achieved_goal"], dtype=np.float64)
                proprio = np.asarray(obs["observation"], dtype=np.float32)
                seg.actions.append(np.asarray(action, dtype=np.float32))
                seg.obs.append(self._controller_obs(xy, proprio))
                seg.xy.append(xy)
                flipped = c.flip_ends_episode and bool(info.get("flipped", False))
                touched = touched or bool(info.get("arm_hits_obstacle", False))
                jammed = jammed or bool(info.get("ee_stuck", False) and info.get("arm_hits_obstacle", False))
                reached = not flipped and bool(np.max(np.abs(subgoal - xy)) <= c.subgoal_threshold)
                success = not flipped and bool(info.get("is_success", False))
                if reached or success or flipped or truncated or steps >= c.episode_step_cap:
                    break
            if not frozen:
                self._store_controller_segment(seg, subgoal, fell=flipped)
            attempts.append((xy0, subgoal, xy.copy(), reached))
            failed_all_steps = not reached and len(seg.actions) >= H
            failed_test = failed_all_steps and (c.miss_test == "any" or jammed)
            if (planner_learns and not rehearsal and failed_test
                    and believed >= -H + c.penalty_margin):
                self._store_planner(xy0, subgoal, xy, goal, reward=-float(H), done=True,
                                    reached=False if c.miss_label == "any" or touched else None)
            if success or flipped or steps >= c.episode_step_cap:
                break
        if planner_learns and not rehearsal:
            self._store_planner_attempts(attempts, goal)
        self.counters.env_steps += steps
        reach = float(np.mean([a[3] for a in attempts]))
        return {"success": float(success), "steps": float(steps), "subgoal_reach": reach}

    # --- transitions -------------------------------------------------------------------------
    def _store_controller_segment(self, seg: Segment, subgoal: np.ndarray, fell: bool = False) -> None:
        """Primitive transitions toward ``subgoal`` plus hindsight copies (future and final goals);
        ``fell``: the segment ended with the body flipping over (a −H failure)."""
        from hide.controllers.hindsight import add_hindsight_segment

        add_hindsight_segment(self.controller_replay, np.stack(seg.obs), np.stack(seg.xy), np.stack(seg.actions),
                              subgoal, self.config.subgoal_threshold, self.rng,
                              fell=float(self.config.horizon) if fell else None,
                              goal_frame=self.controller.config.goal_frame)

    def _store_planner(self, xy0: np.ndarray, action_xy: np.ndarray, xy1: np.ndarray, goal: np.ndarray,
                       reward: float, done: bool, reached: bool | None = None) -> None:
        """One planner transition; ``reached``: whether the controller got to ``action_xy``'s pixel from
        ``xy0`` within H steps (the reachability map's label; ``None``: no label)."""
        to_rc = self._pose_pixel
        self.planner_replay.add(self.grid_id, goal_rc=self._pixel(goal), pos_rc=to_rc(xy0),
                                action_rc=self._pixel(action_xy), reward=reward, next_pos_rc=to_rc(xy1),
                                done=done, achieved_disp=to_rc(xy1) - to_rc(xy0), reached=reached)

    def _use_layout(self, layout: Layout) -> None:
        """Make ``layout`` the current training layout (``maze=random``: a new one every episode)."""
        self.layout = layout
        planned = layout.padded(self.config.margin) if self.config.margin else layout
        self.grid = occupancy(planned, self.ppc)
        self.frame = GridFrame.for_layout(planned, self.cell_size, self.ppc)
        if self.config.clearance:
            self.grid = grow_obstacles(self.grid, self.config.clearance / self.frame.metres_per_pixel)
        self.grid_t = torch.from_numpy(self.grid)[None]
        if self.planner_replay is not None:
            self.grid_id = self.planner_replay.add_grid(self.grid)

    def _initial_planner(self, ref: str) -> Any:
        """The published planner of ``planner_init``, whose layer config and weights start this run's planner."""
        from hide.registry import Registry

        planner = Registry().load_layer(ref, kind="planner")
        if not hasattr(planner, "attention") or planner.config.subgoal_frame != self.config.subgoals:
            raise ValueError(f"planner_init: {ref} is not a HiDe planner handing out {self.config.subgoals} "
                             "subgoals (a learned 2-D grid planner)")
        return planner

    def _published_controller(self, ref: str) -> Any:
        """The frozen controller of ``controller_from`` (``$HIDE_REGISTRY`` or the bundled registry)."""
        from hide.registry import Registry

        controller = Registry().load_layer(ref, kind="controller")
        iface = controller.interface()
        c = self.config
        if iface.body != c.body or iface.horizon != c.horizon or iface.subgoal.threshold != c.subgoal_threshold:
            raise ValueError(f"controller_from: {ref} is body={iface.body} H={iface.horizon} threshold="
                             f"{iface.subgoal.threshold}; this run needs body={c.body} H={c.horizon} "
                             f"threshold={c.subgoal_threshold}")
        if iface.subgoal.frame != c.subgoals or getattr(controller.config, "observes_position", False) != (
                c.subgoals == ABSOLUTE):
            raise ValueError(f"controller_from: {ref} takes {iface.subgoal.frame} subgoals; this run hands the "
                             f"controller {c.subgoals} ones (subgoals={c.subgoals})")
        controller.eval()
        return controller

    def _published_planner(self, ref: str) -> Any:
        """The frozen planner of ``planner_from`` (``$HIDE_REGISTRY`` or the bundled registry): it must plan on
        this run's grid (cell size) and hand out subgoals in the frame the controller is trained on."""
        from hide.hierarchy import observes
        from hide.registry import Registry

        planner = Registry().load_layer(ref, kind="planner")
        iface = planner.interface()
        c = self.config
        if iface.grid is None or iface.grid.cell_size != self.cell_size:
            cell = None if iface.grid is None else iface.grid.cell_size
            raise ValueError(f"planner_from: {ref} plans on {cell} m cells; this run's maze has {self.cell_size} m "
                             "cells")
        if iface.subgoal.frame != c.subgoals:
            raise ValueError(f"planner_from: {ref} hands out {iface.subgoal.frame} subgoals; this run trains the "
                             f"controller on {c.subgoals} ones (subgoals={c.subgoals})")
        if observes(iface):
            raise ValueError(f"planner_from: {ref} observes {list(observes(iface))} beyond the grid, position and "
                             "goal; HiDe's trainer hands a planner only those")
        planner.eval()
        return planner

    def _store_planner_attempts(self, attempts: list[Attempt], goal: np.ndarray) -> None:
        """Hindsight-action transitions for the episode's goal and two hindsight goals per attempt."""
        for t in planner_hindsight(attempts, goal, self.config.goal_threshold, self.rng):
            xy0, _, xy1, _ = attempts[t.attempt]
            # the action pixel was reached (the subgoal, or where the body got): one label per attempt
            self._store_planner(xy0, t.action, xy1, t.goal, reward=t.reward, done=t.done,
                                reached=True if t.first else None)

    # --- learning ----------------------------------------------------------------------------
    def update(self, controller_only: bool = False) -> dict[str, float]:
        c, out = self.config, {}
        if not c.controller_from and len(self.controller_replay) >= c.warmup_transitions:
            stats = self.controller_learner.updates(self.controller_replay, c.controller_updates, self.rng)
            self.counters.controller_updates += c.controller_updates
            out.update({f"controller/{k}": v for k, v in stats.items()})
        if (not controller_only and self.planner_learner is not None
                and len(self.planner_replay) >= c.warmup_transitions and c.planner_updates > 0):
            for _ in range(c.planner_updates):
                stats = self.planner_learner.update(self.planner_replay.sample(c.planner_batch, self.rng))
            self.counters.planner_updates += c.planner_updates
            out.update({f"planner/{k}": v for k, v in stats.items()})
        return out

    def greedy_eval(self, layouts: list[Layout] | None = None, episodes: int | None = None,
                    seed: int = 10_000) -> Any:
        """Greedy episodes on the training layout (the arena: random starts and goals), under the
        run's physics."""
        from hide.agents.bodies import get_body
        from hide.agents.maze_env import MazeEnv

        c = self.config
        adapter = None
        if c.margin or c.controller_reach or c.clearance:  # the composed agent's adapter: plan and act as trained
            from hide.composer import Adapter

            adapter = Adapter(reach=c.controller_reach, margin=c.margin, clearance=c.clearance)
        agent = HierarchicalAgent(self.planner, self.controller, horizon=c.horizon, adapter=adapter)
        if layouts is None and c.maze == RANDOM:
            layouts = [random_training_layout(c, i, evaluation=True) for i in range(episodes or c.eval_episodes)]
        if c.body == ARM:
            env: Any = _table_env(c, layouts or [self.layout])
            try:
                return evaluate(agent, c.body, layouts or [self.layout], episodes or c.eval_episodes,
                                seed=seed, max_steps=c.episode_step_cap, env=env)
            finally:
                env.close()
        env = MazeEnv(body=get_body(c.body, c.physics), layouts=self.layout, max_steps=c.episode_step_cap,
                      random_start_goal=layouts is None and c.maze == ARENA)
        return evaluate(agent, c.body, layouts or [self.layout], episodes or c.eval_episodes,
                        seed=seed, max_steps=c.episode_step_cap, env=env)

    # --- the loop's hooks ----------------------------------------------------------------------
    @property
    def title(self) -> str:
        return f"{self.config.body}/{self.config.maze} s{self.config.seed}"

    def before_training(self) -> None:
        if self.counters.episode == 0:
            self._snapshot_planner()  # the untrained window, for the pictures

    def train_episode(self) -> EpisodeReport:
        """One maze episode and both layers' updates; every ``rehearsal_every``-th, an arena rehearsal."""
        c, k = self.config, self.counters
        report = super().train_episode()
        if c.rehearsal_every and k.episode % c.rehearsal_every == 0:
            self.run_episode(rehearsal=True)
            self.update(controller_only=True)
            k.rehearsal_episodes += 1
        return report

    def evaluate(self, losses: dict[str, float], rolling: dict[str, float]) -> dict[str, Any]:
        row = super().evaluate(losses, rolling)
        self._snapshot_planner()
        return row

    def _snapshot_planner(self) -> None:
        """Planner weights at each evaluation (small): what the window-over-training pictures read (none for a
        frozen published planner, which does not change)."""
        if self.planner_learner is None:
            return
        snapshots = self.run_dir / "snapshots"
        snapshots.mkdir(parents=True, exist_ok=True)
        name = f"planner-{self.counters.episode:06d}"
        tmp = snapshots / f".{name}.tmp"
        save_file({n: t.detach().contiguous() for n, t in self.planner.state_dict().items()}, str(tmp))
        os.replace(tmp, snapshots / f"{name}.safetensors")

    # --- checkpoints -------------------------------------------------------------------------
    def _init_controller(self, run_dir: Path) -> None:
        """Start from another run's checkpointed controller learner (same body and network)."""
        found = load_checkpoint(run_dir, CHECKPOINT_VERSION)
        if found is None:
            raise ValueError(f"controller_init: {run_dir} holds no checkpoint.json")
        state, tensors = found
        other = TrainConfig.from_dict(state["config"])
        if (other.body, other.horizon, other.subgoal_threshold) != (self.config.body, self.config.horizon,
                                                                    self.config.subgoal_threshold):
            raise ValueError(f"controller_init: {run_dir} trained body={other.body} H={other.horizon} "
                             f"threshold={other.subgoal_threshold}, this run needs body={self.config.body} "
                             f"H={self.config.horizon} threshold={self.config.subgoal_threshold}")
        if other.subgoals != self.config.subgoals:
            raise ValueError(f"controller_init: {run_dir} trained a controller of {other.subgoals} subgoals, this run "
                             f"needs one of {self.config.subgoals} subgoals (subgoals={self.config.subgoals})")
        self.controller_learner.load_checkpoint_tensors(prefixed(tensors, "controller_learner"))

    def after_resume(self, saved: TrainConfig) -> None:
        """Record each schedule change (``physics``, ``rehearsal_every``) a continued run makes."""
        k = self.counters
        changed = [name for name, same in (("physics", _scheme(saved) == _scheme(self.config)),
                                           ("rehearsal_every", saved.rehearsal_every == self.config.rehearsal_every))
                   if not same]
        for name in changed:
            was, now = getattr(saved, name), getattr(self.config, name)
            k.config_changes.append({"episode": k.episode, "env_steps": k.env_steps, "field": name,
                                     "from": was, "to": now})
            print(f"{self.run_dir}: continuing at episode {k.episode} with {name}={now!r} (was {was!r})")

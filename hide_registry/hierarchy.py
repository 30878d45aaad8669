"""How a composed agent acts: the planner proposes a subgoal, the controller acts toward it.

This is the one code path for acting — training evaluation, ``hide eval``, and the ``/v1/act``
endpoint all go through :class:`HierarchicalAgent`. The functional decomposition is enforced here:
the planner gets only the occupancy grid, the body's world xy and the goal; the controller gets only
the body's proprioception and the subgoal relative to its current position.

A layer may declare that it sees more, in its interface's ``extra["observes"]`` — what the flat HRL
baselines need (HAC: both levels see the same state, :mod:`hide.planners.flat`), and nothing else gets:

* a planner that observes ``"proprioception"`` is also handed the body's proprioception
  (``plan(..., observation=...)``);
* a controller that observes ``"position"`` is also handed the body's world position
  (``act(obs, goal, position=xy)``, :attr:`~hide.controllers.configs.ControllerConfig.observes_position`);
* a controller whose ``subgoal.frame`` is ``absolute`` gets the subgoal in world coordinates instead of
  relative to its position;
* a planner that declares ``extra["replan"] = "every_horizon"`` (HIRO's) is asked again only every
  ``horizon`` steps, not also when its subgoal is reached.

A relative-frame controller is handed ``subgoal − xy`` at every step, the subgoal a fixed world point
``s_t + g_t`` between two plans: that is HIRO's goal transition ``h(s, g, s') = s + g − s'`` applied step
after step (``g_i = s_t + g_t − s_i``), so a HIRO-trained pair acts here exactly as it was trained.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

import numpy as np

from hide.agents.grid import GridFrame, grow_obstacles, occupancy
from hide.agents.maze import Layout
from hide.interface import ControllerLayer, PlannerLayer
from hide.stats import wilson_interval


class SubgoalAdapter(Protocol):
    """An explicit, recorded unit change between a planner's world and a controller's world."""

    scale: float
    """Planner metres per controller metre (e.g. 4 m maze cells planning for 0.05 m table cells: 80)."""
    clearance: float
    """Controller metres by which obstacles are grown before planning (0: the grid as it is)."""
    reach: float
    """The longest relative subgoal (controller metres) the controller is handed (0: no limit)."""
    offset: tuple[float, ...]
    """Planner metres added after scaling: ``planner_xy = scale * controller_xy + offset``."""


def shorten(relative: np.ndarray, reach: float) -> np.ndarray:
    """``relative`` cut to length ``reach`` along its direction if it is longer (``reach`` 0: unchanged)."""
    if not reach:
        return relative
    distance = float(np.linalg.norm(relative))
    if distance <= reach:
        return relative
    return relative * (reach / distance)


def observes(spec: Any) -> tuple[str, ...]:
    """What a layer declares it sees beyond its kind's usual inputs (``interface.extra["observes"]``)."""
    return tuple(str(v) for v in (spec.extra.get("observes") or ()))


@dataclass
class PlanStep:
    """One planner decision, kept for pictures and the REST API."""

    step: int
    position: tuple[float, ...]
    subgoal: tuple[float, ...]
    covariance: list[list[float]] | None = None


class HierarchicalAgent:
    """A planner on top of a controller, re-planning every ``horizon`` steps or when the subgoal is reached.

    ``adapter.scale`` and ``adapter.offset`` (if given) map the controller's world (metres) into the planner's
    world: the planner sees ``xy * scale + offset`` on a grid of its own cell size (centred on the maze in the
    planner's world); subgoals come back as ``(subgoal - offset) / scale``.
    ``adapter.clearance`` grows the obstacles of the planner's grid (:func:`hide.agents.grid.grow_obstacles`);
    ``adapter.reach`` caps how far ahead the controller is told to go (:func:`shorten`);
    ``adapter.margin`` adds free cells around the layout the planner may plan on.
    Positions outside the grid (a pushed cube can leave it) are planned from the nearest grid point.
    """

    def __init__(self, planner: PlannerLayer, controller: ControllerLayer, *, adapter: SubgoalAdapter | None = None,
                 horizon: int | None = None, threshold: float | None = None) -> None:
        for role, layer, protocol in (("planner", planner, PlannerLayer), ("controller", controller,
                                                                              ControllerLayer)):
            if not isinstance(layer, protocol):
                wants = "interface() and plan(...)" if role == "planner" else "interface() and act(...)"
                raise TypeError(f"the {role} must have {wants} (hide.interface.{protocol.__name__}); got "
                                f"{type(layer).__name__}")
        self.planner = planner
        self.controller = controller
        self.adapter = adapter
        ctrl_iface = controller.interface()
        self.horizon = int(horizon or ctrl_iface.horizon)
        self.threshold = float(threshold if threshold is not None else ctrl_iface.subgoal.threshold)
        self.scale = float(adapter.scale) if adapter is not None else 1.0
        offset = getattr(adapter, "offset", None)
        dims = len(planner.interface().subgoal.dims)
        self.offset = np.zeros(dims) if offset is None else np.asarray(offset, dtype=np.float64)
        self.clearance = float(getattr(adapter, "clearance", 0.0) or 0.0)
        self.reach = float(getattr(adapter, "reach", 0.0) or 0.0)
        self.margin = int(getattr(adapter, "margin", 0) or 0)
        planner_iface = planner.interface()
        self.planner_observes_proprioception = "proprioception" in observes(planner_iface)
        """Hand the planner the body's proprioception (a flat HRL planner's declared input)."""
        self.replan_on_reach = planner_iface.extra.get("replan") != "every_horizon"
        """Re-plan once the subgoal is reached as well as every ``horizon`` steps; off for a planner that
        declares ``extra["replan"] = "every_horizon"`` (HIRO: a new goal every ``c`` steps, no earlier)."""
        self.controller_observes_position = "position" in observes(ctrl_iface)
        """Hand the controller the body's world position (in controller units)."""
        self.controller_goal_absolute = ctrl_iface.subgoal.frame == "absolute"
        """Hand the controller the subgoal as a world point rather than relative to its position."""
        self._grid: np.ndarray | None = None
        self._frame: Any = None
        """A :class:`~hide.agents.grid.GridFrame` (mazes) or :class:`~hide.agents.voxels.VoxelFrame` (joint-space
        maps)."""
        self.subgoal: np.ndarray | None = None
        self.plans: list[PlanStep] = []
        self._since_plan = 0
        self._steps = 0

    # --- episode state ----------------------------------------------------------------------
    def reset(self, layout: Layout, cell_size: float) -> None:
        """Start an episode on ``layout`` whose cells are ``cell_size`` metres in the body's world."""
        grid_spec = self.planner.interface().grid
        ppc = grid_spec.pixels_per_cell
        layout = layout.padded(self.margin)
        self._grid = occupancy(layout, ppc)
        self._frame = GridFrame.for_layout(layout, cell_size * self.scale, ppc)
        if self.clearance:
            self._grid = grow_obstacles(self._grid, self.clearance * self.scale / self._frame.metres_per_pixel)
        self.subgoal = None
        self.plans = []
        self._since_plan = 0
        self._steps = 0

    def reset_grid(self, grid: np.ndarray, frame: Any) -> None:
        """Start an episode on a planning grid the environment provides (a 3-D joint-space voxel map with its
        :class:`~hide.agents.voxels.VoxelFrame`), in the planner's own units: no scale, clearance or margin apply."""
        if self.scale != 1.0 or self.clearance or self.margin:
            raise ValueError("an adapter's scale, clearance and margin apply to mazes; a grid given by the "
                             "environment is planned on as it is")
        self._grid, self._frame = grid, frame
        self.subgoal = None
        self.plans = []
        self._since_plan = 0
        self._steps = 0

    def episode_state(self) -> dict[str, Any]:
        """The running episode's state as JSON values (current subgoal, steps on it, steps in all), for
        :meth:`restore_episode` — e.g. a server that keeps no session state between requests."""
        return {"subgoal": None if self.subgoal is None else [float(v) for v in self.subgoal],
                "since_plan": int(self._since_plan), "steps": int(self._steps)}

    def restore_episode(self, state: dict[str, Any]) -> None:
        """Continue an episode from :meth:`episode_state` (after :meth:`reset` on the same layout; the list
        of past ``plans`` starts empty)."""
        sub = state.get("subgoal")
        self.subgoal = None if sub is None else np.asarray(sub, dtype=np.float64).reshape(len(self.offset))
        self._since_plan, self._steps = int(state["since_plan"]), int(state["steps"])

    def replan(self, xy: np.ndarray, goal: np.ndarray, observation: np.ndarray | None = None) -> np.ndarray:
        """Ask the planner for a new absolute subgoal (body world, metres) from position ``xy``;
        ``observation``: the body's proprioception, for a planner that declares it observes it."""
        if self._grid is None or self._frame is None:
            raise RuntimeError("call reset(layout, cell_size) before acting")
        seen = {}
        if self.planner_observes_proprioception:
            if observation is None:
                raise ValueError("this planner observes the body's proprioception: replan(..., observation=)")
            seen["observation"] = np.asarray(observation, dtype=np.float32)
        result = self.planner.plan(self._grid, self._frame, self._inside(self.to_planner(xy)),
                                   self._inside(self.to_planner(goal)), **seen)
        self.subgoal = (np.asarray(result.absolute, dtype=np.float64) - self.offset) / self.scale
        cov = getattr(result, "covariance", None)
        self.plans.append(PlanStep(self._steps, tuple(float(v) for v in xy), tuple(float(v) for v in self.subgoal),
                                   None if cov is None else np.asarray(cov).tolist()))
        self._since_plan = 0
        return self.subgoal

    def to_planner(self, xy: np.ndarray) -> np.ndarray:
        """A controller-world point in the planner's world (``xy * scale + offset``)."""
        return np.asarray(xy, dtype=np.float64) * self.scale + self.offset

    def _inside(self, xy: np.ndarray) -> np.ndarray:
        """``xy`` (planner world) moved onto the grid if it lies outside (a quarter pixel inside the edge)."""
        return self._frame.clip_inside(xy)

    def needs_plan(self, xy: np.ndarray) -> bool:
        """True at the start, after ``horizon`` steps on one subgoal, or once the subgoal is reached (unless
        the planner re-plans only every ``horizon`` steps: :attr:`replan_on_reach`)."""
        if self.subgoal is None or self._since_plan >= self.horizon:
            return True
        return self.replan_on_reach and bool(np.max(np.abs(self.subgoal - xy)) <= self.threshold)

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The primitive action for a dict observation (``observation``, ``achieved_goal``, ``desired_goal``)."""
        xy = np.asarray(obs["achieved_goal"], dtype=np.float64)
        proprio = np.asarray(obs["observation"], dtype=np.float32)
        if self.needs_plan(xy):
            self.replan(xy, np.asarray(obs["desired_goal"], dtype=np.float64), proprio)
        relative = shorten(self.subgoal - xy, self.reach)
        self._since_plan += 1
        self._steps += 1
        goal = xy + relative if self.controller_goal_absolute else relative
        if self.controller_observes_position:
            return self.controller.act(proprio, goal.astype(np.float32), position=xy.astype(np.float32))
        return self.controller.act(proprio, goal.astype(np.float32))


@dataclass
class EpisodeRecord:
    layout: str
    success: bool
    steps: int
    cause: str
    """``success``, ``timeout``, ``flipped`` (ant on its back at the end), ``stuck`` (barely moved);
    for the arm also ``cube_off_table`` (knocked off) and ``ee_stuck`` (the end effector was stuck
    against an obstacle during the episode); for the reacher ``collision`` (the arm touched the world)."""
    final_distance: float
    trajectory: list[tuple[float, float]] = field(default_factory=list, repr=False)
    subgoals: list[tuple[float, float]] = field(default_factory=list, repr=False)


@dataclass
class EvalResult:
    episodes: int
    successes: int
    success_rate: float
    mean_steps_success: float | None
    seed: int
    wall_clock_s: float
    causes: dict[str, int]
    records: list[EpisodeRecord] = field(default_factory=list, repr=False)

    def by_layout(self) -> dict[str, dict[str, Any]]:
        """Per layout name: episodes, successes, success rate, mean steps of successes and outcomes."""
        groups: dict[str, list[EpisodeRecord]] = {}
        for r in self.records:
            groups.setdefault(r.layout, []).append(r)
        out = {}
        for name, recs in groups.items():
            wins = [r.steps for r in recs if r.success]
            causes: dict[str, int] = {}
            for r in recs:
                causes[r.cause] = causes.get(r.cause, 0) + 1
            out[name] = {"episodes": len(recs), "successes": len(wins), "success_rate": len(wins) / len(recs),
                         "mean_steps_success": float(np.mean(wins)) if wins else None, "causes": causes}
        return out

    @property
    def success_ci95(self) -> tuple[float, float]:
        """The 95 % Wilson interval of :attr:`success_rate`."""
        return wilson_interval(self.successes, self.episodes)

    def to_dict(self, with_records: bool = False) -> dict[str, Any]:
        out = {k: v for k, v in asdict(self).items() if k != "records"}
        if self.episodes:
            out["success_ci95"] = [round(v, 4) for v in self.success_ci95]
        if 1 < len({r.layout for r in self.records}) <= 16:
            out["by_layout"] = self.by_layout()
        if with_records:
            out["records"] = [{k: v for k, v in asdict(r).items() if k not in ("trajectory", "subgoals")}
                              for r in self.records]
        return out


def run_episode(env: Any, agent: HierarchicalAgent, layout: Layout, seed: int, max_steps: int,
                keep_trajectory: bool = False, on_step: Callable[[Any], None] | None = None) -> EpisodeRecord:
    """One greedy episode of ``agent`` in ``env`` on ``layout``; ``on_step(env)`` runs after the reset and
    after every step (e.g. to render frames)."""
    base = env.unwrapped
    planning_grid = getattr(base, "planning_grid", None)
    if planning_grid is not None:  # the env maps its own task to the planner's grid (the reacher's joint map)
        obs, info = env.reset(seed=seed, options={"task": layout})
        agent.reset_grid(*planning_grid())
    else:
        obs, info = env.reset(seed=seed, options={"layout": layout})
        agent.reset(layout, base.cell_size)
    if on_step is not None:
        on_step(env)
    start = np.asarray(obs["achieved_goal"], dtype=np.float64).copy()
    trajectory = [tuple(map(float, start))]
    success, steps, flipped, ee_stuck = False, 0, False, False
    for steps in range(1, max_steps + 1):  # noqa: B007 - steps is used after the loop
        obs, _, terminated, truncated, info = env.step(agent.act(obs))
        if on_step is not None:
            on_step(env)
        if keep_trajectory:
            trajectory.append(tuple(map(float, obs["achieved_goal"])))
        flipped = bool(info.get("flipped", False))
        ee_stuck = ee_stuck or bool(info.get("ee_stuck", False) and info.get("arm_hits_obstacle", False))
        if info.get("is_success", False):
            success = True
            break
        if terminated or truncated:
            break
    final = np.asarray(obs["achieved_goal"], dtype=np.float64)
    distance = float(np.max(np.abs(final - np.asarray(obs["desired_goal"]))))
    if success:
        cause = "success"
    elif info.get("cube_off_table", False):
        cause = "cube_off_table"
    elif info.get("collision", False):
        cause = "collision"
    elif flipped:
        cause = "flipped"
    elif ee_stuck:
        cause = "ee_stuck"
    elif float(np.max(np.abs(final - start))) < 0.5 * base.cell_size:
        cause = "stuck"
    else:
        cause = "timeout"
    return EpisodeRecord(layout.name, success, steps, cause, distance, trajectory if keep_trajectory else [],
                         [p.subgoal for p in agent.plans] if keep_trajectory else [])


def make_env(body: str, layouts: Sequence[Layout], max_steps: int, **kwargs: Any) -> Any:
    """The environment a ``body``'s agent is evaluated in: a maze, or the arm's table (obstacle pool
    sized for the largest of ``layouts``); ``kwargs`` go to the env (e.g. ``render_mode``)."""
    if body == "arm":
        from hide.agents.arm.push_env import ArmPushEnv

        return ArmPushEnv(layouts=list(layouts), max_steps=max_steps, **kwargs)
    from hide.agents.maze_env import MazeEnv  # heavy import kept local: the registry CLI loads fast

    return MazeEnv(body=body, layouts=layouts[0], max_steps=max_steps, **kwargs)


def evaluate(agent: HierarchicalAgent, body: str, layouts: Sequence[Layout], episodes: int | None = None,
             seed: int = 0, max_steps: int = 1000, keep_trajectories: bool = False,
             env: Any = None, progress: Any = None) -> EvalResult:
    """Greedy episodes, one per layout in turn (``episodes`` defaults to one per layout).

    Success is reported by the environment: the paper's ``|goal − xy|∞ ≤ 1 m`` in the mazes, the
    cube within 2.5 cm of the goal on the table (``body="arm"``).
    """
    layouts = list(layouts)
    if not layouts:
        raise ValueError("evaluate() needs at least one layout")
    episodes = len(layouts) if episodes is None else int(episodes)
    env = env or make_env(body, layouts, max_steps)
    t0 = time.perf_counter()
    records = []
    for ep in range(episodes):
        records.append(run_episode(env, agent, layouts[ep % len(layouts)], seed + ep, max_steps,
                                   keep_trajectories))
        if progress is not None:
            progress(ep + 1, episodes, records[-1])
    successes = sum(r.success for r in records)
    steps = [r.steps for r in records if r.success]
    causes: dict[str, int] = {}
    for r in records:
        causes[r.cause] = causes.get(r.cause, 0) + 1
    return EvalResult(episodes, successes, successes / episodes if episodes else 0.0,
                      float(np.mean(steps)) if steps else None, seed, time.perf_counter() - t0, causes,
                      records)


def evaluate_tasks(agent: Any, tasks: Sequence[Any], *, seed: int = 0, max_steps: int | None = None,
                   env: Any = None, keep_trajectories: bool = False,
                   progress: Callable[[int, int, Any], None] | None = None) -> EvalResult:
    """Greedy episodes of a hierarchical ``agent`` on reacher ``tasks`` (``hide.agents.reacher3d.tasks.ReacherTask``,
    one episode each) in ``env`` (a ``Reacher3DEnv``; a new one if None): the maze's
    :class:`EvalResult`, so ``hide eval --json`` writes the same record. ``max_steps``: the reacher env's own
    episode length if None."""
    from hide.agents.reacher3d.env import EPISODE_STEPS, Reacher3DEnv

    steps = EPISODE_STEPS if max_steps is None else max_steps
    env = env or Reacher3DEnv(max_steps=steps)
    t0 = time.perf_counter()
    records = []
    for i, task in enumerate(tasks):
        records.append(run_episode(env, agent, task, seed + i, steps, keep_trajectories))
        if progress is not None:
            progress(i + 1, len(tasks), records[-1])
    wins = [r.steps for r in records if r.success]
    causes: dict[str, int] = {}
    for r in records:
        causes[r.cause] = causes.get(r.cause, 0) + 1
    n = len(records)
    return EvalResult(n, len(wins), len(wins) / n if n else 0.0, float(np.mean(wins)) if wins else None, seed,
                      time.perf_counter() - t0, causes, records)

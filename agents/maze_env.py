"""``MazeEnv``: a body (ball or ant) in a maze layout, as a goal-conditioned gymnasium environment.

Observations are dicts with strictly separated state spaces (the paper's premise):

* ``"observation"`` — proprioception only (float64; ball ``(rot, vx, vy, ω)``, ant 27 values, see
  :mod:`hide.agents.bodies`): what the controller sees, together with a goal relative to its position;
* ``"achieved_goal"`` — the body's world xy (metres, origin at the maze centre, +y north);
* ``"desired_goal"`` — the end goal's world xy.

The planner sees only the occupancy grid (:meth:`MazeEnv.occupancy`), ``achieved_goal`` and
``desired_goal``. Reward is sparse: 0 at the goal, −1 otherwise; ``info["is_success"]`` is the
paper's test ``|goal − xy|∞ ≤ 1 m``; an episode terminates on success and is truncated after
``max_steps`` actions. The ant reports ``info["flipped"]`` (torso up-axis below the horizon) but,
as in the paper, flipping does not end the episode.

Goal-env conventions (Gymnasium-Robotics' ``GoalEnv``): :meth:`MazeEnv.compute_reward`,
:meth:`MazeEnv.compute_terminated` and :meth:`MazeEnv.compute_truncated` take batches of
``achieved_goal``/``desired_goal`` (any leading shape) and give what :meth:`MazeEnv.step` would, so
hindsight relabelling (Stable-Baselines3's ``HerReplayBuffer``) recomputes rewards from stored goals.
Every reset starts from ``mujoco.mj_resetData``: no solver state (warm starts) carries over from the
previous episode, so a seed fixes the episode exactly.

Layouts can change per episode (``reset(options={"layout": ...})`` or a list of layouts sampled
uniformly); compiled MuJoCo models are cached per layout, so switching back is free.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; must precede the first `import mujoco`

from collections import OrderedDict  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from typing import Any  # noqa: E402

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from gymnasium import spaces  # noqa: E402

from hide.agents.bodies import BODY_NAMES, Body, get_body  # noqa: E402
from hide.agents.grid import GridFrame, occupancy  # noqa: E402
from hide.agents.maze import Layout, validate  # noqa: E402

SUCCESS_THRESHOLD = 1.0
"""End-goal test: ``|goal − xy|∞ ≤ 1 m`` on both axes (reference §4.6)."""

GOAL_JITTER = 0.4
"""Random goals (``random_start_goal``) lie within ±0.4·S of a free cell's centre (reference §5.1)."""


class _Compiled:
    """One layout's compiled model, its data and the body's per-step readers."""

    __slots__ = ("model", "data", "binding", "goal_site")

    def __init__(self, body: Body, layout: Layout, cell_size: float) -> None:
        self.model = mujoco.MjModel.from_xml_string(body.model_xml(layout, cell_size))
        self.data = mujoco.MjData(self.model)
        self.binding = body.bind(self.model, self.data)
        self.goal_site = self.model.site("goal").id


class MazeEnv(gym.Env):
    """A body in a maze; see the module docstring for observations, reward and episode ends.

    Args:
        body: ``"ball"`` or ``"ant"``, or a :class:`~hide.agents.bodies.base.Body` instance.
        layouts: one layout or several (one is drawn uniformly per episode unless ``reset`` names one).
        cell_size: metres per maze cell (4 m in the paper).
        max_steps: actions per episode before ``truncated``; ``None``: no limit of its own (the
            gymnasium ids leave truncation to the ``TimeLimit`` that ``max_episode_steps`` adds).
        render_mode: ``None`` or ``"rgb_array"`` (top-down frames, :mod:`hide.agents.render`).
        random_start_goal: draw the start uniformly among free cells (at the cell centre) and the goal
            in a different free cell, uniformly within ±0.4·S of its centre (the open-arena task for
            controller pre-training; also the reference's ``*Random`` variants).
        render_size: ``(height, width)`` of rendered frames.
        start_noise: extra uniform noise ``U(−n, n)`` on every initial velocity (m/s, rad/s) on top of the
            body's own reset noise — training only (the paper's RRT-S+LL*: "more noise to the starting
            states, which leads to more robust control policies"); 0 keeps the reference's resets.
        cache_size: how many compiled layouts to keep (least recently used are dropped).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, body: str | Body = "ball", layouts: Layout | Sequence[Layout] | None = None,
                 cell_size: float = 4.0, max_steps: int | None = 1000, render_mode: str | None = None,
                 random_start_goal: bool = False, render_size: tuple[int, int] = (480, 480),
                 cache_size: int = 64, start_noise: float = 0.0) -> None:
        if not (np.isfinite(start_noise) and start_noise >= 0):
            raise ValueError(f"start_noise must be a finite number >= 0, got {start_noise!r}")
        if isinstance(body, str):
            if body not in BODY_NAMES:
                raise ValueError(f"unknown body {body!r} (expected one of {', '.join(BODY_NAMES)})")
            body = get_body(body)
        if layouts is None:
            raise ValueError("MazeEnv needs a layout (or a list of layouts), got None")
        layouts = [layouts] if isinstance(layouts, Layout) else list(layouts)
        if not layouts or not all(isinstance(lay, Layout) for lay in layouts):
            raise ValueError(f"layouts must be a Layout or a non-empty sequence of Layouts, got {layouts!r}")
        if not cell_size > 0:
            raise ValueError(f"cell_size must be > 0 metres, got {cell_size}")
        if max_steps is not None and max_steps < 1:
            raise ValueError(f"max_steps must be >= 1 (or None: no limit), got {max_steps}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unsupported render_mode {render_mode!r} (expected None or 'rgb_array')")
        self.body = body
        self.body_spec = body.spec
        self.layouts = [validate(lay) for lay in layouts]
        self.cell_size = float(cell_size)
        self.max_steps = None if max_steps is None else int(max_steps)
        self._step_limit = self.max_steps or 0  # 0: never truncate here
        self.render_mode = render_mode
        self.random_start_goal = bool(random_start_goal)
        self.start_noise = float(start_noise)
        self.render_size = render_size
        self.metadata = {**self.metadata, "render_fps": round(1.0 / body.spec.control_period)}

        spec = body.spec
        self.control_period = spec.control_period
        self.frame_skip = spec.frame_skip
        # Goals and positions are unbounded in the space: layouts (and so extents) change per episode.
        xy_space = spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float64)
        self.observation_space = spaces.Dict({
            "observation": spaces.Box(-np.inf, np.inf, shape=(spec.obs_dim,), dtype=np.float64),
            "achieved_goal": xy_space,
            "desired_goal": xy_space,
        })
        self.action_space = spaces.Box(spec.action_low, spec.action_high, shape=(spec.action_dim,),
                                       dtype=np.float32)

        self._cache: OrderedDict[tuple[tuple[str, ...], float], _Compiled] = OrderedDict()
        self._cache_size = max(1, int(cache_size))
        self._renderer: Any = None
        self._renderer_model: Any = None
        self._goal = np.zeros(2)
        self._steps = 0
        self._switch(self.layouts[0])

    # --- model management ----------------------------------------------------------------------
    def _switch(self, layout: Layout) -> None:
        """Make ``layout`` current, compiling its model only the first time it is seen."""
        key = (layout.rows, self.cell_size)
        compiled = self._cache.get(key)
        if compiled is None:
            compiled = _Compiled(self.body, layout, self.cell_size)
            self._cache[key] = compiled
            while len(self._cache) > self._cache_size:
                self._cache.popitem(last=False)
        else:
            self._cache.move_to_end(key)
        self.layout = layout
        self._compiled = compiled
        self.model, self.data = compiled.model, compiled.data
        b = compiled.binding
        self._observe, self._qpos, self._ctrl, self._extra = b.observe, b.qpos, b.ctrl, b.extra_info

    # --- gymnasium API ---------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start an episode.

        ``options`` (all optional): ``"layout"`` — a :class:`Layout` for this episode (otherwise
        one of the env's layouts, drawn uniformly); ``"start"`` / ``"goal"`` — world xy overriding
        the layout's (or the random) start and goal.
        """
        super().reset(seed=seed)
        options = options or {}
        rng = self.np_random
        layout = episode_layout(options, self.layouts, rng)
        if layout is not self.layout:
            self._switch(validate(layout) if layout not in self.layouts else layout)

        s = self.cell_size
        if self.random_start_goal:
            free = layout.free_cells()
            if len(free) < 2:
                raise ValueError(f"random_start_goal needs >= 2 free cells, layout {layout.name!r} has "
                                 f"{len(free)}")
            i, k = rng.choice(len(free), size=2, replace=False)
            start = layout.cell_center(*free[int(i)], s)
            gx, gy = layout.cell_center(*free[int(k)], s)
            goal = (gx + rng.uniform(-GOAL_JITTER, GOAL_JITTER) * s,
                    gy + rng.uniform(-GOAL_JITTER, GOAL_JITTER) * s)
        else:
            start = layout.cell_center(*layout.start, s)
            goal = layout.cell_center(*layout.goal, s)
        if "start" in options:
            start = as_xy(options["start"], "options['start']")
        if "goal" in options:
            goal = as_xy(options["goal"], "options['goal']")

        # From MuJoCo's reset state (time 0, no warm start, no contacts of the last episode): with
        # only the body's noise on top, the same seed gives the same episode whatever ran before.
        mujoco.mj_resetData(self.model, self.data)
        self.body.reset(self.model, self.data, rng, (float(start[0]), float(start[1])))
        if self.start_noise:
            self.data.qvel[:] += rng.uniform(-self.start_noise, self.start_noise, size=self.model.nv)
        self.set_goal(goal)
        mujoco.mj_forward(self.model, self.data)
        self._steps = 0
        obs = self._obs()
        return obs, self._info(obs["achieved_goal"])

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Apply ``action`` (clamped to [−1, 1] by MuJoCo's ctrlrange) for one control period."""
        self._ctrl[:] = action
        mujoco.mj_step(self.model, self.data, nstep=self.frame_skip)
        self._steps += 1
        xy = self._qpos[0:2].copy()
        goal = self._goal
        # Plain-float L∞ test: cheaper than numpy reductions on two elements, and a Python bool.
        x, y = xy.tolist()
        gx, gy = goal.tolist()
        success = abs(x - gx) <= SUCCESS_THRESHOLD and abs(y - gy) <= SUCCESS_THRESHOLD
        obs = {"observation": self._observe(), "achieved_goal": xy, "desired_goal": goal.copy()}
        info = {"is_success": success}
        if self._extra is not None:
            info.update(self._extra())
        truncated = self._step_limit > 0 and self._steps >= self._step_limit
        return obs, (0.0 if success else -1.0), success, truncated, info

    # --- goal-env conventions (vectorised; what step() computes, from goals alone) -------------
    @staticmethod
    def goal_reached(achieved_goal: np.ndarray, desired_goal: np.ndarray) -> np.ndarray:
        """``|desired − achieved|∞ ≤ 1 m`` per goal pair; any leading batch shape, last axis (x, y)."""
        achieved = np.asarray(achieved_goal, dtype=np.float64)
        desired = np.asarray(desired_goal, dtype=np.float64)
        return np.max(np.abs(desired - achieved), axis=-1) <= SUCCESS_THRESHOLD

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray,
                       info: Any = None) -> np.ndarray | float:
        """The sparse reward of :meth:`step` (0 at the goal, −1 otherwise) for goal pairs; ``info`` unused.

        Batched inputs ``(..., 2)`` give a float64 array of shape ``(...)``, a single pair a float.
        """
        reward = self.goal_reached(achieved_goal, desired_goal).astype(np.float64) - 1.0
        return float(reward) if reward.ndim == 0 else reward

    def compute_terminated(self, achieved_goal: np.ndarray, desired_goal: np.ndarray,
                           info: Any = None) -> np.ndarray | bool:
        """Whether :meth:`step` would end the episode as a success, for goal pairs (batched like the reward)."""
        done = self.goal_reached(achieved_goal, desired_goal)
        return bool(done) if done.ndim == 0 else done

    def compute_truncated(self, achieved_goal: np.ndarray, desired_goal: np.ndarray,
                          info: Any = None) -> np.ndarray | bool:
        """Always false: truncation depends on the step count (``max_steps``/``TimeLimit``), never on goals."""
        shape = np.broadcast_shapes(np.shape(achieved_goal), np.shape(desired_goal))[:-1]
        return False if not shape else np.zeros(shape, dtype=bool)

    def render(self) -> np.ndarray | None:
        """A top-down RGB frame ``(H, W, 3) uint8`` of the whole maze (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; pass render_mode='rgb_array'")
            return None
        from hide.agents.render import make_renderer, render_top_down

        if self._renderer is None or self._renderer_model is not self.model:
            self._close_renderer()
            self._renderer = make_renderer(self.model, *self.render_size)
            self._renderer_model = self.model
        return render_top_down(self._renderer, self.data)

    def close(self) -> None:
        self._close_renderer()
        super().close()

    def _close_renderer(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
            self._renderer_model = None

    # --- helpers for planners, tests and training resets ---------------------------------------
    def _obs(self) -> dict[str, np.ndarray]:
        return {"observation": self._observe(), "achieved_goal": self._qpos[0:2].copy(),
                "desired_goal": self._goal.copy()}

    def _info(self, xy: np.ndarray) -> dict[str, Any]:
        info: dict[str, Any] = {"is_success": bool(self.goal_reached(xy, self._goal))}
        if self._extra is not None:
            info.update(self._extra())
        return info

    @property
    def xy(self) -> np.ndarray:
        """The body's world xy (a copy)."""
        return self._qpos[0:2].copy()

    @property
    def goal(self) -> np.ndarray:
        """The end goal's world xy (a copy)."""
        return self._goal.copy()

    def set_goal(self, xy: Sequence[float] | np.ndarray) -> None:
        """Move the end goal to world ``xy`` (also moves the rendered goal marker)."""
        self._goal = np.array(as_xy(xy, "goal"), dtype=np.float64)
        self.model.site_pos[self._compiled.goal_site, 0:2] = self._goal

    def teleport(self, xy: Sequence[float] | np.ndarray, *, zero_velocity: bool = True) -> dict[str, np.ndarray]:
        """Put the body at world ``xy`` (other joints unchanged), optionally at rest; return the new obs.

        No collision check: teleporting into a wall lets MuJoCo push the body out on the next step.
        """
        x, y = as_xy(xy, "teleport xy")
        self._qpos[0] = x
        self._qpos[1] = y
        if zero_velocity:
            self.data.qvel[:] = 0.0
        mujoco.mj_forward(self.model, self.data)
        return self._obs()

    def occupancy(self, pixels_per_cell: int = 4) -> np.ndarray:
        """The current layout as the planner's float32 image (1 free, 0 wall, row 0 north)."""
        return occupancy(self.layout, pixels_per_cell)

    def grid_frame(self, pixels_per_cell: int = 4) -> GridFrame:
        """World ↔ pixel conversion for :meth:`occupancy` at ``pixels_per_cell``."""
        return GridFrame.for_layout(self.layout, self.cell_size, pixels_per_cell)


def episode_layout(options: dict[str, Any], layouts: Sequence[Layout], rng: np.random.Generator) -> Layout:
    """The layout ``options["layout"]`` names for this episode, else one of ``layouts`` drawn uniformly."""
    layout = options.get("layout")
    if layout is None:
        return layouts[0] if len(layouts) == 1 else layouts[int(rng.integers(len(layouts)))]
    if not isinstance(layout, Layout):
        raise TypeError(f"options['layout'] must be a hide.agents.maze.Layout, got {type(layout).__name__}")
    return layout


def as_xy(value: Any, what: str) -> tuple[float, float]:
    """Two finite numbers (x, y) in metres, or ValueError naming ``what`` and the value."""
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} must be two finite numbers (x, y) in metres, got {value!r}")
    return float(arr[0]), float(arr[1])


# --- registered factories (entry points in agents/__init__.py) --------------------------------

ARENA_ROWS = 10
"""The open arena: a 10×10-cell room (8×8 free cells inside a wall border), no interior walls."""


def arena_layout(size: int = ARENA_ROWS) -> Layout:
    """A walled ``size × size`` room with no interior walls (S and G in opposite corners)."""
    if size < 3:
        raise ValueError(f"arena size must be >= 3 cells (border included), got {size}")
    inner = size - 2
    rows = ["#" * size]
    for i in range(inner):
        cells = ["."] * inner
        if i == inner - 1:
            cells[0] = "S"
        if i == 0:
            cells[-1] = "G"
        rows.append("#" + "".join(cells) + "#")
    rows.append("#" * size)
    return validate(Layout(tuple(rows), f"arena{size}"))


def make_maze_env(body: str, suite: str, variant: str = "training", **kwargs: Any) -> MazeEnv:
    """The paper's maze ``suite`` ("simple"/"complex") in ``variant`` for ``body`` (gymnasium factory).

    Without ``max_steps`` the env sets no limit of its own: the registration's ``TimeLimit``
    (``max_episode_steps``, :data:`agents.EPISODE_STEPS` unless ``gymnasium.make`` is given another) truncates.
    """
    from hide.agents.layouts import get_layout  # lazy: only when an env is actually made

    kwargs.setdefault("max_steps", None)
    return MazeEnv(body=body, layouts=get_layout(suite, variant), **kwargs)


def make_arena_env(body: str, size: int = ARENA_ROWS, **kwargs: Any) -> MazeEnv:
    """Open arena with random start and goal each episode (controller pre-training); episode length as
    :func:`make_maze_env`."""
    kwargs.setdefault("random_start_goal", True)
    kwargs.setdefault("max_steps", None)
    return MazeEnv(body=body, layouts=arena_layout(size), **kwargs)

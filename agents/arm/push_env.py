"""``ArmPushEnv``: a robosuite Panda arm pushes a cube to a goal around box obstacles on a table.

robosuite 1.5 has no push task, so :class:`PushTask` builds one from its public classes: a
``TableArena``, a Panda with its default gripper held closed (a pusher, never a grasper), a 5 cm
``BoxObject`` cube with a free joint, and a pool of fixed ``BoxObject`` obstacles. The arm is driven by
robosuite's ``OSC_POSITION`` controller: an action is an end-effector position *delta* in
``[−1, 1]³`` scaled to ±5 cm per step (robosuite's default ``output_max``), so "move the cube by a
relative displacement" is a natural thing to learn. Obstacles come from a layout in the ``.maze``
format on the 9 × 9-cell table grid (:mod:`hide.agents.arm.table`).

Observations follow :mod:`hide.agents.maze_env` (the paper's strictly separated state spaces):

* ``"observation"`` — proprioception of the arm and the cube *relative to the end effector* (see
  :data:`ARM_OBSERVATION`); never the cube's world xy;
* ``"achieved_goal"`` — the cube's xy in the table frame (origin at the grid centre, metres);
* ``"desired_goal"`` — the goal xy in the table frame.

Reward is sparse (0 at the goal, −1 otherwise); ``info["is_success"]`` is ``|goal − cube xy|∞ ≤
success_threshold`` (2.5 cm by default: the cube's centre inside a goal cell centred on the goal).
An episode terminates on success or when the cube falls off the table, and is truncated after
``max_steps``. Failure signals in ``info`` (every step): ``cube_off_table``, ``cube_off_grid`` (the
cube's centre outside the 9 × 9 grid), ``cube_tilted`` (no cube face flat on the table),
``arm_hits_obstacle`` (a robot geom touches an obstacle), ``ee_stuck`` (the end effector was
commanded to move for :data:`STUCK_STEPS` steps in a row and barely moved).

Speed: obstacles are a pool of fixed bodies that a reset *moves* (``model.body_pos``) instead of
recompiling the model; robosuite's own observables, rewards, cameras and renderers are off
(``hard_reset=False``, ``use_camera_obs=False``, ``has_offscreen_renderer=False``), and the physics
runs at ``substeps`` MuJoCo steps per action (robosuite's default is a 2 ms timestep, i.e. 25
substeps at 20 Hz, and its Python OSC controller runs every substep: that is where the time goes).
``bench/bench_arm.py`` measures the settings side by side.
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

from hide.agents.arm.table import (  # noqa: E402
    CELL_SIZE,
    GRID_CELLS,
    OBSTACLE_HALF_SIZE,
    check_table_layout,
    empty_table_layout,
    obstacle_centers,
)
from hide.agents.bodies.base import BodySpec  # noqa: E402
from hide.agents.grid import GridFrame, occupancy  # noqa: E402
from hide.agents.maze import Layout  # noqa: E402
from hide.agents.maze_env import as_xy, episode_layout  # noqa: E402

TABLE_HEIGHT = 0.8
"""World z of the table top (robosuite's usual table offset); the table frame's z = 0 is here."""

TABLE_SIZE = (0.7, 0.7, 0.05)
"""Full table size: the 0.45 m grid plus a 12.5 cm free margin on every side. robosuite puts the
Panda base 0.16 m behind the table's back edge, i.e. 0.51 m from the grid centre, so the whole grid
(and a pushing position behind any cell) is inside the arm's reach."""

CUBE_HALF_SIZE = 0.025
"""The cube is 5 cm on a side (reference: 0.05 m), robosuite's default density (125 g)."""

SUCCESS_THRESHOLD = 0.025
"""Default end-goal test ``|goal − cube xy|∞ ≤ 2.5 cm`` (half a cell; the reference used 3.5 cm)."""

GOAL_JITTER = 0.4
"""Random goals lie within ±0.4 cells of a free cell's centre (as :mod:`hide.agents.maze_env`)."""

RANDOM_MARGIN = 2
"""``random_start_goal`` draws cells at least this many cells from the grid edge (reference: rows and
columns 2..6 of the 9 × 9 grid), so the arm can get behind the cube from every side."""

STUCK_STEPS = 10
"""``ee_stuck``: this many consecutive steps with a commanded move (``|a|∞ ≥ 0.5``) but less than
``STUCK_MOVE`` of end-effector motion per step."""
STUCK_MOVE = 0.002

TILT_COS = float(np.cos(np.deg2rad(20.0)))
"""``cube_tilted``: no cube axis within 20° of vertical (a cube rolled onto another face is fine)."""

OSC_DELTA = 0.05
"""Metres of end-effector target displacement per unit action (robosuite's OSC ``output_max``)."""

ROBOSUITE_DEFAULT_TIMESTEP = 0.002

ARM_OBSERVATION: tuple[tuple[str, int], ...] = (
    ("joint_pos_cos", 7),   # arm joint angles as cos/sin (robosuite's convention)
    ("joint_pos_sin", 7),
    ("joint_vel", 7),       # rad/s
    ("gripper_qpos", 2),    # finger joints (held closed; they move if something pushes them)
    ("eef_height", 1),      # end-effector site z above the table top (m); no world xy
    ("eef_vel", 3),         # end-effector linear velocity, world frame (m/s)
    ("cube_rel_pos", 3),    # cube centre − end effector, world frame (m)
    ("cube_quat", 4),       # cube orientation (w, x, y, z), sign chosen with w ≥ 0
    ("cube_lin_vel", 3),    # world frame (m/s)
    ("cube_ang_vel", 3),    # body frame (rad/s), MuJoCo's free-joint convention
)
"""The arm's proprioceptive observation (40 values), in order."""


def _field_slices(layout: tuple[tuple[str, int], ...]) -> dict[str, slice]:
    out, start = {}, 0
    for name, size in layout:
        out[name] = slice(start, start + size)
        start += size
    return out


ARM_OBSERVATION_SLICES: dict[str, slice] = _field_slices(ARM_OBSERVATION)
"""Where each :data:`ARM_OBSERVATION` field sits in the observation vector."""


def _import_robosuite() -> Any:
    """robosuite, imported lazily (slow, noisy) with its INFO chatter silenced; without the ``arm`` extra, a
    :class:`~hide.extras.MissingExtraError` that says ``pip install 'hide[arm]'``."""
    import logging

    from hide.extras import require

    robosuite = require("robosuite")
    logging.getLogger("robosuite_logs").setLevel(logging.WARNING)
    return robosuite


def osc_position_config() -> dict[str, Any]:
    """robosuite 1.5's Panda composite controller with the arm part switched to ``OSC_POSITION``.

    Position-only OSC still servoes orientation: each action's orientation goal is the current one
    (robosuite's ``goal_update_mode="achieved"``), so the gripper stays pointing down as reset and
    only drifts if contacts twist it; position goals are likewise relative to the achieved position,
    so a blocked arm does not wind up a distant target.
    """
    _import_robosuite()
    from robosuite.controllers import load_composite_controller_config, load_part_controller_config

    config = load_composite_controller_config(robot="Panda")
    arm = load_part_controller_config(default_controller="OSC_POSITION")
    arm["gripper"] = config["body_parts"]["right"].get("gripper", {"type": "GRIP"})
    config["body_parts"]["right"] = arm
    return config


def make_push_task(n_obstacles: int, control_freq: float = 20.0, substeps: int = 10,
                   hard_reset: bool = False, observables: bool = False, seed: int | None = None,
                   controller_config: dict[str, Any] | None = None) -> Any:
    """Build the robosuite :class:`PushTask` (the class is defined lazily, it subclasses robosuite's)."""
    cls = _push_task_class()
    return cls(n_obstacles=n_obstacles, control_freq=control_freq, substeps=substeps, hard_reset=hard_reset,
               observables=observables, seed=seed, controller_config=controller_config)


_PUSH_TASK_CLASS: Any = None


def _push_task_class() -> Any:
    """``PushTask(ManipulationEnv)``, created on first use so that importing this module stays cheap."""
    global _PUSH_TASK_CLASS
    if _PUSH_TASK_CLASS is not None:
        return _PUSH_TASK_CLASS
    _import_robosuite()
    from robosuite.environments.manipulation.manipulation_env import ManipulationEnv
    from robosuite.models.arenas import TableArena
    from robosuite.models.objects import BoxObject
    from robosuite.models.tasks import ManipulationTask
    from robosuite.utils.mjcf_utils import find_elements, new_element, new_site

    class PushTask(ManipulationEnv):
        """A Panda, a table, a cube and ``n_obstacles`` fixed boxes (robosuite environment).

        The robosuite side only builds and steps the physics; the gymnasium side
        (:class:`ArmPushEnv`) places the cube and the obstacles, reads observations and decides
        success. ``substeps`` MuJoCo steps of ``1 / (control_freq · substeps)`` s run per action
        (robosuite itself takes the timestep from a global macro; here it is per task).
        ``observables=False`` drops robosuite's observable machinery (it is read every substep);
        ``True`` keeps the robot's standard proprioceptive observables, for benchmarks.
        """

        def __init__(self, n_obstacles: int, control_freq: float, substeps: int, hard_reset: bool,
                     observables: bool, seed: int | None, controller_config: dict[str, Any] | None) -> None:
            if n_obstacles < 0:
                raise ValueError(f"n_obstacles must be >= 0, got {n_obstacles}")
            if not control_freq > 0:
                raise ValueError(f"control_freq must be > 0 Hz, got {control_freq}")
            if int(substeps) != substeps or substeps < 1:
                raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
            self.n_obstacles = int(n_obstacles)
            self.substeps = int(substeps)
            self.sim_timestep = 1.0 / (control_freq * substeps)
            self.keep_observables = bool(observables)
            self.table_full_size = TABLE_SIZE
            self.table_offset = np.array((0.0, 0.0, TABLE_HEIGHT))
            super().__init__(
                robots="Panda", controller_configs=controller_config or osc_position_config(),
                gripper_types="default", initialization_noise="default", use_camera_obs=False,
                has_renderer=False, has_offscreen_renderer=False, render_camera=None,
                control_freq=control_freq, lite_physics=True, horizon=10**9, ignore_done=True,
                hard_reset=hard_reset, seed=seed)

        # --- model ----------------------------------------------------------------------------
        def _load_model(self) -> None:
            super()._load_model()
            robot = self.robots[0].robot_model
            robot.set_base_xpos(robot.base_xpos_offset["table"](self.table_full_size[0]))
            arena = TableArena(table_full_size=self.table_full_size, table_friction=(1.0, 5e-3, 1e-4),
                               table_offset=self.table_offset, has_legs=False)
            arena.set_origin([0, 0, 0])
            half = 0.5 * GRID_CELLS * CELL_SIZE
            # A top-down orthographic camera over the grid (hide.agents.render's "top" convention: +x
            # right, +y up) and a visual-only goal marker moved by the gym env.
            arena.worldbody.append(new_element(
                "camera", name="top", mode="fixed", pos=f"0 0 {TABLE_HEIGHT + 1.5}", xyaxes="1 0 0 0 1 0",
                projection="orthographic", fovy=f"{2 * half * 1.15:.6g}"))
            arena.worldbody.append(new_site(
                name="goal", rgba=(0.9, 0.15, 0.15, 0.5), pos=(0, 0, TABLE_HEIGHT + 0.001),
                size=(SUCCESS_THRESHOLD, SUCCESS_THRESHOLD, 0.001), type="box", group=1))
            self.cube = BoxObject(name="cube", size=[CUBE_HALF_SIZE] * 3, rgba=[0.95, 0.55, 0.1, 1],
                                  friction=[1.0, 5e-3, 1e-4])
            # joints=None: a fixed body welded to the world; a reset moves it via model.body_pos.
            self.obstacles = [BoxObject(name=f"obstacle{k}", size=list(OBSTACLE_HALF_SIZE), joints=None,
                                        rgba=[0.15, 0.16, 0.2, 1]) for k in range(self.n_obstacles)]
            self.model = ManipulationTask(mujoco_arena=arena,
                                          mujoco_robots=[r.robot_model for r in self.robots],
                                          mujoco_objects=[self.cube, *self.obstacles])
            option = find_elements(root=self.model.root, tags="option", attribs=None, return_first=True)
            option.set("timestep", repr(self.sim_timestep))

        def initialize_time(self, control_freq: float) -> None:
            super().initialize_time(control_freq)
            self.model_timestep = self.sim_timestep
            # robosuite runs int(control_timestep / model_timestep) substeps; a hair above the exact
            # product keeps float rounding (e.g. 9.999999) from dropping one.
            self.control_timestep = self.substeps * self.sim_timestep * (1.0 + 1e-9)

        def _setup_references(self) -> None:
            super()._setup_references()
            m = self.sim.model
            self.cube_body_id = m.body_name2id(self.cube.root_body)
            self.obstacle_body_ids = np.array([m.body_name2id(o.root_body) for o in self.obstacles],
                                              dtype=np.int64)

        def _setup_observables(self) -> OrderedDict:
            return super()._setup_observables() if self.keep_observables else OrderedDict()

        def reward(self, action: Any = None) -> float:
            return 0.0  # the gymnasium env decides reward and success

        def _check_success(self) -> bool:
            return False

    _PUSH_TASK_CLASS = PushTask
    return PushTask


class ArmPushEnv(gym.Env):
    """The Panda push task as a goal-conditioned gymnasium env; see the module docstring.

    Args:
        layouts: one table layout or several (one drawn uniformly per episode unless ``reset`` names
            one); ``None`` is the empty 9 × 9 table.
        max_steps: actions per episode before ``truncated`` (reference: 500).
        render_mode: ``None`` or ``"rgb_array"`` (top-down frames of the grid).
        control_freq: actions per simulated second (20 Hz: 0.05 s per action).
        substeps: MuJoCo steps per action (10 → a 5 ms timestep; robosuite's default is 2 ms, i.e. 25
            at 20 Hz).
        seed: seeds the first ``reset`` (as ``reset(seed=...)`` would).
        random_start_goal: draw the cube's start at the centre of a free cell at least
            :data:`RANDOM_MARGIN` cells from the edge and the goal in another such cell, within ±0.4
            cells of its centre; with ``layouts=None`` this is the empty-table task for controller
            training.
        success_threshold: metres, the L∞ goal test.
        max_obstacles: size of the obstacle pool (default: the most ``'#'`` cells among ``layouts``);
            a later layout with more obstacles rebuilds the task with a larger pool (slow, once).
        hard_reset: robosuite's ``hard_reset`` (rebuild the model every reset; for benchmarks only).
        robosuite_observables: keep robosuite's per-substep observables (for benchmarks only).
        render_size: ``(height, width)`` of rendered frames.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, layouts: Layout | Sequence[Layout] | None = None, max_steps: int = 500,
                 render_mode: str | None = None, control_freq: float = 20.0, substeps: int = 10,
                 seed: int | None = None, random_start_goal: bool = False,
                 success_threshold: float = SUCCESS_THRESHOLD, max_obstacles: int | None = None,
                 hard_reset: bool = False, robosuite_observables: bool = False,
                 render_size: tuple[int, int] = (480, 480)) -> None:
        if layouts is None:
            layouts = [empty_table_layout()]
        layouts = [layouts] if isinstance(layouts, Layout) else list(layouts)
        if not layouts or not all(isinstance(lay, Layout) for lay in layouts):
            raise ValueError(f"layouts must be a Layout or a non-empty sequence of Layouts, got {layouts!r}")
        if max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unsupported render_mode {render_mode!r} (expected None or 'rgb_array')")
        if not success_threshold > 0:
            raise ValueError(f"success_threshold must be > 0 metres, got {success_threshold}")
        self.layouts = [check_table_layout(lay) for lay in layouts]
        self.cell_size = CELL_SIZE
        self.max_steps = int(max_steps)
        self.render_mode = render_mode
        self.render_size = render_size
        self.random_start_goal = bool(random_start_goal)
        self.success_threshold = float(success_threshold)
        self._hard_reset = bool(hard_reset)
        self._robosuite_observables = bool(robosuite_observables)
        self._control_freq = float(control_freq)
        self._substeps = int(substeps)
        needed = max(len(lay.find("#")) for lay in self.layouts)
        self._pool = needed if max_obstacles is None else int(max_obstacles)
        if self._pool < needed:
            raise ValueError(f"max_obstacles={max_obstacles} is fewer than the {needed} obstacles of the "
                             "given layouts")
        self.control_period = 1.0 / self._control_freq
        self.metadata = {**self.metadata, "render_fps": round(self._control_freq)}

        xy_space = spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float64)
        obs_dim = sum(size for _, size in ARM_OBSERVATION)
        self.observation_space = spaces.Dict({
            "observation": spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float64),
            "achieved_goal": xy_space,
            "desired_goal": xy_space,
        })
        self.action_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self._renderer: Any = None
        self._goal = np.zeros(2)
        self._steps = 0
        self._build()
        self.layout = self.layouts[0]
        self._place_obstacles(self.layout)
        self._pending_seed = seed

    # --- robosuite task and fast views ---------------------------------------------------------
    def _build(self) -> None:
        """(Re)create the robosuite task with the current pool size and bind the per-step views."""
        self._close_renderer()
        self.task = make_push_task(self._pool, self._control_freq, self._substeps, hard_reset=self._hard_reset,
                                   observables=self._robosuite_observables)
        self._bind()
        spec_integrator = mujoco.mjtIntegrator(self.model.opt.integrator).name.removeprefix("mjINT_")
        self.body_spec = BodySpec(name="arm", observation=ARM_OBSERVATION, action_dim=3, action_low=-1.0,
                                  action_high=1.0, control_period=self.control_period,
                                  timestep=float(self.model.opt.timestep), frame_skip=self._substeps,
                                  integrator=spec_integrator)

    def _bind(self) -> None:
        """Index arrays and numpy views into the current MuJoCo model/data (hard resets replace them)."""
        task = self.task
        self.sim = task.sim
        self.model: mujoco.MjModel = task.sim.model._model
        self.data: mujoco.MjData = task.sim.data._data
        robot = task.robots[0]
        m = self.model
        self._arm_qpos = np.asarray(robot._ref_joint_pos_indexes)
        self._arm_qvel = np.asarray(robot._ref_joint_vel_indexes)
        self._grip_qpos = np.asarray(robot._ref_gripper_joint_pos_indexes["right"])
        self._eef_site = int(robot.eef_site_id["right"])
        cube_joint = m.joint(task.cube.joints[0])
        self._cube_qadr = int(cube_joint.qposadr[0])
        self._cube_vadr = int(cube_joint.dofadr[0])
        self._cube_body = int(task.cube_body_id)
        self._obstacle_bodies = task.obstacle_body_ids
        self._obstacle_geoms = np.flatnonzero(np.isin(m.geom_bodyid, self._obstacle_bodies))
        robot_bodies = [m.body(name).id for name in robot.robot_model.bodies + robot.gripper["right"].bodies]
        self._robot_geom_mask = np.zeros(m.ngeom, dtype=bool)
        self._robot_geom_mask[np.isin(m.geom_bodyid, robot_bodies)] = True
        self._obstacle_geom_mask = np.zeros(m.ngeom, dtype=bool)
        self._obstacle_geom_mask[self._obstacle_geoms] = True
        self._goal_site = m.site("goal").id
        m.site_size[self._goal_site, 0:2] = self.success_threshold  # the marker is the success box
        self._vel6 = np.zeros(6)
        # Neutral action for the gripper channel: +1 keeps it closed (a rigid pusher).
        self._rs_action = np.zeros(task.action_dim)
        self._rs_action[3:] = 1.0
        self._parked = self._park_positions(len(self._obstacle_bodies))

    @staticmethod
    def _park_positions(n: int) -> np.ndarray:
        """Where unused obstacles wait: 1 m under the floor, spread out (world-fixed bodies never
        collide with each other or with the floor, so they cost only broad-phase bookkeeping)."""
        pos = np.zeros((n, 3))
        pos[:, 0] = 2.0 + 0.1 * np.arange(n)
        pos[:, 2] = -1.0
        return pos

    def _place_obstacles(self, layout: Layout) -> None:
        centers = obstacle_centers(layout)
        if len(centers) > len(self._obstacle_bodies):
            # More obstacles than the pool holds: rebuild once with a larger pool (rounded up).
            self._pool = int(np.ceil(len(centers) / 8) * 8)
            self._build()
        pos = self._parked.copy()
        pos[: len(centers), 0:2] = centers
        pos[: len(centers), 2] = TABLE_HEIGHT + OBSTACLE_HALF_SIZE[2]
        self.model.body_pos[self._obstacle_bodies] = pos
        self.layout = layout

    # --- gymnasium API ---------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start an episode.

        ``options`` (all optional): ``"layout"`` — a table :class:`Layout` for this episode;
        ``"start"`` / ``"goal"`` — table-frame xy overriding the layout's (or the random) cube start
        and goal.
        """
        if seed is None and self._pending_seed is not None:
            seed = self._pending_seed
        self._pending_seed = None
        super().reset(seed=seed)
        options = options or {}
        rng = self.np_random
        layout = episode_layout(options, self.layouts, rng)
        if layout not in self.layouts:
            layout = check_table_layout(layout)

        # robosuite's reset draws the arm's joint noise from task.rng: share the episode generator.
        self.task.rng = rng
        self.task.reset()
        if self._hard_reset:
            self._close_renderer()  # a hard reset compiled a fresh model: rebind everything
            self._bind()
        self._place_obstacles(layout)

        s = self.cell_size
        if self.random_start_goal:
            start, goal = self._random_start_goal(layout, rng)
        else:
            start = layout.cell_center(*layout.start, s)
            goal = layout.cell_center(*layout.goal, s)
        if "start" in options:
            start = as_xy(options["start"], "options['start']")
        if "goal" in options:
            goal = as_xy(options["goal"], "options['goal']")

        q = self.data.qpos
        a = self._cube_qadr
        q[a:a + 3] = (start[0], start[1], TABLE_HEIGHT + CUBE_HALF_SIZE)
        q[a + 3:a + 7] = (1.0, 0.0, 0.0, 0.0)
        self.data.qvel[self._cube_vadr:self._cube_vadr + 6] = 0.0
        self.set_goal(goal)
        mujoco.mj_forward(self.model, self.data)
        self._steps = 0
        self._stuck = 0
        self._prev_eef = self.data.site_xpos[self._eef_site].copy()
        obs = self._obs()
        return obs, self._info(obs["achieved_goal"], touching=False)

    def _random_start_goal(self, layout: Layout, rng: np.random.Generator) -> tuple[tuple[float, float],
                                                                                     tuple[float, float]]:
        m = RANDOM_MARGIN
        cells = [(i, j) for i, j in layout.free_cells()
                 if m <= i < layout.n_rows - m and m <= j < layout.n_cols - m]
        if len(cells) < 2:
            raise ValueError(f"random_start_goal needs >= 2 free cells at least {m} cells from the edge, "
                             f"layout {layout.name!r} has {len(cells)}")
        i, k = rng.choice(len(cells), size=2, replace=False)
        s = self.cell_size
        start = layout.cell_center(*cells[int(i)], s)
        gx, gy = layout.cell_center(*cells[int(k)], s)
        goal = (gx + rng.uniform(-GOAL_JITTER, GOAL_JITTER) * s, gy + rng.uniform(-GOAL_JITTER, GOAL_JITTER) * s)
        return start, goal

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Move the end-effector target by ``action · 5 cm`` (clipped to [−1, 1]) for one control period."""
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(-1), -1.0, 1.0)
        if a.shape != (3,):
            raise ValueError(f"action must have 3 values (dx, dy, dz in [-1, 1]), got shape {a.shape}")
        self._rs_action[0:3] = a
        self.task.step(self._rs_action)
        self._steps += 1

        eef = self.data.site_xpos[self._eef_site]
        moved = float(np.max(np.abs(eef - self._prev_eef)))
        self._prev_eef = eef.copy()
        self._stuck = self._stuck + 1 if (np.max(np.abs(a)) >= 0.5 and moved < STUCK_MOVE) else 0

        obs = self._obs()
        info = self._info(obs["achieved_goal"], touching=True)
        success = info["is_success"]
        terminated = success or info["cube_off_table"]
        return obs, (0.0 if success else -1.0), terminated, self._steps >= self.max_steps, info

    def render(self) -> np.ndarray | None:
        """A top-down RGB frame ``(H, W, 3) uint8`` of the table grid (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; pass render_mode='rgb_array'")
            return None
        from hide.agents.render import make_renderer

        if self._renderer is None:
            self._renderer = make_renderer(self.model, *self.render_size)
            # robosuite keeps collision meshes in geom group 0 and visual meshes in group 1: show
            # only the visual ones (the goal marker is a group-1 site).
            self._scene_option = mujoco.MjvOption()
            self._scene_option.geomgroup[0] = 0
        r = self._renderer
        r.update_scene(self.data, camera="top", scene_option=self._scene_option)
        r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        return r.render()

    def close(self) -> None:
        self._close_renderer()
        super().close()

    def _close_renderer(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # --- observation and info ----------------------------------------------------------------------
    def _obs(self) -> dict[str, np.ndarray]:
        d = self.data
        q, v = d.qpos, d.qvel
        arm = q[self._arm_qpos]
        eef = d.site_xpos[self._eef_site]
        mujoco.mj_objectVelocity(self.model, d, mujoco.mjtObj.mjOBJ_SITE, self._eef_site, self._vel6, 0)
        a, b = self._cube_qadr, self._cube_vadr
        cube = q[a:a + 3]
        quat = q[a + 3:a + 7]
        if quat[0] < 0:
            quat = -quat
        observation = np.concatenate([
            np.cos(arm), np.sin(arm), v[self._arm_qvel], q[self._grip_qpos],
            (eef[2] - TABLE_HEIGHT,), self._vel6[3:6], cube - eef, quat, v[b:b + 3], v[b + 3:b + 6]])
        return {"observation": observation, "achieved_goal": cube[0:2].copy(), "desired_goal": self._goal.copy()}

    def _info(self, cube_xy: np.ndarray, touching: bool) -> dict[str, Any]:
        x, y = cube_xy.tolist()
        gx, gy = self._goal.tolist()
        thr = self.success_threshold
        cube_z = float(self.data.qpos[self._cube_qadr + 2])
        tx, ty = TABLE_SIZE[0] / 2, TABLE_SIZE[1] / 2
        half_grid = 0.5 * GRID_CELLS * CELL_SIZE
        up = self.data.xmat[self._cube_body].reshape(3, 3)[2]  # world z in cube axes: a face is flat if ±1
        return {
            "is_success": abs(x - gx) <= thr and abs(y - gy) <= thr,
            "cube_off_table": abs(x) > tx or abs(y) > ty or cube_z < TABLE_HEIGHT - CUBE_HALF_SIZE,
            "cube_off_grid": abs(x) > half_grid or abs(y) > half_grid,
            "cube_tilted": bool(np.max(np.abs(up)) < TILT_COS),
            "arm_hits_obstacle": self._arm_touches_obstacle() if touching else False,
            "ee_stuck": self._stuck >= STUCK_STEPS,
        }

    def _arm_touches_obstacle(self) -> bool:
        n = self.data.ncon
        if n == 0 or len(self._obstacle_geoms) == 0:
            return False
        g1 = self.data.contact.geom1[:n]
        g2 = self.data.contact.geom2[:n]
        rm, om = self._robot_geom_mask, self._obstacle_geom_mask
        return bool(np.any((rm[g1] & om[g2]) | (om[g1] & rm[g2])))

    # --- helpers for planners, tests and training resets -----------------------------------------
    @property
    def cube_xy(self) -> np.ndarray:
        """The cube's table-frame xy (a copy)."""
        return self.data.qpos[self._cube_qadr:self._cube_qadr + 2].copy()

    @property
    def eef_pos(self) -> np.ndarray:
        """The end effector's position in the table frame (x, y, height above the table top; a copy)."""
        p = self.data.site_xpos[self._eef_site].copy()
        p[2] -= TABLE_HEIGHT
        return p

    @property
    def goal(self) -> np.ndarray:
        """The end goal's table-frame xy (a copy)."""
        return self._goal.copy()

    def set_goal(self, xy: Sequence[float] | np.ndarray) -> None:
        """Move the end goal to table-frame ``xy`` (also moves the rendered goal marker)."""
        self._goal = np.array(as_xy(xy, "goal"), dtype=np.float64)
        self.model.site_pos[self._goal_site, 0:2] = self._goal

    def obstacle_xy(self) -> np.ndarray:
        """Table-frame ``(n, 2)`` xy of the obstacles on the table now (from the MuJoCo model)."""
        pos = self.model.body_pos[self._obstacle_bodies]
        return pos[pos[:, 2] > 0, 0:2].copy()

    def occupancy(self, pixels_per_cell: int = 1) -> np.ndarray:
        """The current layout as the planner's float32 image (1 free, 0 obstacle, row 0 north)."""
        return occupancy(self.layout, pixels_per_cell)

    def grid_frame(self, pixels_per_cell: int = 1) -> GridFrame:
        """Table-frame ↔ pixel conversion for :meth:`occupancy` at ``pixels_per_cell``."""
        return GridFrame.for_layout(self.layout, self.cell_size, pixels_per_cell)


# --- registered factories (see hide.agents.arm.register_arm_envs) ------------------------------------

def make_arm_table_env(**kwargs: Any) -> ArmPushEnv:
    """The empty table with a random cube start and goal each episode (push-controller training)."""
    kwargs.setdefault("random_start_goal", True)
    return ArmPushEnv(layouts=None, **kwargs)


def make_arm_random_env(suite: str, **kwargs: Any) -> ArmPushEnv:
    """One of the bundled 500-layout evaluation sets (``"simple"`` or ``"complex"``)."""
    from hide.agents.arm.table import load_random_set

    return ArmPushEnv(layouts=load_random_set(suite), **kwargs)

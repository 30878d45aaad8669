"""The reacher environment (``hide/Reacher3D-v0``) and its evaluation loop.

A goal env in Gymnasium-Robotics' conventions: the observation is a dict of ``observation`` (proprioception:
joint angles and velocities, 6), ``achieved_goal`` (the configuration, 3) and ``desired_goal`` (the task's
target configuration, 3). Success: ``|q − q*|∞ ≤ threshold`` (0.1 rad; the elbow and tip are then within
~0.1 m of their targets, reported in ``info``) **without touching** the floor, the pedestal or an obstacle: the
first contact ends the episode as a failure (``info["collision"]``, cause ``collision``), so an arm that
reaches the target by pushing through an obstacle does not count. Reward −1 per step, 0 at success, which
ends the episode.

The planner's view is :attr:`Reacher3DEnv.occupancy` (the joint-space voxel map of the current obstacle set,
:mod:`hide.agents.reacher3d.cspace`) in :attr:`Reacher3DEnv.frame`; the configuration is its position, the target its
goal. The controller is obstacle-blind: keeping the arm off the obstacles is the planner's job.

Tasks: ``reset(options={"task": ReacherTask})``, or from the env's ``tasks`` in turn, or — with neither — a fresh
random task from the reset's seed (:func:`hide.agents.reacher3d.tasks.generate_tasks`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from hide.agents import REACHER_EPISODE_STEPS
from hide.agents.bodies.reacher3 import FRAME_SKIP, GRID_SHAPE, JOINT_HIGH, JOINT_LOW, SPEC, reacher_xml
from hide.agents.reacher3d.cspace import joint_frame, occupancy_grid
from hide.agents.reacher3d.tasks import ReacherTask, generate_tasks
from hide.agents.voxels import VoxelFrame

SUCCESS_THRESHOLD = 0.1
"""rad, ∞-norm over the three joints."""
EPISODE_STEPS = REACHER_EPISODE_STEPS
"""Primitive steps per episode (6 s at 0.02 s per step)."""


class Reacher3DEnv(gym.Env):
    """The 3-DoF reacher among obstacles (see the module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(round(1 / SPEC.control_period))}

    def __init__(self, tasks: Sequence[ReacherTask] | None = None, max_steps: int | None = EPISODE_STEPS,
                 threshold: float = SUCCESS_THRESHOLD, render_mode: str | None = None,
                 render_size: tuple[int, int] = (480, 360)) -> None:
        import mujoco

        self._mj = mujoco
        self.tasks = list(tasks or [])
        self.max_steps = max_steps
        self.threshold = float(threshold)
        self.render_mode = render_mode
        self.render_size = render_size
        self.frame: VoxelFrame = joint_frame(GRID_SHAPE)
        self.cell_size = float(min(self.frame.cell_sizes))
        """The smallest voxel side (rad): what ``hide.hierarchy.run_episode`` measures 'stuck' against."""
        self.observation_space = gym.spaces.Dict({
            "observation": gym.spaces.Box(-np.inf, np.inf, (SPEC.obs_dim,), np.float32),
            "achieved_goal": gym.spaces.Box(np.array(JOINT_LOW, np.float32), np.array(JOINT_HIGH, np.float32)),
            "desired_goal": gym.spaces.Box(np.array(JOINT_LOW, np.float32), np.array(JOINT_HIGH, np.float32)),
        })
        self.action_space = gym.spaces.Box(-1.0, 1.0, (SPEC.action_dim,), np.float32)
        self._models: dict[tuple[Any, ...], Any] = {}
        self.model: Any = None
        self.data: Any = None
        self.task: ReacherTask | None = None
        self._renderer: Any = None
        self._steps = 0
        self._next_task = 0

    # ---- the planner's view -------------------------------------------------------------------------
    @property
    def occupancy(self) -> np.ndarray:
        """(D, H, W) float32 joint-space map of the current task's obstacles (1 free, 0 occupied; read-only)."""
        if self.task is None:
            raise RuntimeError("reset() the env first")
        return occupancy_grid(self.task.obstacles, self.frame.shape)

    def planning_grid(self) -> tuple[np.ndarray, VoxelFrame]:
        """``(occupancy, frame)``: what a hierarchical agent plans on in this episode
        (:meth:`hide.hierarchy.HierarchicalAgent.reset_grid`)."""
        return self.occupancy, self.frame

    # ---- gymnasium API ------------------------------------------------------------------------------
    def _load(self, task: ReacherTask) -> None:
        key = task.obstacles
        if key not in self._models:
            if len(self._models) >= 64:
                self._models.clear()
            self._models[key] = self._mj.MjModel.from_xml_string(reacher_xml(task.obstacles))
        model = self._models[key]
        if model is not self.model:
            self.model, self.data = model, self._mj.MjData(model)
            if self._renderer is not None:
                self._renderer.close()
                self._renderer = None
        self.task = task

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        task = (options or {}).get("task")
        if task is None and self.tasks:
            task = self.tasks[self._next_task % len(self.tasks)]
            self._next_task += 1
        if task is None:
            task = generate_tasks(1, int(self.np_random.integers(2**31)))[0]
        self._load(task)
        mj, m, d = self._mj, self.model, self.data
        mj.mj_resetData(m, d)
        d.qpos[:] = task.start
        d.mocap_pos[0], d.mocap_pos[1] = task.elbow_target, task.tip_target
        mj.mj_forward(m, d)
        self._steps = 0
        return self._obs(), self._info()

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        if self.task is None:
            raise RuntimeError("reset() the env first")
        a = np.asarray(action, dtype=np.float64).reshape(SPEC.action_dim)
        if not np.isfinite(a).all():
            raise ValueError(f"action must be {SPEC.action_dim} finite numbers, got {a.tolist()}")
        self.data.ctrl[:] = np.clip(a, -1.0, 1.0)
        for _ in range(FRAME_SKIP):
            self._mj.mj_step(self.model, self.data)
        self._steps += 1
        obs, info = self._obs(), self._info()
        success = info["is_success"]
        terminated = success or info["collision"]
        truncated = self.max_steps is not None and self._steps >= self.max_steps and not terminated
        reward = float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"], info))
        return obs, reward, terminated, truncated, info

    def _obs(self) -> dict[str, np.ndarray]:
        d = self.data
        return {"observation": np.concatenate([d.qpos, d.qvel]).astype(np.float32),
                "achieved_goal": d.qpos.astype(np.float64).copy(),
                "desired_goal": np.asarray(self.task.target, dtype=np.float64)}

    def _info(self) -> dict[str, Any]:
        d = self.data
        elbow, tip = d.site("elbow").xpos, d.site("tip").xpos
        gap = float(np.max(np.abs(d.qpos - np.asarray(self.task.target))))
        collision = d.ncon > 0  # arm ↔ world are the only pairs MuJoCo tests (hide.agents.bodies.reacher3)
        return {"is_success": gap <= self.threshold and not collision, "joint_distance": gap, "collision": collision,
                "elbow_distance": float(np.linalg.norm(elbow - self.task.elbow_target)),
                "tip_distance": float(np.linalg.norm(tip - self.task.tip_target))}

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any = None) -> np.ndarray:
        """−1 unless ``|achieved − desired|∞ ≤ threshold`` (vectorised, as goal envs do)."""
        gap = np.max(np.abs(np.asarray(achieved_goal) - np.asarray(desired_goal)), axis=-1)
        return -(gap > self.threshold).astype(np.float64)

    def compute_terminated(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any = None) -> np.ndarray:
        return self.compute_reward(achieved_goal, desired_goal, info) == 0

    def compute_truncated(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any = None) -> np.ndarray:
        return np.zeros(np.shape(achieved_goal)[:-1], dtype=bool)

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array" or self.model is None:
            return None
        if self._renderer is None:
            from hide.agents.render import make_renderer

            w, h = self.render_size
            self._renderer = make_renderer(self.model, height=h, width=w)
        cam = self._mj.MjvCamera()
        cam.lookat[:] = (0.0, 0.0, 0.5)
        cam.distance, cam.azimuth, cam.elevation = 3.2, 135.0, -25.0
        self._renderer.update_scene(self.data, camera=cam)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def make_reacher_env(**kwargs: Any) -> Reacher3DEnv:
    """The registered factory of ``hide/Reacher3D-v0``."""
    return Reacher3DEnv(**kwargs)

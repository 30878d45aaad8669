"""Many copies of one body in the open arena, stepped together on a pool of threads: the collector of the
on-policy locomotion trainer (:mod:`hide.training.ppo`) and of ``bench/bench_training.py``.

:class:`~hide.agents.maze_env.MazeEnv` steps one body per Python call. Here ``n_envs`` bodies share one compiled
model (one ``MjData`` each) and :meth:`VecArena.step` takes a batch of actions: the envs are split into
``threads`` fixed slices, and each slice is stepped by one worker thread with ``mujoco.mj_step(model, data,
nstep=frame_skip)`` — MuJoCo releases the GIL for the whole call, so the physics of two slices runs on two cores
while the Python around it stays small.

The physics of every env is exactly :class:`MazeEnv`'s (the same model XML, the same ``mj_step`` calls, reset from
``mj_resetData`` with the body's own reset noise), and each env's trajectory depends only on its own state and
actions: the same seed gives the same trajectories for any number of threads (``tests/test_vec_arena.py``).

:meth:`VecArena.get_state` / :meth:`VecArena.set_state` read and write every env's full physics state and warm
start (``mjSTATE_INTEGRATION``) as one float64 array: a few kB that a checkpoint stores so that a resumed run goes
on from the very same states.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Any

import mujoco
import numpy as np

from hide.agents.bodies import get_body
from hide.agents.bodies.base import Body
from hide.agents.maze import Layout

STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION
"""What :meth:`VecArena.get_state` saves: everything ``mj_step`` reads (time, qpos, qvel, act, warm start,
controls, applied forces)."""


class VecArena:
    """``n_envs`` copies of ``body`` in ``layout`` (default: the open arena), stepped in batch.

    Args:
        body: a body name (``"humanoid"``, ``"ant"``, ...) or a :class:`~hide.agents.bodies.base.Body`.
        n_envs: how many copies.
        threads: worker threads stepping them (1: the calling thread, no pool).
        layout: the room (default :func:`~hide.agents.maze_env.arena_layout`); starts are free-cell centres.
        cell_size: metres per maze cell (the arena's 4 m).
    """

    def __init__(self, body: str | Body, n_envs: int, threads: int = 1, layout: Layout | None = None,
                 cell_size: float = 4.0) -> None:
        from hide.agents.maze_env import arena_layout

        if isinstance(n_envs, bool) or not isinstance(n_envs, int) or n_envs < 1:
            raise ValueError(f"n_envs must be a whole number >= 1, got {n_envs!r}")
        if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
            raise ValueError(f"threads must be a whole number >= 1, got {threads!r}")
        self.body = get_body(body) if isinstance(body, str) else body
        self.spec = self.body.spec
        self.layout = layout or arena_layout()
        self.cell_size = float(cell_size)
        self.model = mujoco.MjModel.from_xml_string(self.body.model_xml(self.layout, self.cell_size))
        self.datas = [mujoco.MjData(self.model) for _ in range(n_envs)]
        self.bindings = [self.body.bind(self.model, d) for d in self.datas]
        self.n_envs = n_envs
        self.threads = min(threads, n_envs)
        bounds = np.linspace(0, n_envs, self.threads + 1).round().astype(int)
        self._slices = [range(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        self._pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None
        self._actions = np.zeros((n_envs, self.spec.action_dim))
        self._starts = [self.layout.cell_center(*cell, self.cell_size) for cell in self.layout.free_cells()]
        self.state_size = mujoco.mj_stateSize(self.model, STATE_SPEC)

    # --- stepping -------------------------------------------------------------------------------
    def _step_slice(self, envs: range) -> None:
        m, skip, actions = self.model, self.spec.frame_skip, self._actions
        for i in envs:
            d = self.datas[i]
            d.ctrl[:] = actions[i]
            mujoco.mj_step(m, d, nstep=skip)

    def step(self, actions: np.ndarray) -> None:
        """Apply one control period of ``actions`` (``(n_envs, action_dim)``, clamped by the motors'
        ctrlrange) to every env."""
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != self._actions.shape:
            raise ValueError(f"actions have shape {a.shape}, expected {self._actions.shape}")
        self._actions[:] = a
        if self._pool is None:
            self._step_slice(range(self.n_envs))
        else:
            for done in self._pool.map(self._step_slice, self._slices):
                del done

    def reset(self, envs: Any, rng: np.random.Generator, start: tuple[float, float] | None = None) -> None:
        """Put each env in ``envs`` (indices) at ``start`` (world xy) or else a random free cell's centre, with
        the body's reset noise, from MuJoCo's reset state (as :meth:`MazeEnv.reset
        <hide.agents.maze_env.MazeEnv.reset>`)."""
        for i in np.atleast_1d(envs).tolist():
            d = self.datas[i]
            mujoco.mj_resetData(self.model, d)
            x, y = start if start is not None else self._starts[int(rng.integers(len(self._starts)))]
            self.body.reset(self.model, d, rng, (float(x), float(y)))
            mujoco.mj_forward(self.model, d)

    # --- reading --------------------------------------------------------------------------------
    def observe(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(proprioception (n, obs_dim) float32, world xy (n, 2) float64, fallen (n,) bool)``."""
        proprio = np.stack([b.observe() for b in self.bindings]).astype(np.float32)
        xy = np.stack([b.qpos[0:2] for b in self.bindings]).astype(np.float64)
        fallen = np.array([bool(b.extra_info().get("flipped", False)) for b in self.bindings])
        return proprio, xy, fallen

    def get_state(self) -> np.ndarray:
        """Every env's integration state, ``(n_envs, state_size)`` float64."""
        out = np.empty((self.n_envs, self.state_size))
        for i, d in enumerate(self.datas):
            mujoco.mj_getState(self.model, d, out[i], STATE_SPEC)
        return out

    def set_state(self, state: np.ndarray) -> None:
        """Restore what :meth:`get_state` returned (then recompute the derived quantities)."""
        s = np.asarray(state, dtype=np.float64)
        if s.shape != (self.n_envs, self.state_size):
            raise ValueError(f"state has shape {s.shape}, expected {(self.n_envs, self.state_size)}")
        self.set_env_states(range(self.n_envs), s)

    def set_env_states(self, envs: Any, states: np.ndarray) -> None:
        """Restore the states of the envs ``envs`` (indices; ``states`` one row each, as :meth:`get_state`)."""
        idx = np.atleast_1d(np.asarray(envs, dtype=int))
        s = np.asarray(states, dtype=np.float64).reshape(len(idx), self.state_size)
        for i, row in zip(idx.tolist(), s, strict=True):
            d = self.datas[i]
            mujoco.mj_setState(self.model, d, row, STATE_SPEC)
            mujoco.mj_forward(self.model, d)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

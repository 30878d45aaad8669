"""Collectors for the on-policy engine: the arena's envs on this machine's threads, or as Ray actors.

:class:`~hide.agents.vec_arena.VecArena` steps ``n_envs`` bodies on worker threads of one process.
:class:`RayArena` has the same interface (``reset``, ``step``, ``observe``, ``get_state``, ``set_state``,
``close``) over ``workers`` Ray actors, each holding a :class:`VecArena` shard of the envs — for a machine with
more cores than one process can use, or a Ray cluster (``ray_address``). Its trajectories are **exactly** those of
one :class:`VecArena` with the same seed, for any number of workers: a reset is drawn here, from the trainer's
generator, on a one-env arena (the same draws in the same order as ``VecArena.reset``) and sent to the actor as
the env's full physics state; stepping is MuJoCo's deterministic ``mj_step`` on that state
(``tests/test_collectors.py``).

    hide train humanoid --method ppo --set collector=ray --set collector_workers=8

needs ``pip install 'hide[ray]'``; without ``ray_address`` it starts (or joins) a local Ray.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hide.agents.vec_arena import VecArena


class _Shard:
    """One actor's envs: a :class:`VecArena` of ``n_envs`` bodies on ``threads`` threads."""

    def __init__(self, body: str, n_envs: int, threads: int) -> None:
        self.arena = VecArena(body, n_envs, threads=threads)

    def step(self, actions: np.ndarray) -> None:
        self.arena.step(actions)

    def observe(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.arena.observe()

    def step_observe(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        self.arena.step(actions)
        return self.arena.observe()

    def get_state(self) -> np.ndarray:
        return self.arena.get_state()

    def set_env_states(self, envs: list[int], states: np.ndarray) -> None:
        self.arena.set_env_states(envs, states)

    def close(self) -> None:
        self.arena.close()


class RayArena:
    """``n_envs`` copies of ``body`` in the open arena, as ``workers`` Ray actors (see the module docstring)."""

    def __init__(self, body: str, n_envs: int, workers: int = 2, threads_per_worker: int = 1,
                 address: str | None = None) -> None:
        from hide.extras import require

        ray = require("ray")
        if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= n_envs:
            raise ValueError(f"workers must be a whole number in 1..n_envs ({n_envs}), got {workers!r}")
        if not ray.is_initialized():
            ray.init(address=address, include_dashboard=False, log_to_driver=False,
                     runtime_env={"env_vars": {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}})
        self._ray = ray
        have = float(ray.cluster_resources().get("CPU", 0))
        if have < workers * threads_per_worker:
            raise ValueError(f"{workers} collector actors × {threads_per_worker} threads need "
                             f"{workers * threads_per_worker} CPUs; this Ray cluster has {have:g} (fewer workers or "
                             "threads: --set collector_workers=N --set threads=T)")
        self._resetter = VecArena(body, 1)  # draws resets exactly as VecArena.reset does
        self.body, self.spec, self.cell_size = self._resetter.body, self._resetter.spec, self._resetter.cell_size
        self.layout, self.state_size, self.n_envs = self._resetter.layout, self._resetter.state_size, n_envs
        bounds = np.linspace(0, n_envs, workers + 1).round().astype(int)
        self._shards = [range(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        actor = ray.remote(num_cpus=threads_per_worker)(_Shard)
        self._actors = [actor.remote(self.body.name, len(s), threads_per_worker) for s in self._shards]
        self._owner = np.concatenate([np.full(len(s), k) for k, s in enumerate(self._shards)])
        self._actions = np.zeros((n_envs, self.spec.action_dim))
        self._last: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def _gather(self, parts: list[Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        got = self._ray.get(parts)
        return tuple(np.concatenate([g[k] for g in got]) for k in range(3))  # type: ignore[return-value]

    def step(self, actions: np.ndarray) -> None:
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != self._actions.shape:
            raise ValueError(f"actions have shape {a.shape}, expected {self._actions.shape}")
        # stepping and reading in one round trip per actor; observe() then answers from what came back
        self._last = self._gather([actor.step_observe.remote(a[s.start:s.stop])
                                   for actor, s in zip(self._actors, self._shards, strict=True)])

    def observe(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._last is None:
            self._last = self._gather([actor.observe.remote() for actor in self._actors])
        proprio, xy, fallen = self._last
        return proprio.copy(), xy.copy(), fallen.copy()

    def reset(self, envs: Any, rng: np.random.Generator, start: tuple[float, float] | None = None) -> None:
        order = np.atleast_1d(np.asarray(list(envs) if not isinstance(envs, np.ndarray) else envs, dtype=int))
        states = np.empty((len(order), self.state_size))
        for row, _ in enumerate(order.tolist()):  # in order: the same draws as VecArena.reset
            self._resetter.reset([0], rng, start)
            states[row] = self._resetter.get_state()[0]
        self.set_env_states(order, states)

    def set_env_states(self, envs: Any, states: np.ndarray) -> None:
        idx = np.atleast_1d(np.asarray(envs, dtype=int))
        s = np.asarray(states, dtype=np.float64).reshape(len(idx), self.state_size)
        calls = []
        for k, (actor, shard) in enumerate(zip(self._actors, self._shards, strict=True)):
            mine = self._owner[idx] == k
            if mine.any():
                calls.append(actor.set_env_states.remote((idx[mine] - shard.start).tolist(), s[mine]))
        self._ray.get(calls)
        self._last = None

    def get_state(self) -> np.ndarray:
        return np.concatenate(self._ray.get([actor.get_state.remote() for actor in self._actors]))

    def set_state(self, state: np.ndarray) -> None:
        s = np.asarray(state, dtype=np.float64)
        if s.shape != (self.n_envs, self.state_size):
            raise ValueError(f"state has shape {s.shape}, expected {(self.n_envs, self.state_size)}")
        self.set_env_states(range(self.n_envs), s)

    def close(self) -> None:
        for actor in self._actors:
            self._ray.kill(actor)
        self._actors = []
        self._resetter.close()

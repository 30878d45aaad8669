"""The engine's collectors as Ray actors (``collector="ray"``): on a real local Ray, two actors give exactly the
trajectories of one in-process :class:`VecArena`, and a tiny PPO run collected on Ray — or paused on threads and
resumed on Ray — ends in the very same weights as one on threads."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hide.agents.vec_arena import VecArena
from hide.training.ppo import PPOLocomotionConfig, PPOLocomotionTrainer

ray = pytest.importorskip("ray")
pytestmark = pytest.mark.slow

from test_ppo import TINY, _random_walk, _state  # noqa: E402


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def test_ray_actors_step_exactly_like_one_arena() -> None:
    from hide.training.collectors import RayArena

    arena = RayArena("humanoid", 5, workers=2)
    rng = np.random.default_rng(7)  # the draws of _random_walk, in its order
    arena.reset(range(5), rng)
    trace = []
    for _ in range(30):
        arena.step(rng.uniform(-0.4, 0.4, size=(5, 17)))
        proprio, xy, _ = arena.observe()
        trace.append(np.concatenate([proprio, xy], axis=1))
    local = VecArena("humanoid", 5)
    local.set_state(arena.get_state())
    np.testing.assert_array_equal(local.observe()[0], arena.observe()[0])
    arena.close()
    np.testing.assert_array_equal(np.stack(trace), _random_walk(1))
    with pytest.raises(ValueError, match="workers"):
        RayArena("humanoid", 2, workers=3)
    with pytest.raises(ValueError, match="need 4 CPUs; this Ray cluster has 2"):
        RayArena("humanoid", 4, workers=2, threads_per_worker=2)


def test_a_run_on_ray_collectors_equals_one_on_threads(tmp_path) -> None:
    threads = PPOLocomotionTrainer(PPOLocomotionConfig(seed=5, **TINY), tmp_path / "threads")
    threads.train(progress=False)
    ray_run = {**TINY, "threads": 1, "collector": "ray"}  # 2 actors × 1 thread on the 2 CPUs of the local Ray
    on_ray = PPOLocomotionTrainer(PPOLocomotionConfig(seed=5, **ray_run), tmp_path / "ray")
    on_ray.train(progress=False)
    states = {"ray": _state(on_ray)}
    on_ray.arena.close()
    # paused on threads, resumed on Ray: the collector is how a run executes, not what it computes
    paused = PPOLocomotionTrainer(PPOLocomotionConfig(seed=5, **TINY), tmp_path / "switched")
    paused.train(progress=False, until_episode=2)
    paused.arena.close()
    switched = PPOLocomotionTrainer(PPOLocomotionConfig(seed=5, **ray_run), tmp_path / "switched")
    assert switched.counters.episode == 2
    switched.train(progress=False)
    states["switched"] = _state(switched)
    switched.arena.close()
    reference = _state(threads)
    for name, state in states.items():
        different = [key for key in reference if not torch.equal(state[key], reference[key])]
        assert not different, f"{name}: {different[:5]}"

"""The training engine's collector and on-policy learner (``hide train humanoid --method ppo``): the vectorised
arena is MazeEnv's physics, the same for any number of threads, and its state round-trips exactly; a tiny real
PPO run (real MuJoCo) is deterministic, pauses and resumes — also from a copied run folder, as on a fresh clone —
like an unbroken one, stays small, and exports a controller that acts as the policy's mean."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from hide.agents.maze_env import MazeEnv, arena_layout
from hide.agents.vec_arena import VecArena
from hide.training.ppo import PPOConfig, PPOLocomotionConfig, PPOLocomotionTrainer, RunningScale, arena_probe

TINY = dict(n_envs=6, rollout_steps=16, threads=2, max_env_steps=6 * 16 * 4, horizon=12, episode_step_cap=40,
            hidden=(16, 16), probe_every_steps=6 * 16 * 2, probe_goals=3, eval_every=1,
            controller_learner={"epochs": 2, "minibatch": 32, "critic_hidden": [16, 16]})


def _random_walk(threads: int, steps: int = 30) -> np.ndarray:
    arena = VecArena("humanoid", 5, threads=threads)
    rng = np.random.default_rng(7)
    arena.reset(range(5), rng)
    trace = []
    for _ in range(steps):
        arena.step(rng.uniform(-0.4, 0.4, size=(5, 17)))
        proprio, xy, _ = arena.observe()
        trace.append(np.concatenate([proprio, xy], axis=1))
    arena.close()
    return np.stack(trace)


def test_the_arena_copies_step_the_same_for_any_number_of_threads() -> None:
    one, two = _random_walk(1), _random_walk(2)
    np.testing.assert_array_equal(one, two)
    assert np.abs(one[-1] - one[0]).max() > 1e-3  # the bodies really moved


def test_an_arena_copy_is_mazeenvs_physics() -> None:
    env = MazeEnv(body="humanoid", layouts=arena_layout(), max_steps=None)
    obs, _ = env.reset(seed=0)
    arena = VecArena("humanoid", 1)
    mujoco_state = np.empty(arena.state_size)
    import mujoco

    mujoco.mj_getState(env.model, env.data, mujoco_state, mujoco.mjtState.mjSTATE_INTEGRATION)
    arena.set_state(mujoco_state[None])
    rng = np.random.default_rng(1)
    for _ in range(20):
        action = rng.uniform(-0.4, 0.4, size=17)
        obs, *_ = env.step(action)
        arena.step(action[None])
    proprio, xy, _ = arena.observe()
    np.testing.assert_allclose(proprio[0], obs["observation"], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(xy[0], obs["achieved_goal"], rtol=1e-9, atol=1e-9)


def test_the_arena_state_round_trips_exactly() -> None:
    a, b = VecArena("humanoid", 3), VecArena("humanoid", 3)
    rng = np.random.default_rng(2)
    a.reset(range(3), rng)
    for _ in range(10):
        a.step(rng.uniform(-0.4, 0.4, size=(3, 17)))
    b.set_state(a.get_state())
    actions = rng.uniform(-0.4, 0.4, size=(15, 3, 17))
    for act in actions:
        a.step(act)
        b.step(act)
    np.testing.assert_array_equal(a.observe()[0], b.observe()[0])
    with pytest.raises(ValueError, match="expected"):
        a.step(np.zeros((2, 17)))


def test_the_return_scale_tracks_the_discounted_return() -> None:
    scale = RunningScale(4, gamma=0.9)
    for _ in range(200):
        scaled = scale.scale(np.full(4, 5.0), np.zeros(4, dtype=bool))
    assert scale.returns[0] == pytest.approx(50.0, rel=1e-6)             # 5 / (1 − 0.9)
    assert 0.0 < scaled[0] < 5.0
    state = scale.state_tensors()
    other = RunningScale(4, gamma=0.9)
    other.load_state_tensors(state)
    assert other.var == scale.var and np.array_equal(other.returns, scale.returns)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, PPOLocomotionTrainer]:
    """The same tiny run: unbroken; paused after 2 iterations and resumed; paused, its folder copied (a fresh
    clone) and resumed there."""
    root = tmp_path_factory.mktemp("ppo")
    config = PPOLocomotionConfig(seed=5, **TINY)
    unbroken = PPOLocomotionTrainer(config, root / "unbroken")
    unbroken.train(progress=False)
    broken = PPOLocomotionTrainer(config, root / "broken")
    assert broken.train(progress=False, until_episode=2).episode == 2
    broken.arena.close()
    shutil.copytree(root / "broken", root / "moved")
    resumed = PPOLocomotionTrainer(config, root / "broken")
    assert resumed.counters.episode == 2
    resumed.train(progress=False)
    moved = PPOLocomotionTrainer(config, root / "moved")
    moved.train(progress=False)
    return {"unbroken": unbroken, "resumed": resumed, "moved": moved}


def _state(trainer: PPOLocomotionTrainer) -> dict[str, torch.Tensor]:
    return {f"{p}/{k}": v for p, part in trainer.checkpoint_parts().items() for k, v in part.items()}


def test_a_tiny_ppo_run_learns_and_resumes_like_an_unbroken_one(runs: dict[str, PPOLocomotionTrainer]) -> None:
    unbroken = runs["unbroken"]
    k = unbroken.counters
    assert k.env_steps == 6 * 16 * 4 and k.episode == 4 and k.controller_updates == 4 * 2 * 3
    assert k.falls >= 1                                                   # random humanoids fall
    reference = _state(unbroken)
    for name in ("resumed", "moved"):
        other = runs[name]
        assert other.counters.env_steps == k.env_steps
        state = _state(other)
        assert state.keys() == reference.keys()
        different = [key for key in state if not torch.equal(state[key], reference[key])]
        assert not different, f"{name}: {different[:5]}"
    rows = k.history
    assert len(rows) == 4 and all(np.isfinite(r["controller/value_loss"]) for r in rows)
    probed = [r for r in rows if "eval_reached" in r]
    assert [r["env_steps"] for r in probed] == [96, 192, 384]            # first row, then every 192 steps, the end
    assert all(0.0 <= r["eval_falls"] <= 1.0 for r in probed)


def test_the_resume_state_is_small(runs: dict[str, PPOLocomotionTrainer]) -> None:
    run_dir = runs["unbroken"].run_dir
    total = sum(p.stat().st_size for p in run_dir.iterdir() if p.is_file())
    assert total < 200_000
    # the humanoid's default sizes (256×256 actor and critic, 64 envs) stay under the engine's 20 MB rule
    big = PPOLocomotionTrainer(PPOLocomotionConfig(seed=0), run_dir.parent / "big")
    size = sum(t.numel() * t.element_size() for t in _state(big).values())
    big.arena.close()
    assert size < 20e6


def test_the_exported_controller_is_the_policy_mean(runs: dict[str, PPOLocomotionTrainer]) -> None:
    from hide.registry import Registry

    trainer = runs["unbroken"]
    obs = np.random.default_rng(0).normal(size=(4, trainer.spec.obs_dim)).astype(np.float32)
    goal = np.random.default_rng(1).uniform(-2, 2, size=(4, 2)).astype(np.float32)
    with torch.no_grad():
        x = trainer.controller.normalize_input(torch.from_numpy(obs), torch.from_numpy(goal))
        mean = torch.tanh(trainer.controller.net(x)) * 0.4
    np.testing.assert_allclose(trainer.controller.act(obs, goal), mean.numpy(), rtol=1e-5, atol=1e-6)
    assert trainer.controller.config.normalize and trainer.controller.config.goal_bounds == ((-2.0, 2.0),) * 2
    del Registry


def test_the_probe_reports_reach_falls_and_distance() -> None:
    from hide.controllers.ddpg import Controller, ControllerConfig

    spec = VecArena("humanoid", 1).spec
    still = Controller(ControllerConfig(obs_dim=spec.obs_dim, goal_dim=2, action_dim=17, action_low=-0.4,
                                        action_high=0.4, hidden=(8,), horizon=30, body="humanoid"), seed=0)
    out = arena_probe(still, "humanoid", goals=4, horizon=30, bound=2.0, threshold=0.5)
    assert out["eval_reached"] == out["eval_reached_upright"] == 0.0 and out["eval_final_distance_m"] > 1.0
    assert out["eval_reached_upright_behind"] == 0.0 or math.isnan(out["eval_reached_upright_behind"])
    assert 0.0 <= out["eval_falls"] <= 1.0


@pytest.mark.parametrize(("knobs", "match"), [
    ({"n_envs": 0}, "n_envs"), ({"body": "ball"}, "legged"), ({"subgoal_bound": 0.5}, "twice"),
    ({"controller_learner": {"gamma": 1.5}}, "gamma"), ({"controller_learner": {"seed": 1}}, "cannot be set"),
])
def test_bad_ppo_configs_are_refused_with_the_field_named(knobs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        PPOLocomotionConfig(**knobs).learner_config()


def test_ppo_config_round_trips() -> None:
    c = PPOLocomotionConfig(**TINY)
    assert PPOLocomotionConfig.from_dict(json.loads(json.dumps(c.to_dict()))) == c
    assert PPOConfig.from_dict(PPOConfig().to_dict()) == PPOConfig()
    assert "--method ppo" in c.train_command() and "--set n_envs=6" in c.train_command()


def test_hide_train_method_ppo_runs_and_exports(tmp_path: Path) -> None:
    from hide.cli import app

    run_dir = tmp_path / "run"
    args = ["train", "humanoid", "--method", "ppo", "--run-dir", str(run_dir), "--no-progress",
            *[f"--set={k}={v}" for k, v in [("n_envs", 4), ("rollout_steps", 8), ("max_env_steps", 32),
                                            ("hidden", "8,8"), ("probe_goals", 2), ("horizon", 10),
                                            ("controller.critic_hidden", "8,8"), ("controller.minibatch", 16)]]]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    manifest = json.loads((run_dir / "export" / "controller" / "manifest.json").read_text())
    assert manifest["interface"]["horizon"] == 10
    assert "--method ppo" in manifest["training"]["command"]


def test_a_kl_limit_stops_an_update_early_and_may_start_at_a_resume(tmp_path: Path) -> None:
    """``controller.target_kl``: an update stops once a minibatch passes 1.5 × the limit (fewer steps than
    ``epochs`` passes); a run may take it up (or change ``lr``) when it resumes, and the change is recorded. Any
    other learner knob still refuses the resume."""
    base = PPOLocomotionConfig(seed=5, **TINY)
    first = PPOLocomotionTrainer(base, tmp_path / "run")
    first.train(progress=False, until_episode=2)
    first.arena.close()
    full = first.counters.history[-1]
    assert "controller/minibatches" not in full
    limited = PPOLocomotionConfig(seed=5, **{**TINY, "controller_learner": {**TINY["controller_learner"],
                                                                            "target_kl": 1e-6}})
    resumed = PPOLocomotionTrainer(limited, tmp_path / "run")
    assert resumed.counters.schedule == [{"episode": 2, "env_steps": 192,
                                          "changed": {"controller_learner.target_kl": [None, 1e-6]}}]
    resumed.train(progress=False)
    resumed.arena.close()
    after = resumed.counters.history[-1]
    assert after["controller/minibatches"] < 2 * 3  # epochs × minibatches without the limit
    other = PPOLocomotionConfig(seed=5, **{**TINY, "controller_learner": {**TINY["controller_learner"],
                                                                          "clip": 0.1}})
    with pytest.raises(ValueError, match="another config"):
        PPOLocomotionTrainer(other, tmp_path / "run")

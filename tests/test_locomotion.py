"""The legged bodies' arena controller trainer (``hide train humanoid --method locomotion``): the dense reward,
the hindsight copies, a tiny real run on the humanoid (real MuJoCo) that pauses and resumes like an unbroken
one, its export and command line. Select with ``-k locomotion``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from hide.training.locomotion import LocomotionTrainConfig, LocomotionTrainer, step_reward

TINY = dict(max_env_steps=240, horizon=20, episode_step_cap=60, random_steps=60, batch_size=32, buffer=5_000,
            hidden=(16, 16), eval_every=4, probe_every_steps=120, eval_goals=2, her_copies=2)


def test_the_reward_is_velocity_toward_the_target_plus_alive_minus_effort() -> None:
    target = np.array([3.0, 4.0])
    kw = dict(control_period=0.015, progress_weight=1.25, alive_bonus=5.0, ctrl_cost=0.1)
    still = step_reward(np.zeros(2), np.zeros(2), target, np.zeros(17), **kw)
    assert still == pytest.approx(5.0)
    toward = step_reward(np.zeros(2), np.array([0.006, 0.008]), target, np.zeros(17), **kw)  # 1 cm closer
    assert toward == pytest.approx(5.0 + 1.25 * 0.01 / 0.015)
    away = step_reward(np.zeros(2), np.array([-0.006, -0.008]), target, np.full(17, 0.4), **kw)
    assert away == pytest.approx(5.0 - 1.25 * 0.01 / 0.015 - 0.1 * 17 * 0.16)
    rows = step_reward(np.zeros((3, 2)), np.array([[0.006, 0.008]] * 3), np.array([target] * 3),
                       np.zeros((3, 17)), **kw)
    np.testing.assert_allclose(rows, [toward] * 3)


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[LocomotionTrainer, LocomotionTrainer]:
    """The same tiny run twice: paused after 2 episodes then resumed in a fresh trainer, and unbroken."""
    root = tmp_path_factory.mktemp("locomotion")
    config = LocomotionTrainConfig(seed=3, **TINY)
    broken = LocomotionTrainer(config, root / "broken")
    assert broken.train(progress=False, until_episode=2).episode == 2
    resumed = LocomotionTrainer(config, root / "broken")
    assert resumed.counters.episode == 2 and len(resumed.controller_replay) == len(broken.controller_replay)
    resumed.train(progress=False)
    unbroken = LocomotionTrainer(config, root / "unbroken")
    unbroken.train(progress=False)
    return resumed, unbroken


def test_a_tiny_humanoid_run_learns_and_resumes_like_an_unbroken_one(
        trained: tuple[LocomotionTrainer, LocomotionTrainer]) -> None:
    resumed, unbroken = trained
    k = resumed.counters
    assert k.env_steps >= 240 and k.controller_updates > 0 and k.falls >= 1     # random humanoids fall
    assert k.env_steps == unbroken.counters.env_steps and k.episode == unbroken.counters.episode
    a, b = resumed.controller_learner.checkpoint_tensors(), unbroken.controller_learner.checkpoint_tensors()
    assert a.keys() == b.keys() and all(torch.equal(a[key], b[key]) for key in a)
    row = k.history[-1]
    assert 0.0 <= row["eval_reached"] <= 1.0 and 0.0 <= row["eval_falls"] <= 1.0
    assert 0.0 <= row["eval_reached_upright"] <= row["eval_reached"]
    assert row["eval_final_distance_m"] > 0 and np.isfinite(row["controller/critic_loss"])


def test_every_step_is_stored_for_its_target_and_for_later_positions_with_the_reward_recomputed(
        trained: tuple[LocomotionTrainer, LocomotionTrainer]) -> None:
    trainer = trained[1]
    rows = trainer.controller_replay.arrays()
    n = len(rows["reward"])
    assert n == 3 * trainer.counters.env_steps                       # its own target and 2 hindsight copies
    # obs → next_obs is one step: the goal moves by the step's displacement, the same for every copy
    moved = rows["goal"] - rows["next_goal"]
    assert np.all(np.linalg.norm(moved, axis=1) < 0.5)
    # the reward is the dense reward of the stored goal: progress = |g| − |g'| over the control period
    c, period = trainer.config, trainer.spec.control_period
    progress = (np.linalg.norm(rows["goal"], axis=1) - np.linalg.norm(rows["next_goal"], axis=1)) / period
    effort = np.square(rows["action"]).sum(1)
    np.testing.assert_allclose(rows["reward"], c.progress_weight * progress + c.alive_bonus - c.ctrl_cost * effort,
                               rtol=1e-4, atol=1e-3)
    # a hindsight copy's target is a position reached later: a copy whose last step reaches it has next_goal 0
    assert np.sum(np.all(np.abs(rows["next_goal"]) < 1e-6, axis=1)) >= trainer.counters.episode
    # falls are terminal, at most one per episode per copy
    assert 0 < rows["done"].sum() <= 3 * trainer.counters.episode


def test_the_exported_controller_says_what_it_was_trained_for(
        trained: tuple[LocomotionTrainer, LocomotionTrainer]) -> None:
    from hide.training.export import export_run

    trainer = trained[1]
    out = export_run(trainer)
    manifest = json.loads((out["controller"] / "manifest.json").read_text())
    interface = trainer.controller.interface()
    assert interface.body == "humanoid" and interface.control_period == pytest.approx(0.015)
    assert manifest["training"]["command"].startswith("hide train humanoid --method locomotion --seed 3")
    assert "--set max_env_steps=240" in manifest["training"]["command"]
    box = trainer.controller.config.goal_bounds
    assert [list(b) for b in box] == [[-2.0, 2.0], [-2.0, 2.0]]
    assert trainer.controller.config.footprint_radius == pytest.approx(trainer.body.footprint_radius)


@pytest.mark.parametrize(("knobs", "match"), [
    ({"body": "ball"}, "legged"), ({"subgoal_bound": 0.9}, "twice"), ({"her_copies": -1}, "her_copies"),
    ({"hidden": ()}, "hidden"), ({"alive_bonus": float("nan")}, "alive_bonus"),
    ({"controller_learner": {"clip_target": True}}, "clip_target"),
])
def test_bad_configs_are_refused_with_the_field_named(knobs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        LocomotionTrainConfig(**knobs)


def test_hide_train_method_locomotion_runs_and_exports(tmp_path: Path) -> None:
    from hide.cli import app

    runner = CliRunner()
    args = ["train", "humanoid", "--method", "locomotion", "--seed", "1", "--run-dir", str(tmp_path / "run"),
            "--no-progress", "--set", "max_env_steps=60", "--set", "random_steps=30", "--set", "horizon=20",
            "--set", "episode_step_cap=40", "--set", "hidden=16,16", "--set", "batch_size=16",
            "--set", "eval_every=2", "--set", "eval_goals=1", "--set", "controller.lr_actor=3e-4"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    out = json.loads(result.output[result.output.index("{"):])
    assert out["env_steps"] >= 60 and Path(out["export"]["controller"]).is_dir()
    bad = runner.invoke(app, ["train", "arm", "--method", "locomotion", "--run-dir", str(tmp_path / "arm")])
    assert bad.exit_code == 2 and "legged" in bad.output

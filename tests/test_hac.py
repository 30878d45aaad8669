"""Joint HAC training: a real (tiny) training run, checkpoint/resume, kill-and-resume via the CLI."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from safetensors.torch import load_file

from hide.training.hac import TrainConfig, Trainer

TINY = dict(episodes=4, controller_updates=4, planner_updates=2, controller_batch=64, planner_batch=32,
            warmup_transitions=50, eval_every=2, eval_episodes=1, episode_step_cap=200, horizon=10,
            controller_buffer=20_000, planner_buffer=5_000)


def test_tiny_training_run_checkpoints_and_resumes(tmp_path: Path) -> None:
    config = TrainConfig(body="ball", maze="complex", seed=3, **TINY)
    trainer = Trainer(config, tmp_path)
    paused = trainer.train(progress=False, until_episode=3)           # a pause at a chosen episode ...
    assert paused.episode == 3
    assert json.loads((tmp_path / "checkpoint.json").read_text())["counters"]["episode"] == 3
    counters = trainer.train(progress=False)                          # ... then on to the config's budget
    assert counters.episode == 4
    assert counters.env_steps > 0
    assert counters.controller_updates > 0 and counters.planner_updates > 0
    state = json.loads((tmp_path / "checkpoint.json").read_text())
    assert state["counters"]["episode"] == 4
    assert (tmp_path / state["weights"]).exists()
    assert (tmp_path / "progress.csv").read_text().startswith("controller/")  # header row of logged keys

    # A new trainer on the same directory resumes exactly where the first stopped ...
    longer = TrainConfig.from_dict({**config.to_dict()})
    resumed = Trainer(longer, tmp_path)
    assert resumed.counters.episode == 4
    assert len(resumed.controller_replay) == len(trainer.controller_replay)
    for (name, a), b in zip(trainer.controller.state_dict().items(), resumed.controller.state_dict().values(),
                            strict=True):
        assert np.array_equal(a.numpy(), b.numpy()), name
    # ... and refuses to mix runs made with another configuration,
    with pytest.raises(ValueError, match="another config"):
        Trainer(TrainConfig(body="ball", maze="complex", seed=4, **TINY), tmp_path)
    # but a finished run may go on with a larger budget (episodes / env steps).
    extended = Trainer(TrainConfig.from_dict({**config.to_dict(), "episodes": 5}), tmp_path)
    assert extended.counters.episode == 4 and extended.train(progress=False).episode == 5
    assert json.loads((tmp_path / "checkpoint.json").read_text())["config"]["episodes"] == 5


@pytest.mark.slow
def test_killed_training_resumes_from_last_checkpoint(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    cmd = [sys.executable, "-m", "hide.cli", "train", "ball", "--seed", "1", "--run-dir", str(run_dir),
           "--no-progress", "--episodes", "500",
           *[f"--set={k}={v}" for k, v in {**TINY, "episodes": 500, "checkpoint_every_s": 0.5,
                                           "eval_every": 1000}.items() if k != "episodes"]]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env={**os.environ})
    meta = run_dir / "checkpoint.json"
    deadline = time.time() + 120
    while time.time() < deadline and not (meta.exists() and json.loads(meta.read_text())["counters"]["episode"] >= 3):
        assert proc.poll() is None, proc.stderr.read().decode()
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    killed_at = json.loads(meta.read_text())["counters"]["episode"]
    assert killed_at >= 3
    weights = load_file(str(run_dir / json.loads(meta.read_text())["weights"]))  # intact after the kill
    assert any(k.startswith("controller_learner/") for k in weights)

    out = subprocess.run(cmd + ["--stop-after", "0.05"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert f"resuming {run_dir} at episode {killed_at}" in out.stdout
    final = json.loads(meta.read_text())["counters"]["episode"]
    assert final > killed_at


def test_tiny_run_exports_reports_and_draws(tmp_path: Path) -> None:
    """The exported layers of a (tiny) run load as one agent; report and window figures run on them."""
    from typer.testing import CliRunner

    from hide.cli import app
    from hide.training.export import export_run

    trainer = Trainer(TrainConfig(body="ball", maze="complex", seed=5, **TINY), tmp_path / "run")
    trainer.train(progress=False)
    export = export_run(trainer)
    manifest = json.loads((export["planner"] / "manifest.json").read_text())
    assert manifest["training"]["command"].startswith("hide train ball --maze complex --seed 5 --episodes 4")
    runner = CliRunner()
    out = tmp_path / "res" / "tiny"
    result = runner.invoke(app, ["report", str(tmp_path / "run"), "--out", str(out), "--episodes", "1",
                                 "--sets", "complex/training,simple/training"])
    assert result.exit_code == 0, result.output
    record = json.loads(out.with_suffix(".json").read_text())
    summary = record["rows"][0]["summary"]
    assert set(summary) == {"complex/training", "simple/training"}
    assert summary["complex/training"]["episodes"] == 1 and len(summary["complex/training"]["ci95"]) == 2
    assert record["rows"][0]["members"][0]["results"]["complex/training"]["episodes"] == 1
    assert "| HiDe (runs) |" in out.with_suffix(".md").read_text()
    assert out.with_name("tiny-curve.png").stat().st_size > 1000
    grown = tmp_path / "res" / "grown"
    result = runner.invoke(app, ["report", str(tmp_path / "run"), "--out", str(grown), "--episodes", "1",
                                 "--sets", "complex/training", "--clearance", "1"])
    assert result.exit_code == 0, result.output
    record = json.loads(grown.with_suffix(".json").read_text())
    assert "--clearance 1" in record["command"]
    assert record["rows"][0]["members"][0]["spec"].endswith("?clearance=1")
    refused = runner.invoke(app, ["report", str(tmp_path / "run"), "--out", str(grown), "--clearance", "1",
                                  "--write-manifests"])
    assert refused.exit_code == 2 and "records the runs' own results" in refused.output
    result = runner.invoke(app, ["window-figures", str(tmp_path / "run"), "--out", str(tmp_path / "res" / "w")])
    assert result.exit_code == 0, result.output
    figures = json.loads((tmp_path / "res" / "w.json").read_text())
    assert figures["over_training"]["episodes"] == [0, 2, 4]  # untrained, then one per evaluation
    for sigma_row, sigma_col in figures["across_layouts"].values():
        assert 0 < sigma_row and 0 < sigma_col


def test_hindsight_relabelling_rewards(tmp_path: Path) -> None:
    """Controller and planner hindsight copies get reward 0/done exactly when the relabelled goal is met."""
    from hide.training.hac import Segment

    trainer = Trainer(TrainConfig(body="ball", maze="complex", seed=0, **TINY), tmp_path)
    obs = [np.zeros(4, np.float32) for _ in range(4)]
    xy = [np.array([0.0, 0.0]), np.array([1.0, 0.0]), np.array([2.0, 0.0]), np.array([3.0, 0.0])]
    seg = Segment(obs=obs, xy=xy, actions=[np.ones(2, np.float32)] * 3)
    trainer._store_controller_segment(seg, subgoal=np.array([10.0, 0.0]))   # never reached
    rows = trainer.controller_replay.arrays()
    goal, next_goal, reward, done = rows["goal"], rows["next_goal"], rows["reward"], rows["done"]
    assert len(reward) == 9                                    # 3 steps × (real goal, future, final)
    # the real goal: relative goals re-based at each step, −1 and not done throughout
    np.testing.assert_allclose(goal[:3, 0], [10.0, 9.0, 8.0])
    np.testing.assert_allclose(next_goal[:3, 0], [9.0, 8.0, 7.0])
    assert (reward[:3] == -1).all() and (done[:3] == 0).all()
    # the final copy: the goal is where the body ended (x = 3); only the last step reaches it
    np.testing.assert_allclose(goal[6:, 0], [3.0, 2.0, 1.0])
    assert reward[6:].tolist() == [-1.0, -1.0, 0.0] and done[6:].tolist() == [0.0, 0.0, 1.0]
    # every copy: reward 0 ⇔ the next relative goal is within the 0.5 m threshold
    hit = np.max(np.abs(next_goal), axis=1) <= 0.5
    assert np.array_equal(reward == 0, hit) and np.array_equal(done == 1, hit)

    # a segment whose last step flipped the body over: that step is a −H failure for every goal,
    # and the hindsight goals come from the positions before the flip (x = 1, 2), never x = 3
    trainer.controller_replay.clear()
    trainer._store_controller_segment(seg, subgoal=np.array([10.0, 0.0]), fell=True)
    rows = trainer.controller_replay.arrays()
    assert len(rows["reward"]) == 9
    flip_steps = np.arange(9) % 3 == 2
    assert (rows["reward"][flip_steps] == -TINY["horizon"]).all() and (rows["done"][flip_steps] == 1).all()
    targets = rows["goal"][:, 0] + np.tile([0.0, 1.0, 2.0], 3)
    assert set(np.round(targets[3:], 6)) <= {1.0, 2.0}
    assert rows["reward"][~flip_steps].max() == 0.0            # reaching x = 2 before the flip still counts

    # planner: two attempts; the episode's goal is reached after the second
    goal_xy = np.array([2.0, 6.0])
    attempts = [(np.array([-6.0, 6.0]), np.array([-6.0, 2.0]), np.array([-6.0, 2.2]), True),
                (np.array([-6.0, 2.2]), np.array([-2.0, -2.0]), np.array([2.0, 5.5]), False)]
    trainer._store_planner_attempts(attempts, goal_xy)
    p = trainer.planner_replay
    n = len(p)
    reward, done = p.data["reward"][:n], p.data["done"][:n]
    action, goal_rc = p.data["action_rc"][:n], p.data["goal_rc"][:n]
    frame = trainer.frame
    # hindsight action: the proposed subgoal when reached, else where the body got
    assert action[0].tolist() == frame.pixel_index(np.array([-6.0, 2.0])).tolist()
    assert action[3].tolist() == frame.pixel_index(np.array([2.0, 5.5])).tolist()
    assert reward[0] == -1 and done[0] == 0                     # first attempt, real goal: not there yet
    assert reward[3] == 0 and done[3] == 1                      # second attempt ends within 1 m of the goal
    assert goal_rc[0].tolist() == frame.pixel_index(goal_xy).tolist()


def test_arena_pretraining_then_joint_training_starts_from_its_controller(tmp_path: Path) -> None:
    """``maze=arena`` draws a random start and goal per episode; ``controller_init`` carries its
    controller learner (actor, critic, optimiser state) into a maze run, which then trains jointly."""
    arena = Trainer(TrainConfig(body="ball", maze="arena", seed=2, planner_random_prob=1.0,
                                **{**TINY, "planner_updates": 0}), tmp_path / "arena")
    starts = set()
    for ep in range(3):
        obs, _ = arena.env.reset(seed=ep)
        starts.add(tuple(np.round(obs["achieved_goal"], 1)))
    assert len(starts) > 1                                     # random starts in the open arena
    arena.train(progress=False)
    assert arena.counters.planner_updates == 0 and arena.counters.controller_updates > 0
    assert "train_subgoal_reach" in (tmp_path / "arena" / "progress.csv").read_text().splitlines()[0]

    joint = Trainer(TrainConfig(body="ball", maze="complex", seed=2, controller_init=str(tmp_path / "arena"),
                                **TINY), tmp_path / "joint")
    for a, b in zip(arena.controller.state_dict().values(), joint.controller.state_dict().values(), strict=True):
        assert np.array_equal(a.numpy(), b.numpy())
    assert joint.controller_learner.num_updates == arena.controller_learner.num_updates
    joint.train(progress=False)
    assert joint.counters.planner_updates > 0
    with pytest.raises(ValueError, match="body=ball"):
        Trainer(TrainConfig(body="ball", maze="complex", seed=2, controller_init=str(tmp_path / "arena"),
                            **{**TINY, "horizon": 12}), tmp_path / "other")
    with pytest.raises(ValueError, match="no checkpoint"):
        Trainer(TrainConfig(body="ball", maze="complex", controller_init=str(tmp_path / "nothing"), **TINY),
                tmp_path / "other2")


def test_a_flip_ends_the_training_episode_when_asked(tmp_path: Path) -> None:
    """``flip_ends_episode``: the step that flips the body is the episode's last, stored as a −H failure."""
    trainer = Trainer(TrainConfig(body="ball", maze="complex", seed=2, flip_ends_episode=True, **TINY), tmp_path)
    step, calls = trainer.env.step, []

    def step_that_flips_on_the_fifth_call(action):
        obs, reward, terminated, truncated, info = step(action)
        calls.append(1)
        return obs, reward, terminated, truncated, {**info, "flipped": len(calls) == 5}

    trainer.env.step = step_that_flips_on_the_fifth_call
    stats = trainer.run_episode()
    assert stats["steps"] == 5 and stats["success"] == 0.0
    rows = trainer.controller_replay.arrays()
    assert (rows["reward"] == -TINY["horizon"]).sum() == 3      # the flip step, in each of its three copies
    assert TrainConfig.from_dict({k: v for k, v in trainer.config.to_dict().items()
                                  if k != "flip_ends_episode"}).flip_ends_episode is False  # old runs resume


def test_a_run_continues_under_another_integration_scheme_and_records_it(tmp_path: Path) -> None:
    """``physics``: the ant's integration scheme. A run may switch it when resumed (e.g. cheap Euler
    first, then the reference's RK4); the trainer's env uses it and the switch is recorded."""
    tiny = {**TINY, "episodes": 1, "episode_step_cap": 30, "eval_every": 1}
    euler = TrainConfig(body="ant", maze="arena", seed=1, physics="Euler:0.02:10", **tiny)
    trainer = Trainer(euler, tmp_path)
    assert trainer.env.unwrapped.model.opt.integrator == 0               # mjINT_EULER
    trainer.train(progress=False)
    rk4 = Trainer(TrainConfig.from_dict({**euler.to_dict(), "physics": "RK4:0.02:10", "episodes": 2}), tmp_path)
    assert rk4.env.unwrapped.model.opt.integrator == 1                    # mjINT_RK4
    assert rk4.env.unwrapped.model.opt.timestep == pytest.approx(0.02)
    assert rk4.train(progress=False).episode == 2
    state = json.loads((tmp_path / "checkpoint.json").read_text())
    assert state["counters"]["config_changes"] == [
        {"episode": 1, "env_steps": 30, "field": "physics", "from": "Euler:0.02:10", "to": "RK4:0.02:10"}]
    # "" is the body's own scheme (the ant's: RK4 0.02 s x 10), so it is no change from RK4:0.02:10.
    same = Trainer(TrainConfig.from_dict({**rk4.config.to_dict(), "physics": ""}), tmp_path)
    assert len(same.counters.config_changes) == 1
    # An ant run checkpointed before the field existed was trained with Euler at 0.02 s.
    legacy = {k: v for k, v in euler.to_dict().items() if k != "physics"}
    assert TrainConfig.from_dict(legacy).physics == "Euler:0.02:10"
    assert TrainConfig.from_dict({**legacy, "body": "ball"}).physics == ""
    with pytest.raises(ValueError, match="one integration scheme"):
        Trainer(TrainConfig(body="ball", maze="arena", physics="RK4:0.02:10", **tiny), tmp_path / "ball")
    with pytest.raises(ValueError, match="INTEGRATOR:TIMESTEP:SUBSTEPS"):
        Trainer(TrainConfig(body="ant", maze="arena", physics="RK4", **tiny), tmp_path / "bad")


def test_arena_rehearsal_trains_the_controller_only(tmp_path: Path) -> None:
    """``rehearsal_every``: after every k-th maze episode an extra open-arena episode with random
    subgoals; its transitions reach the controller's replay only, and a run may switch it on when resumed."""
    config = TrainConfig(body="ball", maze="complex", seed=5, **{**TINY, "episodes": 2})
    trainer = Trainer(config, tmp_path)
    trainer.train(progress=False)
    on = Trainer(TrainConfig.from_dict({**config.to_dict(), "episodes": 4, "rehearsal_every": 2}), tmp_path)
    assert on.counters.config_changes[-1]["field"] == "rehearsal_every"
    planner_rows, controller_rows = len(on.planner_replay), len(on.controller_replay)
    steps = on.counters.env_steps
    stats = on.run_episode(rehearsal=True)
    assert len(on.planner_replay) == planner_rows                       # the planner learns nothing ...
    assert len(on.controller_replay) > controller_rows                  # ... the controller does
    assert on.counters.env_steps == steps + stats["steps"]
    assert on._arena.env.unwrapped.layout.name != trainer.layout.name   # in the open arena
    done = on.train(progress=False)
    assert done.episode == 4 and done.rehearsal_episodes == 1           # after maze episode 4


def test_planner_on_a_frozen_published_controller_over_random_layouts(tmp_path: Path) -> None:
    """``maze=random`` + ``controller_from``: a new layout every episode, the controller never changes, every
    attempt is labelled for the reachability map, and a paused run resumes on the same layouts."""
    from hide.registry import Registry
    from hide.training.hac import random_training_layout

    published = Registry().load_layer("controller/ball@2", kind="controller").state_dict()
    config = TrainConfig(body="ball", maze="random", seed=5, episodes=3, planner_updates=2, planner_batch=32,
                         warmup_transitions=20, eval_every=3, eval_episodes=1, episode_step_cap=200,
                         planner_buffer=5_000, controller_from="controller/ball@2", window_loss="bellman",
                         planner_config={"line_of_sight": False, "reach_map": True})
    trainer = Trainer(config, tmp_path)
    assert trainer.planner.config.reach_map and not trainer.planner.config.line_of_sight
    assert trainer.train(progress=False, until_episode=2).episode == 2
    assert trainer.counters.planner_updates > 0 and trainer.counters.controller_updates == 0
    assert len(trainer.controller_replay) == 0
    for name, weight in trainer.controller.state_dict().items():
        assert np.array_equal(weight.numpy(), published[name].numpy()), name
    labels = trainer.planner_replay.data["reached"][: len(trainer.planner_replay)]
    assert np.isfinite(labels).sum() > 0 and set(np.unique(labels[np.isfinite(labels)])) <= {0.0, 1.0}
    assert len(trainer.planner_replay._grids) == 2  # one grid per episode's layout
    assert random_training_layout(config, 1) == random_training_layout(config, 1) != random_training_layout(config, 2)
    resumed = Trainer(config, tmp_path)
    assert resumed.train(progress=False).episode == 3
    assert len(resumed.planner_replay._grids) == 3
    with pytest.raises(ValueError, match="needs body=ball H=10"):
        Trainer(TrainConfig.from_dict({**config.to_dict(), "horizon": 10}), tmp_path / "other")


def test_planner_layer_knobs_are_typed_and_guarded() -> None:
    from hide.cli.train import parse_overrides
    from hide.training.export import train_command

    parsed = parse_overrides(["planner_layer.reach_map=true", "planner_layer.line_of_sight=false", "maze=random",
                              "controller_from=controller/ball@2"], TrainConfig)
    assert parsed["planner_config"] == {"reach_map": True, "line_of_sight": False}
    config = TrainConfig(**parsed)
    assert "--set planner_layer.reach_map=True" in train_command(config)
    sets = train_command(config).split(" --set ")[1:]  # the command reproduces the config (--maze is an option)
    assert TrainConfig(maze="random", **parse_overrides(sets, TrainConfig)) == config
    for bad, why in (("planner_layer.horizon=3", "cannot be set here"), ("planner_layer.nosuch=1", "no field"),
                     ("random_p_free=0", "p_free")):
        with pytest.raises(ValueError, match=why):
            TrainConfig(maze="random", **parse_overrides([bad], TrainConfig))

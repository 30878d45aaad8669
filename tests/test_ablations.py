"""The ablations of HiDe (the paper's Table III) in HiDe's trainer: HiDe-A (absolute subgoals), the fixed windows
3×3 / 5×5 / 9×9 and HiDe-RRT (a frozen RRT planner); real, tiny, seeded runs on the ball."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from safetensors.torch import load_file

from hide.training.export import export_run, train_command
from hide.training.hac import TrainConfig, Trainer

TINY = dict(episodes=2, controller_updates=4, planner_updates=2, controller_batch=64, planner_batch=32,
            warmup_transitions=50, eval_every=2, eval_episodes=1, episode_step_cap=120, horizon=10,
            controller_buffer=20_000, planner_buffer=5_000)
RRT = "planner/rrt@1"
"""The bundled classical RRT planner (no weights)."""
ABLATIONS = {"absolute": {"subgoals": "absolute"}, "fixed3": {"window": "fixed3"}, "fixed5": {"window": "fixed5"},
             "fixed9": {"window": "fixed9"}, "rrt": {"planner_from": RRT}}
"""Each ablation's ``--set`` options, as ``scripts/reproduce_ablations.sh`` passes them."""
MAZES = Path(__file__).resolve().parents[1] / "agents" / "data" / "simple.maze"


class Spy:
    """Wraps a callable and records every call's arguments and result."""

    def __init__(self, fn: Any) -> None:
        self.fn, self.calls = fn, []

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        out = self.fn(*args, **kwargs)
        self.calls.append((args, kwargs, out))
        return out


def _positions(env: Any) -> list[np.ndarray]:
    """Wrap ``env.reset`` / ``env.step`` so that every achieved position is recorded, in order."""
    seen: list[np.ndarray] = []
    reset, step = env.reset, env.step

    def recording_reset(*args: Any, **kwargs: Any) -> Any:
        obs, info = reset(*args, **kwargs)
        seen.append(np.asarray(obs["achieved_goal"], dtype=np.float64).copy())
        return obs, info

    def recording_step(action: Any) -> Any:
        out = step(action)
        seen.append(np.asarray(out[0]["achieved_goal"], dtype=np.float64).copy())
        return out

    env.reset, env.step = recording_reset, recording_step
    return seen


def test_hide_a_controller_gets_absolute_goals_and_its_position_in_training(tmp_path: Path) -> None:
    trainer = Trainer(TrainConfig(body="ball", maze="complex", seed=3, subgoals="absolute", **TINY), tmp_path)
    cc = trainer.controller.config
    assert cc.observes_position and cc.goal_frame == "absolute"
    assert trainer.planner.config.subgoal_frame == "absolute"
    assert trainer.controller.interface().subgoal.frame == trainer.planner.interface().subgoal.frame == "absolute"
    positions = _positions(trainer.env)
    propose, act = Spy(trainer.propose_subgoal), Spy(trainer.controller.act)
    issued: list[np.ndarray] = []  # the subgoal in force at each controller call

    def act_noting_the_subgoal(*args: Any, **kwargs: Any) -> Any:
        issued.append(propose.calls[-1][2])
        return act(*args, **kwargs)

    trainer.propose_subgoal, trainer.controller.act = propose, act_noting_the_subgoal
    trainer.run_episode()
    subgoals = [out for _, _, out in propose.calls]
    assert len(act.calls) == len(positions) - 1 > 0 and len(subgoals) > 1
    for step, ((_, goal), kwargs, _) in enumerate(act.calls):
        # the goal is the planner's world subgoal, unchanged as the ball moves (a relative one: subgoal − xy) ...
        np.testing.assert_array_equal(goal, issued[step].astype(np.float32))
        # ... and the controller is handed where the ball is now
        np.testing.assert_array_equal(kwargs["position"], positions[step].astype(np.float32))
    # stored: obs rows [xy, proprioception], goals absolute (the asked-for copy of the first attempt: its subgoal)
    rows = trainer.controller_replay.arrays()
    assert rows["obs"].shape[1] == cc.input_obs_dim == 2 + cc.obs_dim
    np.testing.assert_allclose(rows["obs"][0, :2], positions[0].astype(np.float32))
    np.testing.assert_allclose(rows["goal"][0], subgoals[0].astype(np.float32))
    np.testing.assert_array_equal(rows["goal"], rows["next_goal"])    # an absolute goal does not move
    hit = np.max(np.abs(rows["next_goal"] - rows["next_obs"][:, :2]), axis=1) <= trainer.config.subgoal_threshold
    assert np.array_equal(rows["reward"] == 0, hit)


def test_hide_a_acts_under_hierarchical_agent_as_trained(tmp_path: Path) -> None:
    """The exported pair, published and composed, hands the controller absolute subgoals and its position."""
    from hide.agents.layouts import get_layout
    from hide.agents.maze_env import MazeEnv
    from hide.hierarchy import run_episode
    from hide.registry import Registry

    trainer = Trainer(TrainConfig(body="ball", maze="complex", seed=4, subgoals="absolute",
                                  **{**TINY, "episodes": 1}), tmp_path / "run")
    trainer.train(progress=False)
    export = export_run(trainer)
    reg = ["--registry", str(tmp_path / "registry")]
    for kind in ("planner", "controller"):
        _cli(["import", str(export[kind]), "--kind", kind, "--name", "ball-absolute", *reg])
    _cli(["compose", "--planner", "planner/ball-absolute", "--controller", "controller/ball-absolute",
          "--name", "ball-absolute", *reg])
    cards = {kind: (tmp_path / "registry" / kind / "ball-absolute" / "1" / "README.md").read_text()
             for kind in ("planner", "controller")}
    assert "as a world position: the HiDe-A ablation" in cards["planner"]     # the model cards say what they are
    assert "HiDe-A's" in cards["controller"] and "world position" in cards["controller"]
    agent = Registry(tmp_path / "registry").load_agent("agent/ball-absolute")
    assert agent.controller_goal_absolute and agent.controller_observes_position
    act, held = Spy(agent.controller.act), []

    def act_noting_the_subgoal(*args: Any, **kwargs: Any) -> Any:
        held.append(agent.subgoal.copy())
        return act(*args, **kwargs)

    agent.controller.act = act_noting_the_subgoal
    env = MazeEnv(body="ball", layouts=get_layout("simple", "training"), max_steps=30)
    positions = _positions(env)
    run_episode(env, agent, get_layout("simple", "training"), seed=0, max_steps=30)
    assert len(act.calls) == 30 and len(agent.plans) >= 1
    for i, ((_, goal), kwargs, _) in enumerate(act.calls):
        np.testing.assert_array_equal(kwargs["position"], positions[i].astype(np.float32))
        np.testing.assert_allclose(goal, held[i], atol=1e-5)  # the world subgoal (relative: held[i] − xy)
        assert not np.allclose(goal, held[i] - positions[i], atol=1e-3)


def test_hide_rrt_subgoals_are_the_rrt_planners_and_the_planner_never_learns(tmp_path: Path) -> None:
    from hide.planners.classical import ClassicalConfig, ClassicalPlanner
    from hide.registry import Registry

    config = TrainConfig(body="ball", maze="complex", seed=5, planner_from=RRT, rehearsal_every=2,
                         **{**TINY, "episodes": 3})
    trainer = Trainer(config, tmp_path)
    assert isinstance(trainer.planner, ClassicalPlanner) and trainer.planner.config.method == "rrt"
    assert trainer.planner_learner is None and trainer.planner_replay is None
    propose = Spy(trainer.propose_subgoal)
    trainer.propose_subgoal = propose
    counters = trainer.train(progress=False)
    assert counters.episode == 3 and counters.rehearsal_episodes == 1
    assert counters.planner_updates == 0 and counters.controller_updates > 0
    # every maze subgoal is what an independent RRT planner of the published config plans (seeded: the same twice)
    published = Registry().load(RRT, kind="planner").manifest["config"]
    rrt = ClassicalPlanner(ClassicalConfig.from_dict(published))
    maze_calls = [(args, out) for args, _, out in propose.calls if not args[2]]   # (xy, goal, rehearsal)
    assert len(maze_calls) > 2
    for (xy, goal, _), subgoal in maze_calls:
        expected = rrt.plan(trainer.grid, trainer.frame, xy, goal).absolute
        np.testing.assert_array_equal(subgoal, expected)
        np.testing.assert_array_equal(rrt.plan(trainer.grid, trainer.frame, xy, goal).absolute, expected)
    # rehearsal subgoals: random free pixels inside the planner's declared box
    (lo, hi), _ = trainer.planner.interface().subgoal.bounds
    rehearsal = [(args[0], out) for args, _, out in propose.calls if args[2]]
    assert rehearsal and all(np.all((out - xy >= lo) & (out - xy <= hi)) for xy, out in rehearsal)
    # nothing of a planner is learned, stored or checkpointed
    state = json.loads((tmp_path / "checkpoint.json").read_text())
    tensors = load_file(str(tmp_path / state["weights"]))
    assert not any(k.startswith("planner_") for k in tensors)
    assert not (tmp_path / "snapshots").exists() or not list((tmp_path / "snapshots").iterdir())
    assert state["config"]["planner_from"] == RRT
    assert f"--set planner_from={RRT}" in train_command(config)


def test_ablation_options_are_checked(tmp_path: Path) -> None:
    from hide.cli.train import parse_overrides

    assert parse_overrides(["subgoals=absolute", f"planner_from={RRT}"], TrainConfig) == {
        "subgoals": "absolute", "planner_from": RRT}
    with pytest.raises(ValueError, match="not one of relative, absolute"):
        parse_overrides(["subgoals=world"], TrainConfig)
    for bad, why in (({"subgoals": "polar"}, "subgoals must be one of relative, absolute"),
                     ({"subgoals": "absolute", "controller_symmetry": True}, "controller_symmetry"),
                     ({"planner_from": RRT, "planner_config": {"reach_map": True}}, "configures a learned planner"),
                     ({"planner_from": RRT, "window": "fixed5"}, "window=fixed5 configures a learned planner"),
                     ({"planner_config": {"subgoal_frame": "absolute"}}, "cannot be set here")):
        with pytest.raises(ValueError, match=why):
            TrainConfig(**bad)
    with pytest.raises(ValueError, match="hands out relative subgoals"):
        Trainer(TrainConfig(body="ball", subgoals="absolute", planner_from=RRT, **TINY), tmp_path / "a")
    with pytest.raises(ValueError, match="takes relative subgoals"):
        Trainer(TrainConfig(body="ball", subgoals="absolute", controller_from="controller/ball@2",
                            **{**TINY, "horizon": 40}), tmp_path / "b")
    relative = TrainConfig(body="ball", seed=1, **{**TINY, "episodes": 1})
    Trainer(relative, tmp_path / "rel").train(progress=False)
    with pytest.raises(ValueError, match="controller of relative subgoals"):
        Trainer(TrainConfig(body="ball", subgoals="absolute", controller_init=str(tmp_path / "rel"), **TINY),
                tmp_path / "c")
    # a run of one kind is never resumed as another (the fields are left out of to_dict at their defaults)
    with pytest.raises(ValueError, match="another config"):
        Trainer(TrainConfig.from_dict({**relative.to_dict(), "subgoals": "absolute"}), tmp_path / "rel")
    with pytest.raises(ValueError, match="another config"):
        Trainer(TrainConfig.from_dict({**relative.to_dict(), "planner_from": RRT}), tmp_path / "rel")


def _cli(args: list[str]) -> str:
    from typer.testing import CliRunner

    from hide.cli import app

    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    return result.output


@pytest.mark.parametrize("name", list(ABLATIONS))
def test_each_ablation_checkpoints_resumes_exports_composes_and_evaluates(tmp_path: Path, name: str) -> None:
    config = TrainConfig(body="ball", maze="complex", seed=7, **TINY, **ABLATIONS[name])
    run = tmp_path / "run"
    assert Trainer(config, run).train(progress=False, until_episode=1).episode == 1
    resumed = Trainer(config, run)
    assert resumed.counters.episode == 1
    assert resumed.train(progress=False).episode == 2
    export = export_run(resumed)
    manifest = json.loads((export["controller"] / "manifest.json").read_text())
    command = manifest["training"]["command"]
    for key, value in ABLATIONS[name].items():
        assert f"--set {key}={value}" in command
    reg = ["--registry", str(tmp_path / "registry")]
    _cli(["import", str(export["controller"]), "--kind", "controller", "--name", f"ball-{name}", *reg])
    if name == "rrt":  # the classical planner is published already: the controller composes with it
        _cli(["import", str(Path(__file__).resolve().parents[1] / "models" / "planner" / "rrt" / "1"),
              "--kind", "planner", "--name", "rrt", *reg])  # (the bundled one, into this test's registry)
        planner = "planner/rrt@1"
        bundled = Path(__file__).resolve().parents[1] / "models" / "planner" / "rrt" / "1" / "manifest.json"
        exported = json.loads((export["planner"] / "manifest.json").read_text())
        assert exported["config"] == json.loads(bundled.read_text())["config"]  # the run's planner, as it is
    else:
        _cli(["import", str(export["planner"]), "--kind", "planner", "--name", f"ball-{name}", *reg])
        planner = f"planner/ball-{name}"
    _cli(["compose", "--planner", planner, "--controller", f"controller/ball-{name}", "--name", f"ball-{name}", *reg])
    out = tmp_path / "eval.json"
    _cli(["eval", f"agent/ball-{name}", "--mazes", str(MAZES), "--episodes", "1", "--max-steps", "40",
          "--json", str(out), *reg])
    result = json.loads(out.read_text())
    assert result["episodes"] == 1 and 0.0 <= result["success_rate"] <= 1.0


_DEFAULT_RUN = """
import json, sys
sys.path.insert(0, {tests!r})
from pathlib import Path
from test_training_loop import _tiny_run, fingerprint
_tiny_run(Path({out!r}), pause_at=None)
print(json.dumps(fingerprint(Path({out!r}))))
"""


def test_the_default_config_records_and_trains_exactly_as_before(tmp_path: Path) -> None:
    """At their defaults the ablation fields leave no trace: the config records the keys it recorded before
    (the published ant planner's), and the tiny run of ``test_training_loop`` checkpoints to its reference (within
    its tolerance: float bits depend on the CPU)."""
    from dataclasses import fields

    from test_training_loop import fingerprint_mismatches, reference_for_this_cpu

    recorded = json.loads((Path(__file__).resolve().parents[1] / "models/planner/ant/4/manifest.json").read_text())
    config = recorded["training"]["config"]
    rebuilt = TrainConfig.from_dict(config).to_dict()
    assert {k: rebuilt[k] for k in config} == config
    assert set(rebuilt) == {f.name for f in fields(TrainConfig)} - {"subgoals", "planner_from", "planner_init",
                                                                    "margin", "controller_reach", "clearance",
                                                                    "miss_label", "miss_test"}
    done = subprocess.run([sys.executable, "-c", _DEFAULT_RUN.format(tests=str(Path(__file__).resolve().parent),
                                                                    out=str(tmp_path / "run"))],
                          capture_output=True, text=True, timeout=300,
                          env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")})
    assert done.returncode == 0, done.stderr[-2000:]
    got = json.loads(done.stdout.strip().splitlines()[-1])
    assert fingerprint_mismatches(got, reference_for_this_cpu()) == []

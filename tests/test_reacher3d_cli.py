"""``hide eval`` on reacher tasks (the mazes' JSON record) and the reacher's resumable joint training."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from hide.agents.reacher3d.tasks import generate_tasks, save_tasks
from hide.cli import app
from hide.composer import compose
from hide.reacher3d_layers import baseline_layers, publish
from hide.registry import Registry


@pytest.fixture(scope="module")
def reg(tmp_path_factory):
    reg = Registry(tmp_path_factory.mktemp("r3d") / "models")
    for (kind, name), layer in baseline_layers().items():
        publish(reg, kind, name, layer)
    assert compose(reg, "planner/shortest-path-3d", "controller/reacher3d-pd", name="sp3d").ok
    return reg


def hide(reg, *args):
    result = CliRunner().invoke(app, [*args, "--registry", str(reg.root)])
    assert "Traceback" not in result.output, result.output
    return result


def test_eval_on_a_task_file_writes_the_maze_record(reg, tmp_path):
    tasks = tmp_path / "tasks.json"
    save_tasks(tasks, generate_tasks(3, seed=11), {"command": "test"})
    out = tmp_path / "eval.json"
    result = hide(reg, "eval", "agent/sp3d", "--tasks", str(tasks), "--episodes", "2", "--json", str(out))
    assert result.exit_code == 0, result.output
    record = json.loads(out.read_text())
    for key in ("episodes", "successes", "success_rate", "success_ci95", "mean_steps_success", "causes", "records",
                "resolved", "seed", "max_steps", "body", "horizon"):
        assert key in record, key
    assert record["episodes"] == 2 and record["tasks"] == str(tasks) and record["max_steps"] == 300
    assert record["body"] == "reacher3" and [r["layout"] for r in record["records"]][0].startswith("s11-")


def test_eval_draws_tasks_from_the_seed_with_planner_and_controller(reg, tmp_path):
    out = tmp_path / "drawn.json"
    result = hide(reg, "eval", "--planner", "planner/direct-3d", "--controller", "controller/reacher3d-pd",
                  "--episodes", "2", "--seed", "5", "--json", str(out))
    assert result.exit_code == 0, result.output
    record = json.loads(out.read_text())
    assert record["tasks"] == "generated from seed 5" and record["episodes"] == 2
    assert [r["layout"] for r in record["records"]] == [t.name for t in generate_tasks(2, seed=5)]


def test_hide_train_reacher3d_refuses_an_unknown_key_without_a_traceback(tmp_path):
    result = CliRunner().invoke(app, ["train", "reacher3d", "--set", "colour=3", "--run-dir", str(tmp_path / "r")])
    assert result.exit_code == 2 and "unknown key 'colour'" in result.output and "Traceback" not in result.output
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("args, words", [
    (["agent/sp3d"], ("--tasks", "--episodes")),
    (["agent/sp3d", "--mazes", "agents/data/simple.maze"], ("3-D", "--tasks")),
    (["agent/sp3d", "--tasks", "nope.json"], ("no such file",)),
    (["agent/sp3d", "--tasks", "agents/data/simple.maze"], ("task file",)),
])
def test_eval_mistakes_get_one_clear_line(reg, args, words):
    result = hide(reg, "eval", *args)
    assert result.exit_code != 0
    for word in words:
        assert word in result.output, result.output


@pytest.mark.slow
def test_training_checkpoints_resumes_and_exports_layers_that_compose(tmp_path):
    from hide.artifact import load_artifact
    from hide.training.export import export_run
    from hide.training.reacher3d import Reacher3DTrainConfig, Reacher3DTrainer

    config = dict(eval_every=2, eval_episodes=1, pool_sets=1, warmup_transitions=50, episode_step_cap=60,
                  planner_batch=8, controller_batch=32)
    run = tmp_path / "run"
    trainer = Reacher3DTrainer(Reacher3DTrainConfig(episodes=2, **config), run)
    trainer.train(progress=False)
    assert (run / "checkpoint.json").is_file() and trainer.counters.episode == 2
    steps = trainer.counters.env_steps
    again = Reacher3DTrainer(Reacher3DTrainConfig(episodes=3, **config), run)
    assert again.counters.episode == 2 and again.counters.env_steps == steps  # resumed
    again.train(progress=False)
    assert again.counters.episode == 3 and [r["episode"] for r in again.counters.history] == [2, 3]
    assert again.config.train_command() == ("hide train reacher3d --seed 0 --episodes 3 --set controller_batch=32 "
                                            "--set episode_step_cap=60 --set eval_episodes=1 --set eval_every=2 "
                                            "--set planner_batch=8 --set pool_sets=1 --set warmup_transitions=50")
    exported = export_run(again)
    reg = Registry(tmp_path / "reg")
    for kind in ("planner", "controller"):
        art = load_artifact(exported[kind])
        reg.publish(kind, "reacher3d", art.tensors, art.manifest)
    assert compose(reg, "planner/reacher3d", "controller/reacher3d").ok


def test_kept_snapshots_are_scored_on_validation_and_the_best_is_selected(tmp_path):
    """``--keep-snapshots`` exports the layers at every evaluation; ``scripts/select_snapshot.py`` scores each on
    validation tasks, resumes its record, picks the most successes (ties: the latest) and refuses a test set."""
    import importlib.util
    import shutil
    from pathlib import Path

    from hide.training.reacher3d import Reacher3DTrainConfig, Reacher3DTrainer

    spec = importlib.util.spec_from_file_location(
        "select_snapshot", Path(__file__).resolve().parents[1] / "scripts" / "select_snapshot.py")
    select = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(select)

    config = Reacher3DTrainConfig(episodes=6, eval_every=2, eval_episodes=1, pool_sets=1, warmup_transitions=50,
                                  episode_step_cap=40, planner_batch=8, controller_batch=32)
    run = tmp_path / "run"
    trainer = Reacher3DTrainer(config, run)
    trainer.keep_snapshots = True
    trainer.train(progress=False, until_episode=4)
    kept = select.kept_snapshots(run, 0)
    assert [e for e, _ in kept] == [2, 4]
    assert select.kept_snapshots(run, 3) == kept[1:]
    # A run paused between evaluations: its final export is the last snapshot.
    from hide.training.export import export_run

    export_run(trainer)
    assert select.kept_snapshots(run, 0) == kept  # episode 4 was evaluated: its kept copy stands
    trainer.train(progress=False, until_episode=5)
    export_run(trainer)
    assert [e for e, _ in select.kept_snapshots(run, 0)] == [2, 4, 5]
    assert select.kept_snapshots(run, 5) == [(5, run / "export")]
    shutil.rmtree(run / "export")
    # The snapshots differ: training went on between them.
    a, b = ((d / "controller" / "manifest.json").read_text() for _, d in kept)
    assert json.loads(a)["sha256"] != json.loads(b)["sha256"]

    assert select.choose({2: {"successes": 3}, 4: {"successes": 3}, 6: {"successes": 1}}) == 4
    assert select.choose({2: {"successes": 5}, 4: {"successes": 3}}) == 2

    validation = tmp_path / "validation" / "tasks.json"
    validation.parent.mkdir()
    save_tasks(validation, generate_tasks(2, seed=7), {"command": "test"})
    out = tmp_path / "selection.json"
    args = [str(run), "--tasks", str(validation), "--episodes", "2", "--max-steps", "40", "--json", str(out)]
    assert select.main(args) == 0
    record = json.loads(out.read_text())
    assert set(record["scores"]) == {"2", "4"} and record["episodes"] == 2
    chosen = record["chosen_episode"]
    assert chosen == select.choose({int(e): s for e, s in record["scores"].items()})
    selected = run / "selected"
    chosen_dir = dict(kept)[chosen]
    for kind in ("planner", "controller"):
        assert (selected / kind / "manifest.json").read_bytes() == (chosen_dir / kind / "manifest.json").read_bytes()
    # Resumed: a scored snapshot is not evaluated again (its recorded score is kept as written).
    record["scores"]["2"]["successes"] = 99
    out.write_text(json.dumps(record))
    assert select.main(args) == 0
    assert json.loads(out.read_text())["chosen_episode"] == 2
    # A test set is refused.
    test_file = tmp_path / "tasks.json"
    save_tasks(test_file, generate_tasks(1, seed=8), {"command": "test"})
    assert select.main([str(run), "--tasks", str(test_file), "--json", str(tmp_path / "x.json")]) == 2

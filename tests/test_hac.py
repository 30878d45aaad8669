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

from hide_registry.hac import TrainConfig, Trainer

TINY = dict(episodes=4, controller_updates=4, planner_updates=2, controller_batch=64, planner_batch=32,
            warmup_transitions=50, eval_every=2, eval_episodes=1, episode_step_cap=200, horizon=10,
            controller_buffer=20_000, planner_buffer=5_000)


def test_tiny_training_run_checkpoints_and_resumes(tmp_path: Path) -> None:
    config = TrainConfig(body="ball", maze="complex", seed=3, **TINY)
    trainer = Trainer(config, tmp_path)
    counters = trainer.train(progress=False)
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
    # ... and refuses to mix runs made with another configuration.
    with pytest.raises(ValueError, match="another config"):
        Trainer(TrainConfig(body="ball", maze="complex", seed=4, **TINY), tmp_path)


def test_killed_training_resumes_from_last_checkpoint(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    cmd = [sys.executable, "-m", "hide_registry.cli", "train", "ball", "--seed", "1", "--run-dir", str(run_dir),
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

    from hide_registry.cli import app
    from hide_registry.training_export import export_run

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
    assert set(record["summary"]) == {"complex/training", "simple/training"}
    assert record["runs"][0]["sets"]["complex/training"]["episodes"] == 1
    assert out.with_name("tiny-curve.png").stat().st_size > 1000
    result = runner.invoke(app, ["window-figures", str(tmp_path / "run"), "--out", str(tmp_path / "res" / "w")])
    assert result.exit_code == 0, result.output
    figures = json.loads((tmp_path / "res" / "w.json").read_text())
    assert figures["over_training"]["episodes"] == [2, 4]  # one planner snapshot per evaluation
    for sigma_row, sigma_col in figures["across_layouts"].values():
        assert 0 < sigma_row and 0 < sigma_col

"""The shared training loop: bit-identical results, Ctrl-C / SIGTERM checkpoints, progress line, logs, --set."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from hide.cli.train import parse_overrides
from hide.configs import config_from_dict, parse_value
from hide.controllers.ddpg import DDPGConfig
from hide.training.export import train_command
from hide.training.hac import TrainConfig, Trainer
from hide.training.progress import ProgressLine, fit_parts, format_duration
from hide.training.push_training import PushTrainConfig

TINY = dict(episodes=6, controller_updates=4, planner_updates=2, controller_batch=64, planner_batch=32,
            warmup_transitions=50, eval_every=3, eval_episodes=1, episode_step_cap=200, horizon=10,
            controller_buffer=20_000, planner_buffer=5_000, rehearsal_every=4)

PINNED = {
    "AVX512": "ce77b4d8f754c88741dfb83adeccf1ac59f7b7352bf27f70087126a89d5a8d21",
    "AVX2": "671138de6e4e87966646b500b5cd46e220cd2c3cb90101421b7c57cdf7337d9f",
}
"""sha256 of the final checkpoint tensors of :func:`_tiny_run` as the hand-written loop wrote them before the
shared one replaced it (commit 531d374), torch 2.13.0 CPU, by the kernels torch picks for the CPU
(``torch.backends.cpu.get_cpu_capability()``): float reductions round differently with AVX2 and AVX-512.
The AVX2 digest was computed on 2026-12-18 by running commit 531d374's own ``Trainer`` on an AMD EPYC
(AVX2, no AVX-512). The other was pinned on an earlier machine whose capability was not recorded; it is not
the AVX2 one, so it is filed under AVX512."""
ADDED_SINCE = ("planner_replay/data.reached",)
"""Checkpoint tensors added after the digest was pinned (the reachability labels, all 0/1/NaN of a run without a
learned reachability map); left out of the digest, which still covers every tensor that existed then."""


def _digest(run_dir: Path) -> str:
    state = json.loads((run_dir / "checkpoint.json").read_text())
    tensors = load_file(str(run_dir / state["weights"]))
    h = hashlib.sha256()
    for key in sorted(k for k in tensors if k not in ADDED_SINCE):
        h.update(key.encode())
        h.update(tensors[key].contiguous().numpy().tobytes())
    return h.hexdigest()


def _tiny_run(run_dir: Path, pause_at: int | None) -> Trainer:
    config = TrainConfig(body="ball", maze="complex", seed=11, **TINY)
    if pause_at:
        Trainer(config, run_dir).train(progress=False, until_episode=pause_at)
    trainer = Trainer(config, run_dir)
    trainer.train(progress=False)
    return trainer


_BIT_RUNS = """
import json, sys
from pathlib import Path
sys.path.insert(0, {tests!r})
from test_training_loop import _digest, _tiny_run
out = Path({out!r})
paused, straight = _tiny_run(out / "paused", pause_at=2), _tiny_run(out / "straight", pause_at=None)
print(json.dumps({{"episodes": [paused.counters.episode, straight.counters.episode],
                  "rehearsals": paused.counters.rehearsal_episodes,
                  "digests": [_digest(out / "paused"), _digest(out / "straight")]}}))
"""


def test_the_shared_loop_reproduces_the_old_loop_bit_for_bit(tmp_path: Path) -> None:
    """Paused and resumed at episode 2 or run straight through: the same bits, and (same torch build)
    the bits the pre-refactor loop wrote. In a fresh interpreter: MKL's float reductions depend on how
    memory happens to be aligned, so bits also depend on what earlier tests in this process allocated."""
    script = _BIT_RUNS.format(tests=str(Path(__file__).resolve().parent), out=str(tmp_path))
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600,
                          env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")})
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result["episodes"] == [6, 6] and result["rehearsals"] == 1
    assert result["digests"][0] == result["digests"][1]
    if torch.__version__.split("+")[0] != "2.13.0":
        pytest.skip(f"the pinned digest was computed with torch 2.13.0, this is {torch.__version__}")
    capability = torch.backends.cpu.get_cpu_capability()
    if capability not in PINNED:
        pytest.skip(f"no digest pinned for CPU capability {capability} (pinned: {', '.join(PINNED)})")
    assert result["digests"][0] == PINNED[capability]


def test_resume_keeps_the_elapsed_time(tmp_path: Path) -> None:
    config = TrainConfig(body="ball", maze="complex", seed=2, **{**TINY, "episodes": 3})
    first = Trainer(config, tmp_path).train(progress=False, until_episode=2)
    resumed = Trainer(config, tmp_path)
    assert resumed.counters.wall_clock_s == pytest.approx(first.wall_clock_s)
    final = resumed.train(progress=False)
    assert final.wall_clock_s > first.wall_clock_s


def _start_cli_run(run_dir: Path) -> subprocess.Popen[str]:
    sets = {**TINY, "episodes": 100_000, "eval_every": 100_000, "checkpoint_every_s": 0.2, "rehearsal_every": 0}
    cmd = [sys.executable, "-m", "hide.cli", "train", "ball", "--seed", "1", "--run-dir", str(run_dir),
           "--no-progress", "--episodes", "100000", *[f"--set={k}={v}" for k, v in sets.items() if k != "episodes"]]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "MUJOCO_GL": "egl"})
    deadline = time.monotonic() + 120
    while not (run_dir / "checkpoint.json").exists():  # the loop runs (its signal handlers are in place)
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.1)
    return proc


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_writes_a_checkpoint_says_so_and_resumes(tmp_path: Path, sig: signal.Signals) -> None:
    run_dir = tmp_path / "run"
    proc = _start_cli_run(run_dir)
    time.sleep(0.5)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, (out, err)
    assert "Traceback" not in err
    episode = json.loads((run_dir / "checkpoint.json").read_text())["counters"]["episode"]
    assert f"{sig.name}: checkpoint written at episode {episode} in {run_dir}" in err
    assert episode >= 1
    trainer = Trainer(TrainConfig.from_dict(json.loads((run_dir / "checkpoint.json").read_text())["config"]),
                      run_dir)
    assert trainer.counters.episode == episode


def test_progress_line_fits_80_columns_with_an_eta() -> None:
    line = ProgressLine("ball/complex s0", enabled=False)
    metrics = ["1,234,567 steps", "success 41%", "reach 72%"]
    text = line.render(123, 3000, 4000.0, 3600 * 5.5, metrics, width=80)
    assert len(text) <= 79 and text.startswith("ball/complex s0  ep 123/3000")
    assert "ETA 5h30m" in text and "elapsed 1h06m" in text
    narrow = line.render(123, 3000, 4000.0, 90.0, metrics, width=40)
    assert len(narrow) <= 39 and "ep 123/3000" in narrow and "ETA 1m30s" in narrow
    assert fit_parts([(0, "a" * 10), (5, "b")], 5) == ""
    assert [format_duration(s) for s in (5, 65, 7260)] == ["5s", "1m05s", "2h01m"]


def test_tensorboard_events_beside_progress_csv_only_when_installed(tmp_path: Path) -> None:
    pytest.importorskip("tensorboard")
    config = TrainConfig(body="ball", maze="complex", seed=4, **{**TINY, "episodes": 3, "rehearsal_every": 0})
    Trainer(config, tmp_path / "tb").train(progress=False)
    assert (tmp_path / "tb" / "progress.csv").exists()
    assert list((tmp_path / "tb" / "tensorboard").glob("events.out.tfevents.*"))
    without = Trainer(config, tmp_path / "none")
    without.tensorboard.available = False  # as without the package
    without.train(progress=False)
    assert (tmp_path / "none" / "progress.csv").exists() and not (tmp_path / "none" / "tensorboard").exists()


def test_set_is_typed_and_reaches_every_learner_knob(tmp_path: Path) -> None:
    parsed = parse_overrides(["flip_ends_episode=yes", "planner-updates=7", "controller.lr_actor=3e-4",
                              "controller.critic_hidden=64,64", "planner.lr=2e-4", "window=fixed5"], TrainConfig)
    assert parsed == {"flip_ends_episode": True, "planner_updates": 7, "window": "fixed5",
                      "controller_learner": {"lr_actor": 3e-4, "critic_hidden": [64, 64]},
                      "planner_learner": {"lr": 2e-4}}
    for bad, why in (("flip_ends_episode=ture", "not a bool"), ("horizon=1.5", "not an integer"),
                     ("controller.nosuch=1", "no field 'nosuch'"), ("nosuch=1", "unknown key"),
                     ("planner.window_loss=both", "cannot be set here"), ("horizon", "expected key=value"),
                     ("controller.target_init=copies", "not one of independent, copy")):
        with pytest.raises(ValueError, match=why):
            TrainConfig(**parse_overrides([bad], TrainConfig))
    config = TrainConfig(body="ball", seed=1, **parsed, **{k: v for k, v in TINY.items() if k != "planner_updates"})
    trainer = Trainer(config, tmp_path / "never-created")
    assert trainer.controller_learner.config.lr_actor == 3e-4
    assert trainer.controller_learner.config.critic_hidden == (64, 64)
    assert trainer.planner_learner.config.lr == 2e-4 and trainer.planner_learner.config.window_loss == "both"
    assert not (tmp_path / "never-created").exists()  # building a trainer writes nothing
    assert "--set controller.lr_actor=0.0003 --set controller.critic_hidden=64,64" in train_command(config)
    assert TrainConfig.from_dict(json.loads(json.dumps(config.to_dict()))) == config
    arm = parse_overrides(["controller.tau=0.01", "hidden=64,64"], PushTrainConfig)
    assert PushTrainConfig(**arm).learner_config().tau == 0.01 and PushTrainConfig(**arm).hidden == (64, 64)
    with pytest.raises(ValueError, match="unknown prefix"):
        parse_overrides(["planner.lr=1"], PushTrainConfig)


def test_config_from_dict_rejects_unknown_keys_and_restores_tuples() -> None:
    config = config_from_dict(DDPGConfig, {"critic_hidden": [32, 32]})
    assert config.critic_hidden == (32, 32)
    with pytest.raises(ValueError, match=r"DDPGConfig: unknown keys \['lr'\]"):
        DDPGConfig.from_dict({"lr": 1.0})
    assert parse_value(int | None, "none") is None and parse_value(tuple[int, ...], "") == ()


def test_bad_input_gives_a_clear_error_and_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from typer.testing import CliRunner

    from hide.cli import app

    monkeypatch.setitem(sys.modules, "robosuite", None)  # as without the arm extra: the import fails
    for args, message in ((["ball", "--maze", "doesnotexist"], "unknown maze 'doesnotexist'"),
                          (["ball", "--set", "eval_every=often"], "'often' is not an integer"),
                          (["snake"], "unknown body 'snake'"),
                          (["arm"], "pip install 'hide[arm]'")):
        result = CliRunner().invoke(app, ["train", *args, "--run-dir", str(tmp_path / "run")])
        assert result.exit_code == 2, result.output
        assert message in result.output and "Traceback" not in result.output
        assert result.exception is None or isinstance(result.exception, SystemExit)
        assert not (tmp_path / "run").exists()

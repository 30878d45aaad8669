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

REFERENCE = Path(__file__).resolve().parent / "data" / "tiny_run_reference.json"
"""Per-tensor fingerprints (shape, dtype, sum, sum of magnitudes, L2 norm) of the final checkpoint of
:func:`_tiny_run`, torch 2.13.0 CPU, and the :func:`float_canary` of the machine that wrote them (an AMD EPYC,
AVX-512, where the run is bit-identical to the hand-written loop of commit 531d374 that the shared loop
replaced; :func:`test_the_shared_loop_matches_the_old_loop_rederived_here` checks that on any machine).

Six episodes of training amplify float differences: on the reference machine, MKL's reproducible mode
(``MKL_CBWR=COMPATIBLE``) moves these fingerprints by up to 2.8 % and SSE4.2 kernels by up to 0.2 %, while forcing
ATen's AVX2 kernels or MKL's AVX2 path changes no bit. So the reference is compared only where the canary says the
float path is the reference machine's, and there within :data:`RTOL`; elsewhere the test says so and skips."""
RTOL = 1e-4
"""Relative to each tensor's magnitude: one changed update, seed or episode moves them by far more."""


def float_canary() -> str:
    """sha256 of a few Adam steps of a small MLP and of a planner-like convolution stack (torch), and a matrix
    product (numpy's BLAS), on fixed data: the same bits on two machines iff the kernels the tiny run uses
    agree. In a fresh interpreter (:func:`machine_canary`): MKL's bits also depend on how memory is aligned."""
    import numpy as np

    with torch.random.fork_rng():
        torch.manual_seed(0)
        mlp = torch.nn.Sequential(torch.nn.Linear(32, 64), torch.nn.ReLU(), torch.nn.Linear(64, 64),
                                  torch.nn.ReLU(), torch.nn.Linear(64, 4))
        conv = torch.nn.Sequential(torch.nn.Conv2d(1, 16, 3, padding=1), torch.nn.ReLU(),
                                   torch.nn.Conv2d(16, 1, 3, padding=1))
        x, y = torch.randn(256, 32), torch.randn(256, 4)
        grid, target = torch.randn(8, 1, 24, 24), torch.randn(8, 1, 24, 24)
        nets = torch.nn.ModuleList([mlp, conv])
        opt = torch.optim.Adam(nets.parameters(), lr=1e-3)
        for _ in range(20):
            opt.zero_grad()
            loss = torch.nn.functional.mse_loss(mlp(x), y) + torch.nn.functional.mse_loss(conv(grid), target)
            loss.backward()
            opt.step()
        net = nets
    rng = np.random.default_rng(0)
    h = hashlib.sha256()
    for p in net.parameters():
        h.update(p.detach().numpy().tobytes())
    h.update((rng.standard_normal((256, 64)) @ rng.standard_normal((64, 64))).tobytes())
    return h.hexdigest()


def machine_canary() -> str:
    """:func:`float_canary` of this machine, computed in a fresh interpreter."""
    done = subprocess.run([sys.executable, "-c", "import sys; sys.path.insert(0, sys.argv[1]); from test_training_loop "
                           "import float_canary; print(float_canary())", str(Path(__file__).resolve().parent)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout.strip().splitlines()[-1]


def reference_for_this_cpu() -> dict[str, dict]:
    """The reference fingerprints, or a skip if this machine's float canary is not the reference machine's."""
    data = json.loads(REFERENCE.read_text())
    if torch.__version__.split("+")[0] != "2.13.0":
        pytest.skip(f"the reference was computed with torch 2.13.0, this is {torch.__version__}")
    canary = machine_canary()
    if canary != data["canary"]:
        pytest.skip("this CPU's float kernels differ from the reference machine's (float canary "
                    f"{canary[:12]} against {data['canary'][:12]}); the slow "
                    "test_the_shared_loop_matches_the_old_loop_rederived_here checks the old loop on this machine")
    return data["tensors"]
OLD_LOOP = "531d374"
"""The commit whose hand-written training loop the shared one replaced."""
OLD_PACKAGE = "hide_registry"
"""Its top-level package (before the one-namespace codemod), imported from its own extracted tree."""
ADDED_SINCE = ("planner_replay/data.reached",)
"""Checkpoint tensors added after the old loop (the reachability labels, all 0/1/NaN of a run without a
learned reachability map); left out of the digest compared with the old loop."""


def _checkpoint_tensors(run_dir: Path) -> dict[str, torch.Tensor]:
    state = json.loads((run_dir / "checkpoint.json").read_text())
    return load_file(str(run_dir / state["weights"]))


def _digest(run_dir: Path) -> str:
    """sha256 over the checkpoint's tensors (bit-exact: for runs on one machine)."""
    tensors = _checkpoint_tensors(run_dir)
    h = hashlib.sha256()
    for key in sorted(k for k in tensors if k not in ADDED_SINCE):
        h.update(key.encode())
        h.update(tensors[key].contiguous().numpy().tobytes())
    return h.hexdigest()


def fingerprint(run_dir: Path) -> dict[str, dict]:
    """Per tensor: shape, dtype, and float64 sum, sum of magnitudes and L2 norm (NaN counted as 0)."""
    out = {}
    for key, tensor in sorted(_checkpoint_tensors(run_dir).items()):
        values = tensor.double().nan_to_num(0.0)
        out[key] = {"shape": list(tensor.shape), "dtype": str(tensor.dtype).removeprefix("torch."),
                    "sum": values.sum().item(), "abs": values.abs().sum().item(), "norm": values.norm().item()}
    return out


def fingerprint_mismatches(got: dict[str, dict], want: dict[str, dict], rtol: float = RTOL) -> list[str]:
    """What differs beyond ``rtol``: missing or extra tensors, shapes, dtypes, and sums / norms (each relative
    to the reference tensor's magnitude; integer tensors exactly)."""
    problems = [f"{key}: missing" for key in sorted(set(want) - set(got))]
    problems += [f"{key}: not in the reference" for key in sorted(set(got) - set(want))]
    for key in sorted(set(got) & set(want)):
        g, w = got[key], want[key]
        if (g["shape"], g["dtype"]) != (w["shape"], w["dtype"]):
            problems.append(f"{key}: {g['dtype']}{g['shape']} against {w['dtype']}{w['shape']}")
            continue
        floating = w["dtype"].startswith(("float", "bfloat"))
        for stat, scale in (("sum", w["abs"]), ("abs", w["abs"]), ("norm", w["norm"])):
            if abs(g[stat] - w[stat]) > (rtol * max(scale, 1e-12) if floating else 0.0):
                problems.append(f"{key}.{stat}: {g[stat]!r} against {w[stat]!r}")
    return problems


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
    """Paused and resumed at episode 2 or run straight through: the same bits (on any CPU); and the old loop's
    result (:data:`REFERENCE`) within :data:`RTOL` where the float kernels are the reference machine's. In a fresh
    interpreter: MKL's float reductions depend on how memory happens to be aligned, so bits also depend on what
    earlier tests in this process allocated."""
    script = _BIT_RUNS.format(tests=str(Path(__file__).resolve().parent), out=str(tmp_path))
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600,
                          env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")})
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result["episodes"] == [6, 6] and result["rehearsals"] == 1
    assert result["digests"][0] == result["digests"][1]
    assert fingerprint(tmp_path / "paused") == fingerprint(tmp_path / "straight")
    reference = reference_for_this_cpu()
    assert fingerprint_mismatches(fingerprint(tmp_path / "straight"), reference) == []


def test_the_fingerprint_comparison_catches_a_changed_run(tmp_path: Path) -> None:
    """The tolerance is not a blanket: another seed's run, or one tensor off by 1e-3, is reported."""
    reference = json.loads(REFERENCE.read_text())["tensors"]
    nudged = {key: dict(stats) for key, stats in reference.items()}
    key = next(k for k, v in nudged.items() if v["dtype"] == "float32" and v["abs"] > 0)
    nudged[key]["sum"] += 1e-3 * nudged[key]["abs"]
    assert fingerprint_mismatches(nudged, reference) == [f"{key}.sum: {nudged[key]['sum']!r} against "
                                                         f"{reference[key]['sum']!r}"]
    shrunk = dict(reference)
    del shrunk[key]
    assert fingerprint_mismatches(shrunk, reference) == [f"{key}: missing"]
    config = TrainConfig(body="ball", maze="complex", seed=12, **{**TINY, "episodes": 2})
    Trainer(config, tmp_path).train(progress=False)
    assert fingerprint_mismatches(fingerprint(tmp_path), reference)


_OLD_RUN = """
import hashlib, json, sys
sys.path.insert(0, {old!r})
from pathlib import Path
from importlib import import_module
from safetensors.torch import load_file
hac = import_module({package!r} + ".hac")
TrainConfig, Trainer = hac.TrainConfig, hac.Trainer
out = Path({out!r})
Trainer(TrainConfig(body="ball", maze="complex", seed=11, **{tiny!r}), out).train(progress=False)
state = json.loads((out / "checkpoint.json").read_text())
tensors = load_file(str(out / state["weights"]))
h = hashlib.sha256()
for key in sorted(tensors):
    h.update(key.encode())
    h.update(tensors[key].contiguous().numpy().tobytes())
print(h.hexdigest())
"""


@pytest.mark.slow
def test_the_shared_loop_matches_the_old_loop_rederived_here(tmp_path: Path) -> None:
    """Bit for bit on this machine: the hand-written loop of :data:`OLD_LOOP` (from git, in a fresh
    interpreter) and the shared loop write the same checkpoint tensors. Needs the checkout's git history."""
    repo = Path(__file__).resolve().parents[1]
    old = tmp_path / "old"
    old.mkdir()
    archive = subprocess.run(["git", "-C", str(repo), "archive", OLD_LOOP, "hide_registry", "agents", "planners",
                              "controllers"], capture_output=True, timeout=120)
    if archive.returncode != 0:
        pytest.skip(f"commit {OLD_LOOP} is not in this checkout's git history: {archive.stderr.decode()[:200]}")
    subprocess.run(["tar", "-x", "-C", str(old)], input=archive.stdout, check=True, timeout=120)
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    ran = subprocess.run([sys.executable, "-c", _OLD_RUN.format(old=str(old), out=str(tmp_path / "old-run"),
                                                                 tiny=TINY, package=OLD_PACKAGE)],
                         capture_output=True, text=True, timeout=600, env=env, cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr[-2000:]
    new = subprocess.run([sys.executable, "-c", _DIGEST_RUN.format(tests=str(Path(__file__).resolve().parent),
                                                                   out=str(tmp_path / "new-run"))],
                         capture_output=True, text=True, timeout=600, env=env)
    assert new.returncode == 0, new.stderr[-2000:]
    assert json.loads(new.stdout.strip().splitlines()[-1]) == ran.stdout.strip().splitlines()[-1]


_DIGEST_RUN = """
import json, sys
sys.path.insert(0, {tests!r})
from pathlib import Path
from test_training_loop import _digest, _tiny_run
_tiny_run(Path({out!r}), pause_at=None)
print(json.dumps(_digest(Path({out!r}))))
"""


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


def test_a_short_cli_run_still_logs_rows_to_plot(tmp_path: Path) -> None:
    """``hide train --episodes N`` with N below 10 × ``eval_every`` evaluates every N // 10 episodes (≥ 1), so its
    progress.csv has a row per evaluation to plot; an explicit ``--set eval_every`` wins."""
    from typer.testing import CliRunner

    from hide.cli import app

    sets = {k: v for k, v in TINY.items() if k not in ("episodes", "eval_every")}
    args = ["train", "ball", "--seed", "3", "--no-progress", *[f"--set={k}={v}" for k, v in sets.items()]]
    short = CliRunner().invoke(app, [*args, "--run-dir", str(tmp_path / "short"), "--episodes", "4"])
    assert short.exit_code == 0, short.output
    assert len((tmp_path / "short" / "progress.csv").read_text().splitlines()) == 1 + 4  # header + every episode
    assert json.loads((tmp_path / "short" / "checkpoint.json").read_text())["config"]["eval_every"] == 1
    pinned = CliRunner().invoke(app, [*args, "--run-dir", str(tmp_path / "pinned"), "--episodes", "4",
                                      "--set", "eval_every=2"])
    assert pinned.exit_code == 0, pinned.output
    assert len((tmp_path / "pinned" / "progress.csv").read_text().splitlines()) == 1 + 2

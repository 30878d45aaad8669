"""``hide sweep``: cells with stable ids, records kept as each cell finishes, a killed sweep resumes with its
finished cells untouched, a failed cell does not stop the others, and a sweep on a local Ray gives exactly the
sequential results (the same exported tensors, the same evaluation episodes) with one thread per task."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hide.server.testing import make_tiny_registry
from hide.sweep import Cell, Sweep, SweepError, eval_cells, train_cells

MAZES = Path(__file__).resolve().parents[1] / "agents" / "data" / "complex-random.maze"
TINY = dict(controller_updates=4, planner_updates=2, controller_batch=64, planner_batch=32, warmup_transitions=50,
            eval_every=2, eval_episodes=1, episode_step_cap=200, horizon=10, controller_buffer=20_000,
            planner_buffer=5_000, episodes=3)


@pytest.fixture(scope="module")
def registry(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("sweep") / "registry"
    make_tiny_registry(root)
    return root


def test_cells_have_stable_distinct_ids(tmp_path: Path) -> None:
    cells = eval_cells(["agent/ball-ball@1", "agent/ball-ant@2"], [MAZES], [0, 1], episodes=2, max_steps=50)
    assert [c.params["agent"] for c in cells] == ["agent/ball-ball@1"] * 2 + ["agent/ball-ant@2"] * 2
    again = eval_cells(["agent/ball-ball@1", "agent/ball-ant@2"], [MAZES], [0, 1], episodes=2, max_steps=50)
    assert [c.id for c in cells] == [c.id for c in again] and len({c.id for c in cells}) == 4
    assert cells[0].id.startswith("eval-agent_ball-ball-v1-complex-random-s0-")
    other = eval_cells(["agent/ball-ball@1"], [MAZES], [0], episodes=3, max_steps=50)[0]
    assert other.id != cells[0].id  # every parameter is in the digest
    with pytest.raises(ValueError, match="duplicate"):
        Sweep([cells[0], cells[0]], tmp_path)
    with pytest.raises(ValueError, match="seed"):
        train_cells("ball", "complex", [0, 1], {}, run_dir=str(tmp_path / "one-folder"))


FLAT_TINY = dict(episodes=4, controller_updates=4, planner_updates=4, controller_batch=64, planner_batch=16,
                 warmup_transitions=20, eval_every=2, eval_episodes=1, episode_step_cap=150, horizon=8,
                 controller_buffer=20_000, planner_buffer=5_000)


def test_train_cells_name_their_method(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    hide_cell, = train_cells("ball", "complex", [0], {})
    assert "method" not in hide_cell.params and hide_cell.id.startswith("train-ball-complex-s0-")
    assert hide_cell.params["run_dir"] == str(tmp_path / "runs" / "ball-complex-s0")  # hide train's folder
    hac, hiro = (train_cells("ant", "simple", [1], {}, method=m)[0] for m in ("hac", "hiro"))
    assert hac.id.startswith("train-hac-ant-simple-s1-") and hiro.id.startswith("train-hiro-ant-simple-s1-")
    assert hac.params["run_dir"] == str(tmp_path / "runs" / "hac-ant-simple-s1")
    with pytest.raises(ValueError, match="unknown method 'ppo'"):
        train_cells("ball", "complex", [0], {}, method="ppo")


def test_sweep_trains_the_flat_baselines(tmp_path: Path) -> None:
    """``--method hac`` / ``hiro``: each cell trains and exports with the baseline's own trainer; a second run
    of the sweep finds both records and trains nothing."""
    from typer.testing import CliRunner

    from hide.cli import app

    cells = [c for m in ("hac", "hiro")
             for c in train_cells("ball", "complex", [0], FLAT_TINY, str(tmp_path / "{method}-s{seed}"), method=m)]
    records = Sweep(cells, tmp_path / "out").run()
    for record, method in zip(records, ("hac", "hiro"), strict=True):
        result = record["result"]
        assert result["episodes"] == 4 and set(result["tensors_sha256"]) == {"planner", "controller"}
        manifest = json.loads((tmp_path / f"{method}-s0" / "export" / "planner" / "manifest.json").read_text())
        assert manifest["training"]["config"]["method"] == method
    assert records[0]["result"]["tensors_sha256"] != records[1]["result"]["tensors_sha256"]
    lines: list[str] = []
    assert Sweep(cells, tmp_path / "out").run(progress=lines.append) == records
    assert not [line for line in lines if line.startswith("[1/")]   # nothing ran again
    bad = CliRunner().invoke(app, ["sweep", "train", "ball", "--out", str(tmp_path / "x"), "--seed", "0",
                                   "--method", "ppo"])
    assert bad.exit_code == 2 and "unknown method 'ppo'" in bad.output
    bad = CliRunner().invoke(app, ["sweep", "train", "ball", "--out", str(tmp_path / "x"), "--seed", "0",
                                   "--method", "hac", "--set", "planner_init=planner/ball@6"])
    assert bad.exit_code == 2 and "planner_init" in bad.output   # a HiDe field is no HAC override


def test_failed_cell_does_not_stop_the_others(tmp_path: Path, registry: Path) -> None:
    good = eval_cells(["agent/ball-ball@1"], [MAZES], [0], episodes=1, max_steps=30, registry=registry)
    bad = Cell("eval", dict(good[0].params, agent="agent/nothing-here@1"))
    sweep = Sweep([bad, *good], tmp_path / "out")
    lines: list[str] = []
    with pytest.raises(SweepError) as err:
        sweep.run(progress=lines.append)
    assert [cid for cid, _ in err.value.failures] == [bad.id] and "not found" in err.value.failures[0][1]
    assert sweep.done(good[0]) is not None and sweep.done(bad) is None
    assert any(line.startswith("[failed]") for line in lines) and any(line.startswith("[1/2]") for line in lines)


def _hide(*args: str) -> list[str]:
    return [sys.executable, "-c", "from hide.cli import main; main()", *args]


@pytest.mark.slow
def test_killed_sweep_resumes_keeping_finished_cells(tmp_path: Path, registry: Path) -> None:
    out = tmp_path / "sweep"
    args = ["sweep", "eval", "--out", str(out), "--agent", "agent/ball-ball", "--mazes", str(MAZES),
            "--registry", str(registry), "--episodes", "3", "--max-steps", "300",
            *[a for s in range(6) for a in ("--seed", str(s))]]
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    proc = subprocess.Popen(_hide(*args), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not list((out / "cells").glob("*.json")):
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    kept = {p.name: p.read_bytes() for p in (out / "cells").glob("*.json")}
    assert 1 <= len(kept) < 6 and not (out / "sweep.json").exists()
    assert not [p for p in (out / "cells").iterdir() if p.name.startswith(".")]  # atomic writes only
    rerun = subprocess.run(_hide(*args), env=env, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert f"6 cells, {len(kept)} done already, {6 - len(kept)} to run" in rerun.stderr
    assert {p.name: p.read_bytes() for p in (out / "cells").glob("*.json") if p.name in kept} == kept
    summary = json.loads((out / "sweep.json").read_text())
    assert [r["cell"]["params"]["seed"] for r in summary["records"]] == list(range(6))
    assert all(r["result"]["episodes"] == 3 for r in summary["records"])


@pytest.mark.slow
def test_ray_sweep_equals_sequential(tmp_path: Path, registry: Path) -> None:
    pytest.importorskip("ray", reason="the ray extra (pip install 'hide[ray]')")
    results = {}
    for backend in ("sequential", "ray"):
        cells = [*train_cells("ball", "complex", [0, 1], TINY, run_dir=str(tmp_path / backend / "ball-s{seed}")),
                 *eval_cells(["agent/ball-ball@1"], [MAZES], [0, 1], episodes=2, max_steps=150, registry=registry)]
        lines: list[str] = []
        records = Sweep(cells, tmp_path / f"out-{backend}").run(backend, num_cpus=2, progress=lines.append)
        assert len([line for line in lines if line.startswith("[")]) == 4  # progress: one line per finished cell
        assert all(r["timing"]["torch_threads"] == 1 for r in records)
        pids = {r["timing"]["pid"] for r in records}
        assert (pids == {os.getpid()}) if backend == "sequential" else (os.getpid() not in pids)
        results[backend] = [json.dumps(r["result"], sort_keys=True) for r in records]
    assert results["ray"] == results["sequential"]  # byte-identical: the same tensors, the same episodes
    train = [json.loads(r) for r in results["ray"][:2]]
    assert train[0]["tensors_sha256"] != train[1]["tensors_sha256"] and all(t["episodes"] == 3 for t in train)


@pytest.mark.slow
def test_a_sweep_on_processes_equals_sequential(tmp_path: Path, registry: Path) -> None:
    """Seeds as single-threaded processes side by side (one per core) give the sequential sweep's bytes."""
    results = {}
    for backend in ("sequential", "processes"):
        cells = [*train_cells("ball", "complex", [0, 1], TINY, run_dir=str(tmp_path / backend / "ball-s{seed}")),
                 *eval_cells(["agent/ball-ball@1"], [MAZES], [0], episodes=2, max_steps=150, registry=registry)]
        records = Sweep(cells, tmp_path / f"out-{backend}").run(backend, num_cpus=2, progress=lambda line: None)
        assert all(r["timing"]["torch_threads"] == 1 for r in records)
        pids = {r["timing"]["pid"] for r in records}
        assert (pids == {os.getpid()}) if backend == "sequential" else (os.getpid() not in pids)
        results[backend] = [json.dumps(r["result"], sort_keys=True) for r in records]
    assert results["processes"] == results["sequential"]

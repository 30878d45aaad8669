"""Sweeps: training seeds and evaluations (agents × layouts × seeds) as independent cells, run one after the
other in this process, side by side as single-threaded processes on this machine (``--backend processes``: one
per core), or as tasks on a local Ray (``hide sweep``, the ``ray`` extra).

A **cell** is one training run (``hide train`` with a body, maze, seed and overrides) or one evaluation (``hide
eval`` of an agent on a maze file with a seed). Its record is written, atomically, to
``<out>/cells/<cell id>.json`` as soon as it finishes; a sweep that is run again skips every cell that has a
record (a killed sweep resumes, the finished cells are kept), and an unfinished training cell resumes from
its own checkpoint. ``<out>/sweep.json`` lists every record in the sweep's order once all are done.

A record's ``result`` holds only what the seeds determine — training counters and the sha256 of every
exported tensor, evaluation outcomes per episode — so a sweep on Ray gives the same ``result`` bytes as the
sequential run (tested); wall-clock times are kept apart in ``timing``. Each cell runs with one thread for
torch, numba and BLAS (:func:`single_threaded`): the parallelism is the cells, ``num_cpus`` at a time.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from hide.artifact import write_text_atomic

SWEEP_FORMAT = "hide-sweep/1"
BACKENDS = ("sequential", "processes", "ray")
THREAD_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
"""Set in every Ray worker (and for a sequential sweep's cells): one thread per cell."""


@dataclass(frozen=True)
class Cell:
    """One unit of a sweep: ``kind`` and its JSON parameters (paths absolute, so any worker can run it)."""

    kind: Literal["train", "eval"]
    params: dict[str, Any] = field(hash=False)

    @property
    def id(self) -> str:
        """A readable, stable name: what varies in a sweep, and a digest of every parameter."""
        p = self.params
        digest = hashlib.sha256(json.dumps([self.kind, p], sort_keys=True).encode()).hexdigest()[:8]
        if self.kind == "train":
            method = f"{p['method']}-" if "method" in p else ""
            stem = f"train-{method}{p['body']}-{p['maze']}-s{p['seed']}"
        else:
            stem = f"eval-{p['agent'].replace('/', '_').replace('@', '-v')}-{Path(p['mazes']).stem}-s{p['seed']}"
        return f"{stem}-{digest}"

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "params": self.params}


TRAIN_METHODS = ("hide", "hac", "hiro")
"""``hide sweep train --method``: HiDe's trainer, or the flat HRL baselines of the paper's Table I."""


def default_run_dir(method: str = "hide") -> str:
    """The run folder pattern ``hide train`` uses per seed: ``runs/{body}-{maze}-s{seed}`` (HiDe) or
    ``runs/{method}-{body}-{maze}-s{seed}`` (a flat baseline)."""
    return "runs/{body}-{maze}-s{seed}" if method == "hide" else f"runs/{method}-{{body}}-{{maze}}-s{{seed}}"


def train_cells(body: str, maze: str, seeds: Sequence[int], overrides: dict[str, Any],
                run_dir: str | None = None, method: str = "hide") -> list[Cell]:
    """One training cell per seed; ``run_dir`` may use ``{body}``, ``{maze}``, ``{seed}`` and ``{method}``
    (default: :func:`default_run_dir`). ``method``: ``hide``, ``hac`` or ``hiro``; a HiDe cell's parameters
    leave it out (so its id is the one it had before the flat baselines could be swept)."""
    if method not in TRAIN_METHODS:
        raise ValueError(f"unknown method {method!r}; expected one of {', '.join(TRAIN_METHODS)}")
    run_dir = run_dir or default_run_dir(method)
    if "{seed}" not in run_dir and len(seeds) > 1:
        raise ValueError(f"--run-dir {run_dir!r} needs {{seed}}: the seeds must not share a run folder")
    tagged = {} if method == "hide" else {"method": method}
    return [Cell("train", {**tagged, "body": body, "maze": maze, "seed": int(s), "overrides": dict(overrides),
                           "run_dir": str(Path(run_dir.format(body=body, maze=maze, seed=s,
                                                              method=method)).resolve())})
            for s in seeds]


def train_config_class(method: str) -> type:
    """The training config class of ``method``: :class:`~hide.training.hac.TrainConfig` (HiDe),
    :class:`~hide.training.flat_hrl.FlatTrainConfig` (HAC) or :class:`~hide.training.hiro.HiroTrainConfig`."""
    if method not in TRAIN_METHODS:
        raise ValueError(f"unknown method {method!r}; expected one of {', '.join(TRAIN_METHODS)}")
    if method == "hide":
        from hide.training.hac import TrainConfig

        return TrainConfig
    from hide.training.flat_hrl import FlatTrainConfig
    from hide.training.hiro import HiroTrainConfig

    return HiroTrainConfig if method == "hiro" else FlatTrainConfig


def train_config(method: str, body: str, maze: str, seed: int, overrides: dict[str, Any]) -> Any:
    """The training config of one cell (a flat baseline's names its ``method``)."""
    tagged = {} if method == "hide" else {"method": method}
    return train_config_class(method)(**tagged, body=body, maze=maze, seed=seed, **overrides)


def _trainer(config: Any, run_dir: Path) -> Any:
    """The trainer of ``config``'s method (it resumes from ``run_dir``'s checkpoint if there is one)."""
    from hide.training.flat_hrl import FlatTrainer
    from hide.training.hac import TrainConfig, Trainer
    from hide.training.hiro import HiroTrainer

    if isinstance(config, TrainConfig):
        return Trainer(config, run_dir)
    return (HiroTrainer if config.method == "hiro" else FlatTrainer)(config, run_dir)


def eval_cells(agents: Sequence[str], mazes: Sequence[str | Path], seeds: Sequence[int], *, episodes: int | None,
               max_steps: int, registry: str | Path | None = None) -> list[Cell]:
    """One evaluation cell per agent × maze file × seed (the order of ``hide eval`` loops: agents outermost)."""
    reg = None if registry is None else str(Path(registry).resolve())
    return [Cell("eval", {"agent": a, "mazes": str(Path(m).resolve()), "seed": int(s), "episodes": episodes,
                          "max_steps": int(max_steps), "registry": reg})
            for a in agents for m in mazes for s in seeds]


@contextlib.contextmanager
def single_threaded() -> Iterator[None]:
    """One thread for torch and numba while a cell runs (the sweep runs cells side by side); the previous counts
    come back after. BLAS and OpenMP read :data:`THREAD_ENV` only when they load: Ray workers get it in their
    environment."""
    import numba
    import torch

    before = torch.get_num_threads(), numba.get_num_threads()
    torch.set_num_threads(1)
    numba.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before[0])
        numba.set_num_threads(before[1])


def _tensors_sha256(path: Path) -> str:
    """sha256 over a safetensors file's tensors (names, dtypes, shapes, bytes; not its metadata)."""
    from safetensors.torch import load_file

    h = hashlib.sha256()
    for name, t in sorted(load_file(str(path)).items()):
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.contiguous().numpy().tobytes())
    return h.hexdigest()


def _run_train(p: dict[str, Any]) -> dict[str, Any]:
    """Train (or resume) one run and export it; the counters and the sha256 of the exported tensors."""
    from hide.training.export import export_run

    config = train_config(p.get("method", "hide"), p["body"], p["maze"], p["seed"], p["overrides"])
    trainer = _trainer(config, Path(p["run_dir"]))
    counters = trainer.train(progress=False)
    if trainer.interrupted is not None:
        raise InterruptedError(f"training {p['run_dir']} was interrupted (signal {trainer.interrupted}); run the "
                               "sweep again to resume")
    export = export_run(trainer)
    return {"episodes": counters.episode, "env_steps": counters.env_steps,
            "controller_updates": counters.controller_updates,
            "planner_updates": getattr(counters, "planner_updates", 0),
            "reached_target_at": getattr(counters, "reached_target_at", None),
            "tensors_sha256": {k: _tensors_sha256(Path(v) / "model.safetensors") for k, v in sorted(export.items())}}


def _run_eval(p: dict[str, Any]) -> dict[str, Any]:
    """``hide eval``'s record of one agent on one maze file with one seed (without its wall-clock time)."""
    from hide.agents.layouts import read_layouts
    from hide.composer import open_agent
    from hide.hierarchy import evaluate
    from hide.refs import parse_ref
    from hide.registry import Registry

    layouts = read_layouts(p["mazes"])
    agent, _, resolved = open_agent(Registry(p["registry"]), parse_ref(p["agent"], "agent"))
    body = agent.controller.interface().body
    result = evaluate(agent, body, layouts, episodes=p["episodes"] or len(layouts), seed=p["seed"],
                      max_steps=p["max_steps"]).to_dict(with_records=True)
    result.pop("wall_clock_s", None)
    return dict(result, resolved=resolved, body=body, layouts=len(layouts))


def run_cell(cell: dict[str, Any]) -> dict[str, Any]:
    """Run one cell (``Cell.to_dict()``) in this process, single-threaded; its record (a Ray task runs this)."""
    import torch

    c = Cell(cell["kind"], cell["params"])
    t0 = time.perf_counter()
    with single_threaded():
        threads = torch.get_num_threads()
        result = _run_train(c.params) if c.kind == "train" else _run_eval(c.params)
        threads = max(threads, torch.get_num_threads())
    return {"format": SWEEP_FORMAT, "id": c.id, "cell": c.to_dict(), "result": result,
            "timing": {"wall_clock_s": round(time.perf_counter() - t0, 2), "pid": os.getpid(),
                       "torch_threads": threads}}


def summary(record: dict[str, Any]) -> str:
    """One line about a finished cell (progress output)."""
    r = record["result"]
    if record["cell"]["kind"] == "train":
        what = f"{r['episodes']} episodes, {r['env_steps']:,} env steps"
    else:
        what = f"success {r['successes']}/{r['episodes']}"
    return f"{record['id']}: {what} ({record['timing']['wall_clock_s']:.1f} s)"


class SweepError(RuntimeError):
    """Some cells failed (the others' records are kept; run the sweep again to retry the failed ones)."""

    def __init__(self, failures: list[tuple[str, str]]) -> None:
        self.failures = failures
        super().__init__(f"{len(failures)} cell(s) failed: " + "; ".join(f"{cid}: {why}" for cid, why in failures))


class Sweep:
    """Cells and the folder their records go to; :meth:`run` runs the ones without a record."""

    def __init__(self, cells: Iterable[Cell], out: str | Path) -> None:
        self.cells = list(cells)
        ids = [c.id for c in self.cells]
        if len(set(ids)) != len(ids):
            raise ValueError("the sweep has duplicate cells (the same parameters twice)")
        self.out = Path(out)

    def record_path(self, cell: Cell) -> Path:
        return self.out / "cells" / f"{cell.id}.json"

    def done(self, cell: Cell) -> dict[str, Any] | None:
        """The cell's record if it finished (in this sweep folder, with the same parameters), else ``None``."""
        path = self.record_path(cell)
        if not path.is_file():
            return None
        try:
            record = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None  # a foreign or damaged file: run the cell again
        ok = isinstance(record, dict) and record.get("format") == SWEEP_FORMAT and record.get("cell") == cell.to_dict()
        return record if ok else None

    def _keep(self, record: dict[str, Any]) -> None:
        cell = Cell(record["cell"]["kind"], record["cell"]["params"])
        path = self.record_path(cell)
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path, json.dumps(record, indent=2, sort_keys=True) + "\n")

    def run(self, backend: str = "sequential", num_cpus: int = 2,
            progress: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
        """Run every cell without a record; all records in the sweep's order (also written to ``sweep.json``).

        A cell that fails does not stop the others; :class:`SweepError` names the failed ones at the end."""
        if backend not in BACKENDS:
            raise ValueError(f"unknown backend {backend!r}; expected one of {', '.join(BACKENDS)}")
        say = progress or (lambda line: print(line, file=sys.stderr, flush=True))
        records: dict[str, dict[str, Any]] = {}
        for c in self.cells:
            rec = self.done(c)
            if rec is not None:
                records[c.id] = rec
        todo = [c for c in self.cells if c.id not in records]
        n = len(self.cells)
        say(f"sweep {self.out}: {n} cells, {n - len(todo)} done already, {len(todo)} to run ({backend}"
            + (f", {num_cpus} CPUs)" if backend != "sequential" else ")"))

        failures: list[tuple[str, str]] = []

        def finished(cell: Cell, record: dict[str, Any] | BaseException) -> None:
            if isinstance(record, BaseException):
                failures.append((cell.id, f"{type(record).__name__}: {record}"))
                say(f"[failed] {cell.id}: {type(record).__name__}: {record}")
                return
            self._keep(record)
            records[record["id"]] = record
            say(f"[{len(records)}/{n}] {summary(record)}")

        if backend == "sequential":
            for c in todo:
                try:
                    rec: dict[str, Any] | BaseException = run_cell(c.to_dict())
                except Exception as exc:  # reported with the cell; the other cells go on
                    rec = exc
                finished(c, rec)
        elif todo and backend == "processes":
            _run_on_processes(todo, num_cpus, finished)
        elif todo:
            _run_on_ray(todo, num_cpus, finished)
        if failures:
            raise SweepError(failures)
        ordered = [records[c.id] for c in self.cells]
        write_text_atomic(self.out / "sweep.json", json.dumps({"format": SWEEP_FORMAT, "cells": len(ordered),
                                                               "records": ordered}, indent=2, sort_keys=True) + "\n")
        return ordered


def _run_on_processes(cells: list[Cell], num_cpus: int,
                      finished: Callable[[Cell, dict[str, Any] | BaseException], None]) -> None:
    """``cells`` on ``num_cpus`` fresh single-threaded processes of this machine (spawned, so BLAS and OpenMP
    load with :data:`THREAD_ENV`); ``finished`` as each completes."""
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    saved = {k: os.environ.get(k) for k in THREAD_ENV}
    os.environ.update(THREAD_ENV)  # the workers inherit it when they start
    try:
        with ProcessPoolExecutor(max_workers=min(num_cpus, len(cells)),
                                 mp_context=multiprocessing.get_context("spawn")) as pool:
            pending = {pool.submit(run_cell, c.to_dict()): c for c in cells}
            while pending:
                done, _ = wait(list(pending), return_when=FIRST_COMPLETED)
                for future in done:
                    cell = pending.pop(future)
                    exc = future.exception()
                    finished(cell, exc if exc is not None else future.result())
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _run_on_ray(cells: list[Cell], num_cpus: int,
                finished: Callable[[Cell, dict[str, Any] | BaseException], None]) -> None:
    """``cells`` as Ray tasks (one CPU each) on a local Ray of ``num_cpus`` CPUs; ``finished`` as each completes."""
    from hide.extras import require

    ray = require("ray")
    started_here = not ray.is_initialized()
    if started_here:
        env = dict(THREAD_ENV)
        if os.environ.get("PYTHONPATH"):
            env["PYTHONPATH"] = os.environ["PYTHONPATH"]
        ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False, logging_level="ERROR",
                 configure_logging=True, runtime_env={"env_vars": env})
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(run_cell)
        pending = {task.remote(c.to_dict()): c for c in cells}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                cell = pending.pop(ref)
                try:
                    record: dict[str, Any] | BaseException = ray.get(ref)
                except ray.exceptions.RayTaskError as exc:  # the cell's own exception, with its traceback
                    record = exc.as_instanceof_cause()
                finished(cell, record)
    finally:
        if started_here:
            ray.shutdown()

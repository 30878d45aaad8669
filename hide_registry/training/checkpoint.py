"""Atomic, resumable training checkpoints: one safetensors file of tensors plus a JSON that names it.

A checkpoint is ``<run_dir>/checkpoint-<tag>.safetensors`` (weights, optimiser moments, replay
buffers, torch RNG) and ``<run_dir>/checkpoint.json`` (version, config, counters, numpy RNG, and the
name of the weights file). The weights are written first under a temporary name and renamed; then the
JSON is replaced the same way, so a kill at any moment leaves the previous checkpoint intact and
readable. Older weight files are removed only after the new JSON points away from them. Nothing is
pickled.
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file

META = "checkpoint.json"


def save_checkpoint(run_dir: Path, tag: str, tensors: dict[str, torch.Tensor], state: dict[str, Any]) -> None:
    """Write ``tensors`` and the JSON ``state`` (which gains a ``weights`` entry) atomically."""
    run_dir = Path(run_dir)
    tmp_w = run_dir / f".checkpoint.{tag}.tmp"
    save_file({k: t.contiguous() for k, t in tensors.items()}, str(tmp_w))
    final_w = run_dir / f"checkpoint-{tag}.safetensors"
    os.replace(tmp_w, final_w)
    tmp_m = run_dir / f".{META}.tmp"
    tmp_m.write_text(json.dumps({**state, "weights": final_w.name}))
    os.replace(tmp_m, run_dir / META)
    for old in run_dir.glob("checkpoint-*.safetensors"):
        if old.name != final_w.name:
            old.unlink(missing_ok=True)


def load_checkpoint(run_dir: Path, version: int) -> tuple[dict[str, Any], dict[str, torch.Tensor]] | None:
    """``(state, tensors)`` of the run's checkpoint, or ``None`` when it has none yet."""
    meta = Path(run_dir) / META
    if not meta.exists():
        return None
    state = json.loads(meta.read_text())
    if state.get("version") != version:
        raise ValueError(f"{meta}: checkpoint version {state.get('version')} is not {version}")
    return state, load_file(str(Path(run_dir) / state["weights"]))


def prefixed(tensors: dict[str, torch.Tensor], prefix: str) -> dict[str, torch.Tensor]:
    """The entries under ``prefix/``, with the prefix removed."""
    return {k[len(prefix) + 1:]: v for k, v in tensors.items() if k.startswith(prefix + "/")}


BUDGET_FIELDS = ("episodes", "max_env_steps")
"""Config fields that only say when a run stops: a run may be resumed with them raised (trained longer)."""

CONTINUABLE_FIELDS = (*BUDGET_FIELDS, "physics", "rehearsal_every")
"""Fields a resumed run may change: its budget and its schedule — the simulator's integration scheme
(cheap physics first, then the reference's) and the controller's arena rehearsal. The trainer records
each schedule change."""


def check_same_config(saved: Any, current: Any, run_dir: Path) -> None:
    """Refuse to resume ``run_dir`` (trained with ``saved``) under a different config ``current``; only the
    budget and the schedule (:data:`CONTINUABLE_FIELDS`) may differ, so a finished run can be continued, and so
    may how it executes (a config's ``EXECUTION_FIELDS``: threads, collectors, which leave the results as they are)."""
    was, now = saved.to_dict(), current.to_dict()
    free = (*CONTINUABLE_FIELDS, *getattr(type(current), "EXECUTION_FIELDS", ()),
            *getattr(type(current), "SCHEDULE_FIELDS", ()))
    for name in {f.partition(".")[0] for f in free if "." in f}:  # "controller_learner.lr": one key of a dict
        inner = [f.partition(".")[2] for f in free if f.startswith(name + ".")]
        if isinstance(was.get(name), dict) and isinstance(now.get(name), dict):
            was[name] = {k: v for k, v in was[name].items() if k not in inner}
            now[name] = {k: v for k, v in now[name].items() if k not in inner}
    # a field may be absent from either (a config leaves some out at their defaults: TrainConfig's ablations)
    keys = [*was, *(k for k in now if k not in was)]
    diff = {k: (was.get(k), now.get(k)) for k in keys if now.get(k) != was.get(k) and k not in free}
    if diff:
        raise ValueError(f"{run_dir} holds a run with another config {diff}; "
                         "use a new --run-dir or the same options")


def write_progress(run_dir: Path, history: list[dict[str, Any]]) -> None:
    """``<run_dir>/progress.csv``: one row per evaluation (columns: every key seen), written atomically."""
    path = Path(run_dir) / "progress.csv"
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=sorted({key for row in history for key in row}))
        writer.writeheader()
        writer.writerows(history)
    tmp.replace(path)

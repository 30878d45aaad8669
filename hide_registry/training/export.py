"""Turn a training run into unversioned artifact directories that ``hide import`` can publish."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

from hide.artifact import save_artifact
from hide.layers import export_layer


def train_command(config: Any) -> str:
    """The ``hide train`` command line that reproduces ``config`` (a TrainConfig or PushTrainConfig;
    defaults left out)."""
    if hasattr(config, "train_command"):  # a trainer with its own command line (the reacher, flat HRL)
        return config.train_command()
    c = config.to_dict()
    if "body" in c:
        head = f"hide train {c['body']} --maze {c['maze']} --seed {c['seed']}"
    else:
        head = f"hide train arm --seed {c['seed']}"
    return " ".join([head, *option_texts(config, given=("body", "maze", "seed"))])


def option_texts(config: Any, given: tuple[str, ...]) -> list[str]:
    """``--episodes N`` and the ``--set key=value`` options for the fields of ``config`` that differ from
    their defaults, except the ``given`` ones (already on the command line)."""
    default = type(config)().to_dict()
    c = config.to_dict()
    parts = []
    if c["episodes"] != default["episodes"]:
        parts.append(f"--episodes {c['episodes']}")
    for key, value in c.items():
        if key in (*given, "episodes") or (key in default and value == default[key]):
            continue
        if key in LEARNER_PREFIX:  # learner knobs: --set controller.lr_actor=...
            parts += [f"--set {LEARNER_PREFIX[key]}.{k}={_text(v)}" for k, v in value.items()]
        else:
            parts.append(f"--set {key}={_text(value)}")
    return parts


LEARNER_PREFIX = {"controller_learner": "controller", "planner_learner": "planner", "planner_config": "planner_layer"}
"""Config fields holding a learner's overrides → their ``--set PREFIX.knob=value`` prefix."""


def _text(value: Any) -> str:
    return ",".join(map(str, value)) if isinstance(value, list | tuple) else str(value)


def training_record(trainer: Any) -> dict[str, Any]:
    """What made these weights: config, seed, budget used and when the target was first reached."""
    k = trainer.counters
    return {"config": trainer.config.to_dict(), "seed": trainer.config.seed, "episodes": k.episode,
            "env_steps": k.env_steps, "wall_clock_s": round(k.wall_clock_s, 1),
            "controller_updates": k.controller_updates, "planner_updates": getattr(k, "planner_updates", 0),
            "reached_target_at": getattr(k, "reached_target_at", None),
            "command": train_command(trainer.config)}


def export_run(trainer: Any, results: dict[str, Any] | None = None, into: Path | None = None) -> dict[str, Path]:
    """Write ``<run_dir>/export/{planner,controller}`` artifacts (weights + manifest, hashed), or under
    ``into`` instead (the kept snapshots of :func:`keep_snapshot`); a controller-only run (the arm) exports
    just ``controller``."""
    out = {}
    record = training_record(trainer)
    layers = [("controller", trainer.controller)]
    if getattr(trainer, "planner", None) is not None:
        layers.insert(0, ("planner", trainer.planner))
    for kind, layer in layers:
        tensors, manifest = export_layer(layer, training=record, results=results or {})
        directory = Path(into or Path(trainer.run_dir) / "export") / kind
        # A run's export is its latest state: build the new one beside the old, then swap them in.
        fresh = directory.with_name(f".{kind}.new")
        shutil.rmtree(fresh, ignore_errors=True)
        save_artifact(fresh, tensors, manifest)
        if directory.exists():
            stale = directory.with_name(f".{kind}.old")
            shutil.rmtree(stale, ignore_errors=True)
            directory.rename(stale)
            fresh.rename(directory)
            shutil.rmtree(stale)
        else:
            fresh.rename(directory)
        out[kind] = directory
    return out


KEPT_DIR = "kept"
"""``<run_dir>/kept/episode-NNNNNNNN/{planner,controller}``: the layers as they were at each evaluation
(``hide train --keep-snapshots``), for choosing a checkpoint on validation afterwards
(``scripts/select_snapshot.py``)."""


def keep_snapshot(trainer: Any) -> dict[str, Path]:
    """Export the trainer's layers, as they are now, to ``<run_dir>/kept/episode-<episode>/``."""
    return export_run(trainer, into=Path(trainer.run_dir) / KEPT_DIR / f"episode-{trainer.counters.episode:08d}")

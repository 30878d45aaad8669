#!/usr/bin/env python
"""Early stopping on validation: choose one of a run's kept snapshots by its success on validation tasks.

``hide train ... --keep-snapshots`` exports the layers at every evaluation to
``<run_dir>/kept/episode-N/{planner,controller}``; the run's final ``export/`` counts as the snapshot of its last
episode. This script evaluates each snapshot from ``--from-episode``
on (the planner and controller composed as ``hide compose`` does with no flags) greedily on the first
``--episodes`` tasks of a **validation** file (the reacher's task JSON, or a ``.maze`` file of layouts: a maze
set or the arm's table set; ``--margin``/``--reach``/``--clearance``/``--scale`` set adapter fields as ``hide
compose`` does), and chooses the one with the most successes (ties: the latest).
It writes a JSON record of every snapshot's score and the choice, and copies the chosen pair to
``<run_dir>/selected/{planner,controller}`` for ``hide import``. It never reads a test set.

    python scripts/select_snapshot.py runs/reacher3d-s2-keep --tasks agents/data/validation/reacher3d.json \\
        --episodes 100 --from-episode 400 --json results/reacher3d/selection-s2.json
    python scripts/select_snapshot.py runs/arm-plan-s0 --at 50,100,150 --episodes 100 --max-steps 500 \\
        --margin 1 --reach 0.08 --clearance 0.025 --scale 1 \\
        --tasks agents/data/validation/table-complex-random.maze --json results/arm-learn/selection-s0.json

A record already in ``--json`` is resumed: snapshots it scored are not evaluated again.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any

from hide.artifact import code_version
from hide.composer import assemble
from hide.registry import Registry
from hide.training.export import KEPT_DIR


def kept_snapshots(run_dir: Path, from_episode: int) -> list[tuple[int, Path]]:
    """``[(episode, directory)]`` of the run's kept snapshots at or after ``from_episode``, oldest first; the
    run's final export (``<run_dir>/export``, written when training stopped) is one of them when no evaluation
    fell on its episode (a run paused by ``--until-episode`` between evaluations)."""
    found: dict[int, Path] = {}
    for d in sorted((run_dir / KEPT_DIR).glob("episode-*")):
        if (d / "planner").is_dir() and (d / "controller").is_dir():
            found[int(d.name.split("-", 1)[1])] = d
    final = run_dir / "export"
    if (final / "planner").is_dir() and (final / "controller").is_dir():
        manifest = json.loads((final / "controller" / "manifest.json").read_text(encoding="utf-8"))
        found.setdefault(int(manifest["training"]["episodes"]), final)
    return [(episode, found[episode]) for episode in sorted(found) if episode >= from_episode]


def evaluate_snapshot(directory: Path, task_sets: list[tuple[str, list[Any]]], seed: int, max_steps: int,
                      adapter: dict[str, Any] | None = None) -> dict[str, Any]:
    """Greedy success of one snapshot's planner + controller on each of ``task_sets`` (``(file, tasks)``: reacher
    tasks, or maze / table layouts), composed as ``hide compose`` does with the ``adapter`` flags (none: no flags);
    the summed successes, and each set's."""
    from hide.hierarchy import evaluate, evaluate_tasks

    per_set = {}
    with tempfile.TemporaryDirectory(prefix="hide-select-") as tmp:
        registry = Registry(tmp)
        planner = registry.import_artifact(directory / "planner", name="snapshot")
        controller = registry.import_artifact(directory / "controller", name="snapshot")
        agent, _, resolved = assemble(registry, planner.ref, controller.ref, **(adapter or {}))
        body = registry.load(controller.ref).manifest["interface"]["body"]
        for name, tasks in task_sets:
            if name.endswith(".maze"):
                result = evaluate(agent, body, tasks, seed=seed, max_steps=max_steps)
            else:
                from hide.agents.reacher3d.env import Reacher3DEnv

                result = evaluate_tasks(agent, tasks, seed=seed, max_steps=max_steps,
                                        env=Reacher3DEnv(max_steps=max_steps))
            per_set[name] = {"successes": result.successes, "episodes": result.episodes,
                             "success_rate": result.success_rate, "causes": result.causes,
                             "mean_steps_success": result.mean_steps_success}
    sets = list(per_set.values())
    return {"successes": sum(r["successes"] for r in sets), "episodes": sum(r["episodes"] for r in sets),
            "success_rate": sum(r["successes"] for r in sets) / max(1, sum(r["episodes"] for r in sets)),
            "sets": per_set, "sha256": {r["kind"]: r["sha256"] for r in resolved}}


def choose(scores: dict[int, dict[str, Any]]) -> int:
    """The episode with the most successes; ties go to the latest snapshot."""
    return max(scores, key=lambda episode: (scores[episode]["successes"], episode))


def write_atomically(path: Path, record: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> int:
    from hide.agents.reacher3d.env import EPISODE_STEPS
    from hide.agents.reacher3d.tasks import load_tasks

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--tasks", type=Path, required=True, action="append",
                    help="a validation task file (reacher JSON, or .maze layouts); repeat for several, summed")
    ap.add_argument("--episodes", type=int, default=100, help="the first N tasks of each --tasks")
    ap.add_argument("--from-episode", type=int, default=0, help="only snapshots at or after this episode")
    ap.add_argument("--at", default="", help="only the snapshots of these episodes (comma-separated, e.g. 50,100,150)")
    ap.add_argument("--seed", type=int, default=0, help="base episode seed (episode i uses seed + i)")
    ap.add_argument("--max-steps", type=int, default=EPISODE_STEPS)
    ap.add_argument("--json", type=Path, required=True, help="the record (resumed if it exists)")
    for flag, kind in (("margin", int), ("reach", float), ("clearance", float), ("scale", float)):
        ap.add_argument(f"--{flag}", type=kind, default=None, help=f"adapter {flag}, as hide compose --{flag}")
    args = ap.parse_args(argv)

    for path in args.tasks:
        if "validation" not in path.parts:
            print(f"refusing {path}: choices are made on validation tasks (agents/data/validation/)", file=sys.stderr)
            return 2
    snapshots = kept_snapshots(args.run_dir, args.from_episode)
    if args.at:
        wanted = {int(v) for v in args.at.split(",")}
        snapshots = [(episode, d) for episode, d in snapshots if episode in wanted]
    if not snapshots:
        print(f"{args.run_dir}: no kept snapshots at or after episode {args.from_episode} "
              "(train with --keep-snapshots)", file=sys.stderr)
        return 2
    from hide.agents.maze import load_maze_file

    task_sets = [(str(path), (load_maze_file(path) if path.suffix == ".maze" else load_tasks(path))[:args.episodes])
                 for path in args.tasks]
    adapter = {k: getattr(args, k) for k in ("margin", "reach", "clearance", "scale") if getattr(args, k) is not None}
    tasks_field: Any = str(args.tasks[0]) if len(args.tasks) == 1 else [str(p) for p in args.tasks]
    record: dict[str, Any] = {"run_dir": str(args.run_dir), "tasks": tasks_field,
                              "episodes": sum(len(t) for _, t in task_sets), "seed": args.seed,
                              "max_steps": args.max_steps, "from_episode": args.from_episode,
                              **({"adapter": adapter} if adapter else {}),
                              "rule": "most successes on the validation tasks; ties go to the latest snapshot",
                              "scores": {}}
    same = ("tasks", "episodes", "seed", "max_steps", "adapter")
    if args.json.exists():
        old = json.loads(args.json.read_text(encoding="utf-8"))
        if {k: old.get(k) for k in same} == {k: record.get(k) for k in same}:
            record["scores"] = old.get("scores", {})
    for episode, directory in snapshots:
        if str(episode) in record["scores"]:
            continue
        score = evaluate_snapshot(directory, task_sets, args.seed, args.max_steps, adapter)
        record["scores"][str(episode)] = {**score, "code": code_version()}
        write_atomically(args.json, record)
        print(f"episode {episode:5d}: {score['successes']}/{score['episodes']}", flush=True)
    scores = {int(e): s for e, s in record["scores"].items() if int(e) in dict(snapshots)}
    best = choose(scores)
    record["chosen_episode"] = best
    selected = args.run_dir / "selected"
    staging = args.run_dir / ".selected.new"
    shutil.rmtree(staging, ignore_errors=True)
    shutil.copytree(dict(snapshots)[best], staging)
    shutil.rmtree(selected, ignore_errors=True)
    staging.rename(selected)
    record["selected"] = str(selected)
    write_atomically(args.json, record)
    print(f"chosen: episode {best} ({scores[best]['successes']}/{scores[best]['episodes']}); "
          f"copied to {selected} (hide import {selected}/planner --name NAME, likewise controller)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

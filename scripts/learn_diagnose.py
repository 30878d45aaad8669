"""Why does the ball planner need the hand-set line-of-sight mask? The data behind research/learning.md.

Two measurements, written as one JSON:

1. ``published`` — the published planner with its mask switched off (same weights), under its controller, on the
   first ``--episodes`` validation layouts of each set: success, and how many of its subgoals are out of
   straight-line sight (:func:`hide.planners.visibility.visible_from`, the mask's own test) in successful vs failed
   episodes — the subgoals the obstacle-blind controller cannot reach.
2. ``replay`` (with ``--run``) — a training run's planner replay: how often a subgoal was penalised (the
   controller missed it in H steps), how many penalised subgoals the mask would have hidden, and how many
   pixels the controller *did* reach that the mask hides (where the hand mask is wrong the other way).

    python scripts/learn_diagnose.py --episodes 100 --run runs/learn-reach-s0 --out results/learn/diagnosis.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np


def _out_of_sight(agent: Any, layout: Any) -> tuple[int, int]:
    """(plans out of line of sight, plans) of the episode ``agent`` just ran on ``layout``."""
    from hide.planners.visibility import visible_from

    grid, frame = agent._grid, agent._frame
    hidden = 0
    for step in agent.plans:
        own = tuple(int(v) for v in np.clip(frame.pixel_index(np.asarray(step.position)), 0,
                                            [frame.height - 1, frame.width - 1]))
        pix = np.clip(frame.pixel_index(np.asarray(step.subgoal)), 0, [frame.height - 1, frame.width - 1])
        hidden += not bool(visible_from(grid, own)[pix[0], pix[1]])
    return hidden, len(agent.plans)


def published(planner_ref: str, controller_ref: str, sets: list[str], episodes: int) -> dict[str, Any]:
    from hide.agents.eval_sets import get_set
    from hide.hierarchy import HierarchicalAgent, make_env, run_episode
    from hide.planners.planner import HiDePlanner
    from hide.registry import Registry
    from hide.stats import wilson_interval

    registry = Registry()
    masked = registry.load_layer(planner_ref, kind="planner")
    planner = HiDePlanner(dataclasses.replace(masked.config, line_of_sight=False))
    planner.load_state_dict(masked.state_dict())
    planner.eval()
    controller = registry.load_layer(controller_ref, kind="controller")
    out: dict[str, Any] = {}
    for name in sets:
        s = get_set(name)
        layouts = s.layouts("validation")
        n = min(episodes, s.episodes("validation"))
        env = make_env("ball", layouts, s.max_steps)
        agent = HierarchicalAgent(planner, controller)
        wins, causes = 0, {}
        hidden = {True: [0, 0], False: [0, 0]}
        for ep in range(n):
            layout = layouts[ep % len(layouts)]
            rec = run_episode(env, agent, layout, s.seed("validation") + ep, s.max_steps)
            wins += rec.success
            causes[rec.cause] = causes.get(rec.cause, 0) + 1
            h, total = _out_of_sight(agent, layout)
            hidden[rec.success][0] += h
            hidden[rec.success][1] += total
        lo, hi = wilson_interval(wins, n)
        out[name] = {"episodes": n, "successes": wins, "success_rate": wins / n, "ci95": [lo, hi], "causes": causes,
                     "subgoals_out_of_sight_success": hidden[True], "subgoals_out_of_sight_failure": hidden[False]}
        print(name, json.dumps(out[name]), flush=True)
    return {"planner": planner_ref, "line_of_sight": False, "controller": controller_ref, "split": "validation",
            "sets": out}


def replay(run_dir: Path) -> dict[str, Any]:
    from hide.planners.visibility import visible_from
    from hide.training.checkpoint import load_checkpoint, prefixed
    from hide.training.hac import CHECKPOINT_VERSION

    found = load_checkpoint(run_dir, CHECKPOINT_VERSION)
    if found is None:
        raise SystemExit(f"{run_dir} holds no checkpoint")
    _, tensors = found
    rep = prefixed(tensors, "planner_replay")
    grids = rep["grids"].numpy()
    data = {k[5:]: v.numpy() for k, v in rep.items() if k.startswith("data.")}
    reached = data["reached"]
    labelled = np.isfinite(reached)
    rows = np.flatnonzero(labelled)
    seen = np.zeros(len(rows), dtype=bool)
    cache: dict[tuple[int, int, int], np.ndarray] = {}
    for j, i in enumerate(rows):
        own = tuple(int(v) for v in np.floor(data["pos_rc"][i]))
        key = (int(data["grid_id"][i]), *own)
        if key not in cache:
            cache[key] = visible_from(grids[key[0]], own)
        a = data["action_rc"][i]
        seen[j] = bool(cache[key][a[0], a[1]])
    lab = reached[rows] > 0.5
    penalty = data["reward"] < -1.5  # the penalty is -H; hindsight rewards are 0 or -1
    return {"run": str(run_dir), "rows": int(len(reached)), "penalty_rows": int(penalty.sum()),
            "labelled_attempts": int(len(rows)), "missed": int((~lab).sum()), "reached": int(lab.sum()),
            "missed_out_of_sight": int((~lab & ~seen).sum()), "missed_in_sight": int((~lab & seen).sum()),
            "reached_out_of_sight": int((lab & ~seen).sum()), "reached_in_sight": int((lab & seen).sum())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--planner", default="planner/ball@2")
    ap.add_argument("--controller", default="controller/ball@2")
    ap.add_argument("--sets", default="complex/random,random-8x8,dense-6x6")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--run", type=Path, default=None, help="a training run whose replay to count")
    ap.add_argument("--skip-published", action="store_true")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    result: dict[str, Any] = {"command": "python scripts/learn_diagnose.py " + " ".join(
        f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items() if v not in (None, False))}
    if not args.skip_published:
        result["published"] = published(args.planner, args.controller, args.sets.split(","), args.episodes)
    if args.run is not None:
        result["replay"] = replay(args.run)
        print(json.dumps(result["replay"]))
    from hide.artifact import write_text_atomic

    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(args.out, json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()

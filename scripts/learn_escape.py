"""How often a ball planner hands its decision to the hand-written escape, and where it fails.

The planner's own decision is the argmax of ``Q = H·(m·(1 + V) − 1)``. When that is the agent's own pixel, a
hand-written rule takes over (``HiDePlanner.choose_pixel``: the free 8-neighbour with the highest value ``V``,
:func:`hide.planners.planner.steepest_ascent`). This script counts those escapes per set and lists the layouts
where the agent failed, for planners given as in ``scripts/learn_figures.py`` (a registry ref with switched
options, or ``run:PATH``), each over the same controller, on ``.maze`` files or named sets' validation split.
Writes one JSON (success with 95 % Wilson interval, causes, decisions, escapes, failed layout indices).

    python scripts/learn_escape.py --planner "@3=planner/ball@3" \\
        --planner "@3, value gated=planner/ball@3?value_gate=relative" \\
        --mazes agents/data/validation/random-10x10.maze --out results/learn/escape.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from learn_figures import load_planner


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--planner", action="append", required=True, metavar="LABEL=SPEC")
    ap.add_argument("--controller", default="controller/ball@2")
    ap.add_argument("--mazes", action="append", default=[], type=Path, help=".maze file (one episode per layout)")
    ap.add_argument("--sets", default="", help="named sets, validation split (e.g. harder)")
    ap.add_argument("--max-steps", type=int, default=1000, help="step budget for --mazes files")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    import torch

    from hide.agents.eval_sets import expand_sets, get_set
    from hide.agents.maze import parse_maze_text
    from hide.artifact import write_text_atomic
    from hide.hierarchy import HierarchicalAgent, evaluate
    from hide.registry import Registry
    from hide.stats import wilson_interval

    torch.set_num_threads(1)
    cases: list[tuple[str, list[Any], int, int, int]] = []  # name, layouts, episodes, seed, max steps
    for path in args.mazes:
        layouts = parse_maze_text(path.read_text(), str(path))
        cases.append((str(path), layouts, len(layouts), 0, args.max_steps))
    for name in expand_sets(args.sets) if args.sets else []:
        s = get_set(name)
        cases.append((f"{name} (validation)", s.layouts("validation"), s.episodes("validation"),
                      s.seed("validation"), s.max_steps))
    controller = Registry().load_layer(args.controller, kind="controller")
    out: dict[str, Any] = {"command": "python " + " ".join(sys.argv), "controller": args.controller, "planners": {}}
    for spec in args.planner:
        label, _, ref = spec.partition("=")
        planner = load_planner(ref)
        counts = {"decisions": 0, "escapes": 0}
        choose = planner.choose_pixel

        def counted(*a: Any, _choose: Any = choose, _counts: dict[str, int] = counts, **k: Any) -> Any:
            pixel, escaped = _choose(*a, **k)
            _counts["decisions"] += 1
            _counts["escapes"] += int(escaped)
            return pixel, escaped

        planner.choose_pixel = counted
        agent = HierarchicalAgent(planner, controller)
        cells: dict[str, Any] = {}
        for name, layouts, episodes, seed, max_steps in cases:
            counts.update(decisions=0, escapes=0)
            res = evaluate(agent, "ball", layouts, episodes, seed=seed, max_steps=max_steps)
            failed = [i % len(layouts) for i, r in enumerate(res.records) if not r.success]
            cells[name] = {"successes": res.successes, "episodes": res.episodes,
                           "success_rate": res.success_rate,
                           "ci95": list(wilson_interval(res.successes, res.episodes)),
                           "mean_steps_success": res.mean_steps_success, "max_steps": max_steps,
                           "causes": res.causes, **counts,
                           "escape_share": counts["escapes"] / max(counts["decisions"], 1), "failed": failed}
            print(f"{label:30s} {name:50s} {res.successes}/{res.episodes} escapes {counts['escapes']}/"
                  f"{counts['decisions']} failed {failed[:10]}", flush=True)
        out["planners"][label] = {"spec": ref, "cells": cells}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(args.out, json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()

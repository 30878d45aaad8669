"""The window ablation at evaluation time: a trained planner with its learned window, and with the window swapped
for fixed 3×3 / 5×5 / 9×9 squares (same value map, same reachability map), on the simple suite.

The paper trains one planner per fixed window; this swaps the window of one trained planner (cheaper, and it
isolates the window from the rest of the training). Writes one JSON with success and 95 % Wilson intervals.

    python scripts/learn_window_ablation.py runs/learn-reach-s0 --split validation \
        --out results/learn/window-ablation-validation.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from typing import Any


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", type=Path, nargs="+", help="training runs (with export/)")
    ap.add_argument("--sets", default="simple")
    ap.add_argument("--split", default="validation", choices=("validation", "test"))
    ap.add_argument("--windows", default="learned,fixed3,fixed5,fixed9")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    import torch

    from hide.agents.eval_sets import expand_sets, get_set
    from hide.artifact import write_text_atomic
    from hide.comparison import load_run_agent
    from hide.hierarchy import HierarchicalAgent, evaluate
    from hide.planners.planner import HiDePlanner
    from hide.stats import wilson_interval

    torch.set_num_threads(1)
    command = (f"python scripts/learn_window_ablation.py {' '.join(map(str, args.runs))} --sets {args.sets} "
               f"--split {args.split} --out {args.out}")
    out: dict[str, Any] = {"split": args.split, "command": command, "windows": {}}
    for window in args.windows.split(","):
        cells: dict[str, Any] = {}
        for run in args.runs:
            trained, _ = load_run_agent(run)
            planner = trained.planner
            if window != planner.config.window:
                other = HiDePlanner(dataclasses.replace(planner.config, window=window))
                state = {k: v for k, v in planner.state_dict().items() if not k.startswith("attention.")}
                other.load_state_dict(state, strict=False)
                planner = other
            planner.eval()
            agent = HierarchicalAgent(planner, trained.controller)
            for name in expand_sets(args.sets):
                s = get_set(name)
                res = evaluate(agent, "ball", s.layouts(args.split), s.episodes(args.split), seed=s.seed(args.split),
                               max_steps=s.max_steps)
                cell = cells.setdefault(name, {"successes": 0, "episodes": 0, "per_run": []})
                cell["successes"] += res.successes
                cell["episodes"] += res.episodes
                cell["per_run"].append(res.success_rate)
        for cell in cells.values():
            cell["ci95"] = list(wilson_interval(cell["successes"], cell["episodes"]))
            cell["success_rate"] = cell["successes"] / cell["episodes"]
        out["windows"][window] = cells
        print(window, json.dumps({k: round(v["success_rate"], 4) for k, v in cells.items()}), flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(args.out, json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()

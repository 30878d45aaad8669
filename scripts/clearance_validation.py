"""Choose the ant's planner clearance without the test sets: each training run's agent as trained, and
with the planner's obstacles grown by ``--clearance`` metres, on the training maze (other episode seeds
than ``hide report``'s) and on random validation layouts of the suite's size. Prints a table, writes JSON.

    .venv/bin/python scripts/clearance_validation.py runs/ant-simple-s0-rk4r --suite simple \\
        --clearance 0 --clearance 1 --json results/ant-clearance-validation-simple.json

Validation layouts: ``random_layouts(60, seed=7007, ...)`` — 5 × 5 with p_free 0.7 and start-goal distance ≥ 5
cells for the simple suite, 6 × 6 with p_free 0.8 and distance ≥ 6 for the complex one (the bundled
"Maze Random" test set is seed 2020, distance ≥ 3); episode seeds from 2000.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

VALIDATION = {"simple": dict(size=5, p_free=0.7, min_distance=5, max_steps=500),
              "complex": dict(size=6, p_free=0.8, min_distance=6, max_steps=1000)}


def main() -> None:
    from hide.agents.generator import random_layouts
    from hide.agents.layouts import get_layout
    from hide.comparison import load_run_agent
    from hide.hierarchy import evaluate

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", type=Path, help="training run folders (with export/)")
    ap.add_argument("--suite", choices=sorted(VALIDATION), required=True)
    ap.add_argument("--clearance", type=float, action="append", required=True, help="metres (repeatable)")
    ap.add_argument("--layouts", type=int, default=60, help="validation layouts (one episode each)")
    ap.add_argument("--training-episodes", type=int, default=40)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    spec = VALIDATION[args.suite]
    validation = random_layouts(args.layouts, seed=7007, size=spec["size"], p_free=spec["p_free"],
                                min_distance=spec["min_distance"])
    training = [get_layout(args.suite, "training")]
    rows = []
    for run in args.runs:
        for clearance in args.clearance:
            agent, _ = load_run_agent(run, clearance)
            t0 = time.perf_counter()
            row = {"run": str(run), "clearance": clearance}
            for name, layouts, n in (("training", training, args.training_episodes),
                                     ("validation", validation, len(validation))):
                r = evaluate(agent, "ant", layouts, episodes=n, seed=2000, max_steps=spec["max_steps"]).to_dict()
                row[name] = {"episodes": r["episodes"], "success_rate": r["success_rate"], "causes": r["causes"]}
            row["wall_clock_s"] = round(time.perf_counter() - t0, 1)
            rows.append(row)
            t, v = row["training"], row["validation"]
            print(f"{run.name:28s} clearance {clearance:3g} m   training {100 * t['success_rate']:5.1f} % "
                  f"{t['causes']}   validation {100 * v['success_rate']:5.1f} % {v['causes']}", flush=True)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        record = {"command": "python scripts/clearance_validation.py " + " ".join(str(r) for r in args.runs)
                  + f" --suite {args.suite} " + " ".join(f"--clearance {c:g}" for c in args.clearance)
                  + (f" --layouts {args.layouts}" if args.layouts != 60 else "")
                  + (f" --json {args.json}"), "validation": {**spec, "seed": 7007, "layouts": args.layouts},
                  "rows": rows}
        tmp = args.json.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(record, indent=2))
        tmp.replace(args.json)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()

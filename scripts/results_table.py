"""Print the README's results table (markdown) from a `hide report` JSON file.

    .venv/bin/python scripts/results_table.py results/ball-complex.json
"""

from __future__ import annotations

import json
import sys


def main(path: str) -> None:
    record = json.loads(open(path).read())
    runs = record["runs"]
    print(f"{len(runs)} training seeds, greedy evaluation; mean ± std over seeds. Command: `{record['command']}`\n")
    print("| test set | episodes per seed | success % | control steps to goal (successes) |")
    print("|---|---|---|---|")
    for name, row in record["summary"].items():
        episodes = runs[0]["sets"][name]["episodes"]
        steps = "–" if row["steps_mean"] is None else f"{row['steps_mean']:.1f} ± {row['steps_std']:.1f}"
        print(f"| {name} | {episodes} | {100 * row['success_mean']:.1f} ± {100 * row['success_std']:.1f} | {steps} |")
    print("\n| seed | episodes | env steps | wall-clock | first greedy eval ≥ 90 % at |")
    print("|---|---|---|---|---|")
    for run in runs:
        t = run["training"]
        hit = t.get("reached_target_at") or {}
        at = (f"episode {hit['episode']}, {hit['env_steps']:,} env steps, {hit['wall_clock_s'] / 60:.1f} min"
              if hit else "not reached")
        print(f"| {t['seed']} | {t['episodes']} | {t['env_steps']:,} | {t['wall_clock_s'] / 60:.1f} min | {at} |")


if __name__ == "__main__":
    main(sys.argv[1])

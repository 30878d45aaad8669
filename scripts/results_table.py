"""Print the README's results tables (markdown).

    .venv/bin/python scripts/results_table.py results/ball-complex.json          # a `hide report` JSON
    .venv/bin/python scripts/results_table.py evals results/arm-s*-table-*.json   # `hide eval --json` files

``evals`` groups the files by agent and ``--mazes`` file (one row per group, and per layout inside files
of up to 16 layouts) and gives mean ± std over the files of each group (e.g. one per seed).
"""

from __future__ import annotations

import json
import statistics
import sys
from pathlib import Path


def _causes(causes: dict[str, int]) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(causes.items(), key=lambda kv: -kv[1]))


def _pm(values: list[float], scale: float = 1.0, digits: int = 1) -> str:
    if not values:
        return "–"
    std = statistics.pstdev(values) if len(values) > 1 else 0.0
    return f"{scale * statistics.fmean(values):.{digits}f} ± {scale * std:.{digits}f}"


def report_table(path: str) -> None:
    record = json.loads(Path(path).read_text())
    runs = record["runs"]
    print(f"{len(runs)} training seeds, greedy evaluation; mean ± std over seeds. Command: `{record['command']}`\n")
    print("| test set | episodes per seed | success % | control steps to goal (successes) | outcomes (all seeds) |")
    print("|---|---|---|---|---|")
    for name, row in record["summary"].items():
        episodes = runs[0]["sets"][name]["episodes"]
        steps = "–" if row["steps_mean"] is None else f"{row['steps_mean']:.1f} ± {row['steps_std']:.1f}"
        causes = _causes(row.get("causes", {}))
        print(f"| {name} | {episodes} | {100 * row['success_mean']:.1f} ± {100 * row['success_std']:.1f} | {steps} "
              f"| {causes} |")
    print("\n| seed | episodes | env steps | wall-clock | first greedy eval ≥ 90 % at |")
    print("|---|---|---|---|---|")
    for run in runs:
        t = run["training"]
        hit = t.get("reached_target_at") or {}
        at = (f"episode {hit['episode']}, {hit['env_steps']:,} env steps, {hit['wall_clock_s'] / 60:.1f} min"
              if hit else "not reached")
        print(f"| {t['seed']} | {t['episodes']} | {t['env_steps']:,} | {t['wall_clock_s'] / 60:.1f} min | {at} |")


def evals_table(paths: list[str]) -> None:
    groups: dict[tuple[str, str], list[dict]] = {}
    for p in paths:
        record = json.loads(Path(p).read_text())
        agent = record["resolved"][0]["ref"]  # with its version: two versions are two agents
        groups.setdefault((agent, record["mazes"]), []).append(record)
    print("| agent | test set | files (seeds) | episodes each | success % | steps to goal (successes) "
          "| outcomes (all) |")
    print("|---|---|---|---|---|---|---|")
    for (agent, mazes), records in groups.items():
        rows = [(Path(mazes).stem, list(records))]
        if records[0].get("by_layout"):
            for name in records[0]["by_layout"]:
                rows.append((name, [{**r["by_layout"][name]} for r in records]))
        for name, recs in rows:
            rates = [r["success_rate"] for r in recs]
            steps = [r["mean_steps_success"] for r in recs if r["mean_steps_success"]]
            total: dict[str, int] = {}
            for r in recs:
                for k, v in r["causes"].items():
                    total[k] = total.get(k, 0) + v
            print(f"| {agent} | {name} | {len(recs)} | {recs[0]['episodes']} | {_pm(rates, 100)} | {_pm(steps)} "
                  f"| {_causes(total)} |")


if __name__ == "__main__":
    if sys.argv[1] == "evals":
        evals_table(sys.argv[2:])
    else:
        report_table(sys.argv[1])

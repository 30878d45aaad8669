"""Learning curves of the arm push-controller runs: greedy subgoal reach rate and median final error.

    .venv/bin/python scripts/plot_arm_curves.py runs/arm-table-s0 runs/arm-table-s1 runs/arm-table-s2 \
        --out results/arm-curves.png
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path


def main() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    parser = argparse.ArgumentParser()
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--out", type=Path, default=Path("results/arm-curves.png"))
    parser.add_argument("--demo-episodes", type=int, default=200)
    args = parser.parse_args()
    fig, (ax_reach, ax_err) = plt.subplots(1, 2, figsize=(10, 3.6))
    for run in args.runs:
        rows = list(csv.DictReader((run / "progress.csv").open()))
        ep = [int(r["episode"]) for r in rows]
        ax_reach.plot(ep, [float(r["eval_reach"]) for r in rows], marker=".", label=run.name)
        ax_err.plot(ep, [100 * float(r["eval_final_error_m"]) for r in rows], marker=".", label=run.name)
    for ax in (ax_reach, ax_err):
        ax.axvline(args.demo_episodes, color="grey", ls=":", lw=0.8)
        ax.set_xlabel("episode (demonstrations left of the dotted line)")
        ax.grid(alpha=0.3)
    ax_reach.set_ylabel("subgoals reached (6.25 mm, 40 steps)")
    ax_err.set_ylabel("median distance left (cm)")
    ax_reach.legend(fontsize=8)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

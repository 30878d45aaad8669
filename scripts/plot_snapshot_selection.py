#!/usr/bin/env python
"""One picture of early stopping: each run's snapshot scores on the validation tasks, the chosen one marked.

    python scripts/plot_snapshot_selection.py results/reacher3d/round2/selection-s*.json \\
        --out docs/img/reacher3d-snapshot-selection.png

Reads the records ``scripts/select_snapshot.py`` writes; draws nothing it did not measure.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def main(argv: list[str] | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("records", type=Path, nargs="+", help="select_snapshot.py JSON records, one per run")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)

    fig, ax = plt.subplots(figsize=(7, 4))
    for path in args.records:
        record = json.loads(path.read_text(encoding="utf-8"))
        scores = sorted((int(e), s) for e, s in record["scores"].items())
        episodes = [e for e, _ in scores]
        rates = [100 * s["successes"] / s["episodes"] for _, s in scores]
        (line,) = ax.plot(episodes, rates, marker="o", label=Path(record["run_dir"]).name)
        chosen = record.get("chosen_episode")
        if chosen is not None:
            best = dict(scores)[chosen]
            ax.plot([chosen], [100 * best["successes"] / best["episodes"]], marker="*", markersize=16,
                    color=line.get_color(), markeredgecolor="black")
    n = {json.loads(p.read_text(encoding="utf-8"))["episodes"] for p in args.records}
    ax.set_xlabel("training episode of the snapshot")
    ax.set_ylabel(f"success on the first {'/'.join(map(str, sorted(n)))} validation tasks (%)")
    ax.set_title("snapshots scored on validation; ★ the one kept (most successes, ties: latest)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

"""Success against maze size (the scaling series) from ``hide report`` records, one line per row.

    python scripts/plot_scaling.py results/baselines/ball-test.json --out results/baselines/ball-scaling.png
    python scripts/plot_scaling.py results/baselines/ant-scaling-test.json \
        --out results/baselines/ant-scaling.png --title "ant: scaling series (test split)"

The x axis is the nominal floor-area increase over the complex maze (0 = ``complex/training``); error bars
are the rows' pooled 95 % Wilson intervals.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

SCALING = {"complex/training": 0, "scaling/+50": 50, "scaling/+100": 100, "scaling/+200": 200,
           "scaling/+300": 300}


def rows_by_label(records: list[dict]) -> dict[str, dict]:
    """Each row label's per-set summaries, merged over the records (a row may be split over several runs of
    ``hide report``, e.g. the paper's sets in one record and the scaling series in another). A label that
    names a different seed count on some set keeps the first record's entry for that set."""
    merged: dict[str, dict] = {}
    for record in records:
        for row in record["rows"]:
            summary = merged.setdefault(canonical_label(row["label"]), {})
            for name, entry in row["summary"].items():
                summary.setdefault(name, entry)
    return merged


def canonical_label(label: str) -> str:
    """The row label without a trailing seed note such as ``(seed 0)`` or ``(3 seeds)``."""
    head, sep, tail = label.rpartition(" (")
    return head if sep and "seed" in tail else label


def plot(records: list[dict], out: Path, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.0))
    for label, summary in rows_by_label(records).items():
        present = [s for s in SCALING if s in summary]
        xs = [SCALING[s] for s in present]
        ys = [100 * summary[s]["success_mean"] for s in present]
        lo = [y - 100 * summary[s]["ci95"][0] for y, s in zip(ys, present, strict=True)]
        hi = [100 * summary[s]["ci95"][1] - y for y, s in zip(ys, present, strict=True)]
        ax.errorbar(xs, ys, yerr=[lo, hi], marker="o", capsize=3, label=label)
    ax.axhline(50, color="grey", ls=":", lw=0.8)
    ax.set_xlabel("floor area over the complex maze (%)")
    ax.set_ylabel("success % (pooled 95 % interval)")
    ax.set_ylim(-2, 102)
    ax.set_xticks(list(SCALING.values()))
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("records", nargs="+", type=Path, help="hide report JSON files")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--title", default="scaling series (test split)")
    args = parser.parse_args()
    print(plot([json.loads(p.read_text()) for p in args.records], args.out, args.title))


if __name__ == "__main__":
    main()

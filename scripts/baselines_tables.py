"""Markdown tables, one per group of sets, from ``hide report`` records (for docs/results/baselines.md).

    python scripts/baselines_tables.py results/baselines/ball-test.json [more.json …] --groups complex,simple [--paper]
    python scripts/baselines_tables.py results/ablations/ball-complex-test.json --groups complex --paper III

``--paper`` (or ``--paper I``) adds the paper's Table I rows under ours; ``--paper III`` its Table III (the
ablations), under ours where the columns are the paper's (the ant's simple suite), else as a table of its own.

Several records (same split) are one table: their rows in the order given; a set missing from a record
leaves that record's rows out of the table for that set's group.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from hide.agents.eval_sets import SUITE_SETS
from hide.comparison import PAPER_TABLE_I, PAPER_TABLE_III, markdown_table, paper_markdown


def causes_table(record: dict, sets: list[str]) -> str:
    """Each row's failed episodes by cause (``stuck 3, timeout 2``; ``–`` where none failed)."""
    lines = ["| method | " + " | ".join(sets) + " |", "|---|" + "---|" * len(sets)]
    for row in record["rows"]:
        cells = []
        for name in sets:
            causes = {k: v for k, v in row["summary"][name].get("causes", {}).items() if k != "success" and v}
            cells.append(", ".join(f"{k} {v}" for k, v in sorted(causes.items(), key=lambda kv: -kv[1])) or "–")
        lines.append(f"| {row['label']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("records", type=Path, nargs="+")
    parser.add_argument("--groups", default="complex,simple,harder,scaling")
    parser.add_argument("--paper", nargs="?", const="I", choices=("I", "III"), default=None,
                        help="add the paper's Table I (default) or Table III rows")
    parser.add_argument("--steps", action="store_true", help="steps to goal instead of success")
    parser.add_argument("--causes", action="store_true", help="the failed episodes' causes (summed over seeds)")
    args = parser.parse_args()
    records = [json.loads(p.read_text()) for p in args.records]
    splits = {r["split"] for r in records}
    if len(splits) != 1:
        raise SystemExit(f"the records mix splits {sorted(splits)}")
    for group in args.groups.split(","):
        sets = SUITE_SETS.get(group, [group])
        paper = {"I": PAPER_TABLE_I, "III": PAPER_TABLE_III, None: None}[args.paper]
        beside = paper if paper and any(name in sets for values in paper.values() for name in values) else None
        rows = [row for r in records if all(s in r["sets"] for s in sets) for row in r["rows"]]
        record = {"split": records[0]["split"], "sets": sets, "rows": rows}
        what = ("failures by cause, summed over seeds" if args.causes else
                "steps to goal, successful episodes" if args.steps else "success %")
        print(f"**{group}** ({what})\n")
        if args.causes:
            print(causes_table(record, sets))
        else:
            print(markdown_table(record, None if args.steps else beside, steps=args.steps, sets=sets))
        print()
    if paper and not args.steps and not any(
            name in SUITE_SETS.get(g, [g]) for g in args.groups.split(",") for v in paper.values() for name in v):
        print(f"**the paper's Table {args.paper}** (its sets, not these; success %, mean ± std over seeds)\n")
        print(paper_markdown(paper))
        print()


if __name__ == "__main__":
    main()

"""Markdown tables, one per group of sets, from ``hide report`` records (for docs/results/baselines.md).

    python scripts/baselines_tables.py results/baselines/ball-test.json [more.json …] --groups complex,simple [--paper]

Several records (same split) are one table: their rows in the order given; a set missing from a record
leaves that record's rows out of the table for that set's group.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from hide.agents.eval_sets import SUITE_SETS
from hide.comparison import PAPER_TABLE_I, markdown_table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("records", type=Path, nargs="+")
    parser.add_argument("--groups", default="complex,simple,harder,scaling")
    parser.add_argument("--paper", action="store_true", help="add the paper's Table I rows")
    parser.add_argument("--steps", action="store_true", help="steps to goal instead of success")
    args = parser.parse_args()
    records = [json.loads(p.read_text()) for p in args.records]
    splits = {r["split"] for r in records}
    if len(splits) != 1:
        raise SystemExit(f"the records mix splits {sorted(splits)}")
    for group in args.groups.split(","):
        sets = SUITE_SETS.get(group, [group])
        rows = [row for r in records if all(s in r["sets"] for s in sets) for row in r["rows"]]
        record = {"split": records[0]["split"], "sets": sets, "rows": rows}
        print(f"**{group}** ({'steps to goal, successful episodes' if args.steps else 'success %'})\n")
        print(markdown_table(record, PAPER_TABLE_I if args.paper else None, steps=args.steps, sets=sets))
        print()


if __name__ == "__main__":
    main()

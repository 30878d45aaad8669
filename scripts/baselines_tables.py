"""Markdown tables, one per group of sets, from ``hide report`` records (for docs/results/baselines.md).

    python scripts/baselines_tables.py results/baselines/ball-test.json --groups complex,simple,harder,scaling [--paper]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from agents.eval_sets import SUITE_SETS
from hide_registry.comparison import PAPER_TABLE_I, markdown_table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("record", type=Path)
    parser.add_argument("--groups", default="complex,simple,harder,scaling")
    parser.add_argument("--paper", action="store_true", help="add the paper's Table I rows")
    parser.add_argument("--steps", action="store_true", help="steps to goal instead of success")
    args = parser.parse_args()
    record = json.loads(args.record.read_text())
    for group in args.groups.split(","):
        sets = SUITE_SETS.get(group, [group])
        print(f"**{group}** ({'steps to goal, successful episodes' if args.steps else 'success %'})\n")
        print(markdown_table(record, PAPER_TABLE_I if args.paper else None, steps=args.steps, sets=sets))
        print()


if __name__ == "__main__":
    main()

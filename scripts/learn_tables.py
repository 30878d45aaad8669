"""One ``hide report`` record from several (same split): the first row of each record is joined into one row whose
members are all of theirs (seeds evaluated in separate runs), summarised as ``hide report`` does; rows of other
records (``--with``, e.g. the baselines' record) are appended, optionally only some labels; a label that appears
again is dropped (the first record that has it wins). Prints the markdown
tables per group and writes the joined record.

    python scripts/learn_tables.py results/learn/ball-test-s0.json results/learn/ball-test-s1.json \\
        results/learn/ball-test-s2.json --label "learned reach, no mask (3 seeds)" \\
        --with results/baselines/ball-test.json --out results/learn/ball-test.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from hide.agents.eval_sets import SUITE_SETS
from hide.comparison import markdown_table, summarise_row


def join(records: list[dict[str, Any]], label: str) -> tuple[dict[str, Any], list[str]]:
    """The members of the first row of each of ``records`` as one row called ``label``, on the sets all share."""
    sets = [s for s in records[0]["sets"] if all(s in r["sets"] for r in records)]
    members = [m for r in records for m in r["rows"][0]["members"]]
    return {"label": label, "members": members, "summary": summarise_row(members, sets)}, sets


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("records", type=Path, nargs="+")
    ap.add_argument("--label", required=True)
    ap.add_argument("--with", dest="others", type=Path, action="append", default=[],
                    help="another record whose rows are appended")
    ap.add_argument("--only", default="", help="comma-separated labels of the appended rows to keep (default: all)")
    ap.add_argument("--groups", default="complex,simple,harder")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    from hide.artifact import write_text_atomic

    records = [json.loads(p.read_text()) for p in args.records]
    others = [json.loads(p.read_text()) for p in args.others]
    splits = {r["split"] for r in records + others}
    if len(splits) != 1:
        raise SystemExit(f"the records mix splits {sorted(splits)}")
    row, sets = join(records, args.label)
    keep = {s.strip() for s in args.only.split(",") if s.strip()}
    rows = [row] + [r for o in others for r in o["rows"] if not keep or r["label"] in keep]
    rows = [r for r in rows if any(s in r["summary"] for s in sets)]  # a missing cell reads "not run"
    seen: set[str] = set()
    rows = [r for r in rows if not (r["label"] in seen or seen.add(r["label"]))]  # a label twice: the first
    joined = {"split": records[0]["split"], "sets": sets, "rows": rows,
              "sources": [str(p) for p in args.records + args.others]}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(args.out, json.dumps(joined, indent=2) + "\n")
    for group in args.groups.split(","):
        group_sets = [s for s in SUITE_SETS.get(group, [group]) if s in sets]
        print(f"**{group}** (success %)\n")
        print(markdown_table(joined, sets=group_sets))
        print()
    print("**steps to goal** (successful episodes)\n")
    print(markdown_table(joined, steps=True))


if __name__ == "__main__":
    main()

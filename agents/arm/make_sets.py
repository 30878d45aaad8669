"""Regenerate a bundled random table set: ``python -m hide.agents.arm.make_sets --set simple|complex``.

The recipes (count, seed, obstacle density) are :data:`hide.agents.arm.table.RANDOM_SETS`; the command
that made each file is in its header.
"""

from __future__ import annotations

import argparse

from hide.agents.arm.table import RANDOM_SETS, write_random_set


def main(argv: list[str] | None = None) -> None:
    """Parse ``argv`` and write the chosen set (default: over its bundled data file)."""
    parser = argparse.ArgumentParser(prog="python -m hide.agents.arm.make_sets",
                                     description="Regenerate a bundled random table-layout set.")
    parser.add_argument("--set", choices=sorted(RANDOM_SETS), required=True, dest="name")
    parser.add_argument("--out", default=None, help="output .maze file (default: the bundled data file)")
    args = parser.parse_args(argv)
    path = write_random_set(args.name, args.out)
    print(f"wrote {RANDOM_SETS[args.name].count} layouts to {path}")


if __name__ == "__main__":
    main()

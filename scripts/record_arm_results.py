"""Record an arm push-controller run's table evaluations in its exported manifest (before ``hide import``).

    .venv/bin/python scripts/record_arm_results.py runs/arm-table-bc-s1 \
        results/arm-bc-s1-table-simple-random.json results/arm-bc-s1-table-complex-random.json

Each file is a ``hide eval --json`` record of ``agent/ball-arm`` in that run's scratch registry
(``scripts/reproduce_arm.sh`` step 2); the manifest keeps its summary (not the per-episode records).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def main() -> None:
    from hide.cli.report import record_results

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("evals", type=Path, nargs="+")
    args = parser.parse_args()
    sets, adapter, episodes = {}, None, set()
    for path in args.evals:
        record = json.loads(path.read_text())
        name = "table/" + Path(record["mazes"]).stem.removeprefix("table-")
        sets[name] = {k: record[k] for k in ("episodes", "successes", "success_rate", "mean_steps_success",
                                             "causes", "seed", "max_steps", "mazes")}
        adapter = record.get("adapter")
        episodes.add(record["episodes"])
    n = episodes.pop() if len(episodes) == 1 else "<N>"
    record_results(args.run, {
        "under": f"planner/ball@1 via agent/ball-arm (adapter {json.dumps(adapter)})",
        "command": f"hide eval agent/ball-arm --mazes agents/data/table-<set>-random.maze --episodes {n} "
                   "--max-steps 500 --seed 0",
        "sets": sets})
    print(f"recorded {sorted(sets)} in {args.run}/export/controller/manifest.json")


if __name__ == "__main__":
    main()

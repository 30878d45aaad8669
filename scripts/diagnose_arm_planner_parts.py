#!/usr/bin/env python
"""Which part of a fine-tuned arm planner changed its results: the passability, or the value map and window.

Loads a ``hide train arm --maze random`` run's config, builds its planner (the ``planner_init`` start), replaces
either the reachability map's weights (``--part reach``), every other part's (``--part other``) or all of them
(``--part all``) with those of a snapshot, and runs the run's own greedy training evaluation (its evaluation
layouts, never a validation or test set)::

    python scripts/diagnose_arm_planner_parts.py results/arm-learn/reach-s0 \\
        results/arm-learn/reach-s0/planner-000025.safetensors --part reach

(``results/arm-learn/choices.md``, amendment 2: episode 25's passability 0 / 10, its value map and window 6 / 10,
the start 5 / 10 with ``--part none``.)
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from safetensors.torch import load_file

from hide.training.hac import TrainConfig, Trainer


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("snapshot", type=Path, help="a planner snapshot (<run_dir>/snapshots/planner-N.safetensors)")
    ap.add_argument("--part", choices=("reach", "other", "all", "none"), required=True,
                    help="which weights come from the snapshot (the rest stay the run's start)")
    args = ap.parse_args()
    config = TrainConfig.from_dict(json.loads((args.run_dir / "checkpoint.json").read_text())["config"])
    with tempfile.TemporaryDirectory(prefix="hide-parts-") as tmp:
        trainer = Trainer(config, tmp)  # a fresh run dir: the planner as it starts
        start = {k: v.clone() for k, v in trainer.planner.state_dict().items()}
        snap = load_file(str(args.snapshot))
        take = {"reach": lambda k: k.startswith("reachability"), "other": lambda k: not k.startswith("reachability"),
                "all": lambda k: True, "none": lambda k: False}[args.part]
        trainer.planner.load_state_dict({k: snap[k] if take(k) else start[k] for k in start})
        result = trainer.greedy_eval()
    print(json.dumps({"run_dir": str(args.run_dir), "snapshot": str(args.snapshot), "part": args.part,
                      "successes": result.successes, "episodes": result.episodes, "causes": result.causes}))


if __name__ == "__main__":
    main()

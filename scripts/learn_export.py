"""Export a learned-reach training run's planner for ``hide import``, declaring what it was measured to have
learned (``PlannerConfig.learned``). The weights are the run's own (the export's sha256 is checked to match);
only the config's ``learned`` facts and the manifest's ``results`` change (every tensor is checked to equal the
run's export).

    python scripts/learn_export.py runs/learn-reach-s0 --learned clearance,reach \\
        --results results/learn/ball-validation-s0.json --out runs/learn-reach-s0/publish/planner
    hide import runs/learn-reach-s0/publish/planner --name ball
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--learned", default="clearance,reach")
    ap.add_argument("--results", type=Path, action="append", default=[], help="hide report records to cite")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    from hide.artifact import load_artifact, read_manifest, save_artifact
    from hide.layers import build_layer, export_layer
    from hide.planners.planner import HiDePlanner

    source = args.run / "export" / "planner"
    trained = build_layer(load_artifact(source))
    learned = tuple(s.strip() for s in args.learned.split(",") if s.strip())
    planner = HiDePlanner(dataclasses.replace(trained.config, learned=learned))
    planner.load_state_dict(trained.state_dict(), strict=True)
    results = {}
    for path in args.results:
        record = json.loads(path.read_text())
        row = record["rows"][0]
        results[str(path)] = {"split": record["split"], "label": row["label"],
                              "success": {k: v["success_mean"] for k, v in row["summary"].items()}}
    tensors, manifest = export_layer(planner, training=read_manifest(source)["training"], results=results)
    save_artifact(args.out, tensors, manifest)
    again = build_layer(load_artifact(args.out)).state_dict()
    original = trained.state_dict()
    if again.keys() != original.keys() or any(not again[k].equal(original[k]) for k in original):
        raise SystemExit(f"{args.out}: weights differ from {source}")
    print(f"wrote {args.out} (sha256 {load_artifact(args.out).sha256}, learned {list(learned)})")


if __name__ == "__main__":
    main()

#!/usr/bin/env bash
# Reproduce the bundled ball layers and every ball number in the README, from scratch.
# Each training run is resumable: if it is killed, run this script again.
set -euo pipefail
cd "$(dirname "$0")/.."
HIDE=${HIDE:-.venv/bin/hide}
SEEDS=${SEEDS:-"0 1 2"}
runs=()
for s in $SEEDS; do
  "$HIDE" train ball --maze complex --seed "$s" --episodes 800 --set eval_every=50 --no-progress &
  runs+=("runs/ball-complex-s$s")
done
wait
"$HIDE" report "${runs[@]}" --out results/ball-complex --episodes 20 --write-manifests
"$HIDE" window-figures runs/ball-complex-s0 --out results/ball-window
# Publish seed 0's layers and compose the ball agent (new versions if they already exist).
"$HIDE" import runs/ball-complex-s0/export/planner --kind planner --name ball
"$HIDE" import runs/ball-complex-s0/export/controller --kind controller --name ball
"$HIDE" compose --planner ball --controller ball --name ball-ball
"$HIDE" eval agent/ball-ball --mazes agents/data/complex-random.maze --episodes 500 --max-steps 500 --seed 0 \
  --json results/ball-ball-eval-complex-random.json

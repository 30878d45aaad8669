#!/usr/bin/env bash
# Reproduce the bundled ball layers and every ball number in the README, from scratch.
# Training runs are resumable: if this script is killed, run it again.
set -euo pipefail
cd "$(dirname "$0")/.."
HIDE=${HIDE:-.venv/bin/hide}

# The published configuration (defaults: 300 episodes, window_loss=both), three seeds side by side.
for s in 0 1 2; do
  "$HIDE" train ball --maze complex --seed "$s" --set eval_every=50 --run-dir "runs/ball-complex-both-s$s" --no-progress &
done
wait
"$HIDE" report runs/ball-complex-both-s0 runs/ball-complex-both-s1 runs/ball-complex-both-s2 \
  --out results/ball-complex-both --episodes 20 --write-manifests
"$HIDE" window-figures runs/ball-complex-both-s0 --out results/ball-window

# Ablations: the window trained by the Bellman error only (800 episodes), and by likelihood only.
for s in 0 1 2; do
  "$HIDE" train ball --maze complex --seed "$s" --episodes 800 --set eval_every=50 --set window_loss=bellman \
    --run-dir "runs/ball-complex-s$s" --no-progress &
done
wait
"$HIDE" report runs/ball-complex-s0 runs/ball-complex-s1 runs/ball-complex-s2 --out results/ball-complex --episodes 20
"$HIDE" train ball --maze complex --seed 0 --set eval_every=50 --set window_loss=likelihood \
  --run-dir runs/ball-complex-likelihood-s0 --no-progress
"$HIDE" window-figures runs/ball-complex-likelihood-s0 --out results/ball-window-likelihood

# Publish seed 0's layers and compose the ball agent (new versions if they already exist).
"$HIDE" import runs/ball-complex-both-s0/export/planner --kind planner --name ball
"$HIDE" import runs/ball-complex-both-s0/export/controller --kind controller --name ball
"$HIDE" compose --planner ball --controller ball --name ball-ball
"$HIDE" eval agent/ball-ball --mazes agents/data/complex-random.maze --episodes 500 --max-steps 500 --seed 0 \
  --json results/ball-ball-eval-complex-random.json

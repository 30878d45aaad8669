#!/usr/bin/env bash
# Reproduce the bundled ball layers and every ball number in the README, from scratch.
# Training runs are resumable: if this script is killed, run it again.
set -euo pipefail
cd "$(dirname "$0")/.."
HIDE=${HIDE:-.venv/bin/hide}
# The seeds run side by side as tasks on a local Ray (pip install 'hide[ray]'); SWEEP_BACKEND=sequential runs
# them one after the other instead. A killed sweep keeps its finished seeds; the others resume from their checkpoints.
SWEEP=("--backend" "${SWEEP_BACKEND:-ray}" "--num-cpus" "${SWEEP_CPUS:-3}")

# The published configuration (defaults: 300 episodes, window_loss=both), three seeds side by side.
"$HIDE" sweep train ball --maze complex --seed 0 --seed 1 --seed 2 --set eval_every=50 \
  --run-dir 'runs/ball-complex-both-s{seed}' --out runs/sweeps/ball-complex-both "${SWEEP[@]}"
"$HIDE" report runs/ball-complex-both-s0 runs/ball-complex-both-s1 runs/ball-complex-both-s2 \
  --out results/ball-complex-both --episodes 20 --write-manifests
"$HIDE" window-figures runs/ball-complex-both-s0 --out results/ball-window

# Ablations: the window trained by the Bellman error only (800 episodes), and by likelihood only.
"$HIDE" sweep train ball --maze complex --seed 0 --seed 1 --seed 2 --episodes 800 --set eval_every=50 \
  --set window_loss=bellman --run-dir 'runs/ball-complex-s{seed}' --out runs/sweeps/ball-complex "${SWEEP[@]}"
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

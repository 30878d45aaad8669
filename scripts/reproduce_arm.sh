#!/usr/bin/env bash
# Reproduce controller/arm, agent/ball-arm and the arm table in the README.
# Training runs are resumable: if this script is killed, run it again.
set -euo pipefail
cd "$(dirname "$0")/.."
HIDE=${HIDE:-.venv/bin/hide}
SEEDS=${SEEDS:-"0 1 2"}
EPISODES=${EPISODES:-100}   # evaluation episodes per table set: its first N layouts (500 for the whole set)
suffix=""; [ "$EPISODES" = 100 ] || suffix="-$EPISODES"   # results/arm-s1-table-simple-random-500.json

# 1. The push controller on the empty table, three seeds (scripted demonstrations, then DDPG + HER).
for s in $SEEDS; do
  "$HIDE" train arm --seed "$s" --run-dir "runs/arm-table-s$s" --no-progress
done

# 2. Each seed's controller under the bundled ball planner (4 m cells) through the recorded 80x adapter,
#    in a scratch registry, evaluated greedily on both 500-layout table sets.
mkdir -p results
for s in $SEEDS; do
  reg="runs/arm-registry-s$s"
  rm -rf "$reg" && mkdir -p "$reg" && cp -r models/planner "$reg/"
  "$HIDE" import "runs/arm-table-s$s/export/controller" --kind controller --name arm --registry "$reg"
  "$HIDE" compose --planner ball --controller arm --adapter auto --registry "$reg"
  for set in simple complex; do
    "$HIDE" eval agent/ball-arm --registry "$reg" --mazes "agents/data/table-$set-random.maze" \
      --episodes "$EPISODES" --max-steps 500 --seed 0 --json "results/arm-s$s-table-$set-random$suffix.json"
  done
done
.venv/bin/python scripts/results_table.py evals results/arm-s*-table-simple-random$suffix.json
.venv/bin/python scripts/results_table.py evals results/arm-s*-table-complex-random$suffix.json

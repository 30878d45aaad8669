#!/usr/bin/env bash
# Reproduce controller/arm, agent/ball-arm and the arm table in the README.
# Training runs are resumable: if this script is killed, run it again.
set -euo pipefail
cd "$(dirname "$0")/.."
HIDE=${HIDE:-.venv/bin/hide}
SEEDS=${SEEDS:-"0 1 2"}
EPISODES=${EPISODES:-100}   # evaluation episodes per table set: its first N layouts (500 for the whole set)
suffix=""; [ "$EPISODES" = 100 ] || suffix="-$EPISODES"   # results/arm-s1-table-simple-random-500.json

# 1. The push controller on the empty table, three seeds (scripted demonstrations, then DDPG + HER;
#    1000 episodes each, PushTrainConfig's defaults).
for s in $SEEDS; do
  "$HIDE" train arm --seed "$s" --run-dir "runs/arm-table-s$s" --no-progress
done

# 2. Each seed's controller under the bundled ball planner (4 m cells) through the recorded adapter
#    (scale 80, 2.5 cm obstacle clearance, one free cell of table around the grid), in a scratch
#    registry, evaluated greedily on the table sets (their first EPISODES layouts).
mkdir -p results
for s in $SEEDS; do
  reg="runs/arm-registry-s$s"
  rm -rf "$reg" && mkdir -p "$reg" && cp -r models/planner "$reg/"
  "$HIDE" import "runs/arm-table-s$s/export/controller" --kind controller --name arm --registry "$reg"
  "$HIDE" compose --planner ball --controller arm --adapter auto --margin 1 --registry "$reg"
  for set in simple complex; do
    "$HIDE" eval agent/ball-arm --registry "$reg" --mazes "agents/data/table-$set-random.maze" \
      --episodes "$EPISODES" --max-steps 500 --seed 0 --json "results/arm-s$s-table-$set-random$suffix.json"
  done
done
.venv/bin/python scripts/results_table.py evals results/arm-s*-table-simple-random$suffix.json
.venv/bin/python scripts/results_table.py evals results/arm-s*-table-complex-random$suffix.json

# 3. References: the ball planner on the hand-written pusher the demonstrations came from (same adapter),
#    and the previous controller (controller/arm@1, 700 episodes of the slower pusher's demonstrations)
#    under today's composition (corner escape, margin 1): what the composition alone changed.
.venv/bin/python scripts/arm_scripted_baseline.py --episodes "$EPISODES" --max-steps 500 \
  --out "results/arm-scripted-baseline$suffix.json"
for set in simple complex; do
  "$HIDE" eval --planner ball --controller arm@1 --adapter auto --margin 1 --mazes "agents/data/table-$set-random.maze" \
    --episodes "$EPISODES" --max-steps 500 --seed 0 --json "results/arm-v1-escape-margin1-table-$set-random$suffix.json"
done

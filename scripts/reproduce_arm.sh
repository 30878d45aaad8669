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
#    1000 episodes each): PushTrainConfig's defaults (behaviour cloning unfiltered, runs/arm-table-bc-sS:
#    the published recipe) and, for comparison, the Q-filtered variant (runs/arm-table-sS).
for s in $SEEDS; do
  "$HIDE" train arm --seed "$s" --run-dir "runs/arm-table-bc-s$s" --no-progress
  "$HIDE" train arm --seed "$s" --run-dir "runs/arm-table-s$s" --set q_filter=true --no-progress
done

# 2. Each seed's controller under the bundled ball planner (4 m cells) through the recorded adapter
#    (scale 80, 2.5 cm obstacle clearance, one free cell of table around the grid), in a scratch
#    registry, evaluated greedily on the table sets (their first EPISODES layouts).
#    results/arm-bc-sS-table-<set>-random.json (unfiltered) and results/arm-sS-... (Q-filtered).
mkdir -p results
for s in $SEEDS; do
  for variant in bc- ""; do
    reg="runs/arm-registry-${variant}s$s"
    rm -rf "$reg" && mkdir -p "$reg" && cp -r models/planner "$reg/"
    "$HIDE" import "runs/arm-table-${variant}s$s/export/controller" --kind controller --name arm --registry "$reg"
    "$HIDE" compose --planner ball --controller arm --adapter auto --margin 1 --registry "$reg"
    for set in simple complex; do
      "$HIDE" eval agent/ball-arm --registry "$reg" --mazes "agents/data/table-$set-random.maze" \
        --episodes "$EPISODES" --max-steps 500 --seed 0 --json "results/arm-${variant}s$s-table-$set-random$suffix.json"
    done
  done
done
for variant in bc- ""; do
  .venv/bin/python scripts/results_table.py evals results/arm-${variant}s?-table-simple-random$suffix.json \
    results/arm-${variant}s?-table-complex-random$suffix.json
done

# 3. References: the ball planner on the hand-written pusher the demonstrations came from (same adapter),
#    and the previous controller (controller/arm@1, 700 episodes of the slower pusher's demonstrations)
#    under today's composition (corner escape, margin 1): what the composition alone changed.
.venv/bin/python scripts/arm_scripted_baseline.py --episodes "$EPISODES" --max-steps 500 \
  --out "results/arm-scripted-baseline$suffix.json"
for set in simple complex; do
  "$HIDE" eval --planner ball --controller arm@1 --adapter auto --margin 1 --mazes "agents/data/table-$set-random.maze" \
    --episodes "$EPISODES" --max-steps 500 --seed 0 --json "results/arm-v1-escape-margin1-table-$set-random$suffix.json"
done

# 4. Learning curves, and how low each controller travels away from the cube (the Q-filter's shortcut)
#    on the empty table.
.venv/bin/python scripts/plot_arm_curves.py $(for s in $SEEDS; do echo runs/arm-table-bc-s$s; done) --out results/arm-curves.png
.venv/bin/python scripts/plot_arm_curves.py $(for s in $SEEDS; do echo runs/arm-table-s$s; done) \
  --out results/arm-curves-qfilter.png
.venv/bin/python scripts/arm_travel_height.py --controller scripted \
  $(for s in $SEEDS; do echo --controller runs/arm-table-s$s/export/controller --controller runs/arm-table-bc-s$s/export/controller; done) \
  --out results/arm-travel-height.json

# 5. Publish: seed 1 of the unfiltered runs (best mean of the two sets' first 100 layouts), its results in
#    the manifest, composed with the bundled ball planner; then all 500 layouts of both sets and the videos.
.venv/bin/python scripts/record_arm_results.py runs/arm-table-bc-s1 \
  results/arm-bc-s1-table-simple-random.json results/arm-bc-s1-table-complex-random.json
"$HIDE" import runs/arm-table-bc-s1/export/controller --kind controller --name arm          # controller/arm@2
"$HIDE" compose --planner ball --controller arm@2 --name ball-arm --adapter auto --margin 1  # agent/ball-arm@2
for set in simple complex; do
  "$HIDE" eval agent/ball-arm@2 --mazes "agents/data/table-$set-random.maze" --episodes 500 --max-steps 500 \
    --seed 0 --json "results/arm-bc-s1-table-$set-random-500.json"
done
"$HIDE" video agent/ball-arm@2 --mazes agents/data/table-simple-random.maze --find success --every 4 --size 256 \
  --out docs/img/ball-arm-success.gif
"$HIDE" video agent/ball-arm@2 --mazes agents/data/table-simple-random.maze --find failure --every 8 --size 256 \
  --out docs/img/ball-arm-failure.gif

# 6. The other two unfiltered seeds on all 500 simple layouts (their scratch registries from step 2).
for s in 0 2; do
  "$HIDE" eval agent/ball-arm --registry "runs/arm-registry-bc-s$s" --mazes agents/data/table-simple-random.maze \
    --episodes 500 --max-steps 500 --seed 0 --json "results/arm-bc-s$s-table-simple-random-500.json"
done

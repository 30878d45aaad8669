#!/usr/bin/env bash
# Reproduce controller/arm@3, agent/ball-arm@3 and the arm table in the README.
# Training runs are resumable: if this script is killed, run it again.
# Earlier recipes (cloning the demonstrations only, Q-filtered or not; controller/arm@2) are reproduced by
# this script at commit 2767cba; the first pusher-labelled round (before the pusher's continuous descent,
# results/arm-dagger-*) at commit 1f523a3.
set -euo pipefail
cd "$(dirname "$0")/.."
HIDE=${HIDE:-.venv/bin/hide}
SEEDS=${SEEDS:-"0 1 2"}
PUBLISH=${PUBLISH:-1}       # the seed published as controller/arm@3 (best mean over the two sets' first 100 layouts)
EPISODES=${EPISODES:-100}   # evaluation episodes per table set: its first N layouts (500 for the whole set)
suffix=""; [ "$EPISODES" = 100 ] || suffix="-$EPISODES"   # results/arm-pusher-reach-s0-table-simple-random-500.json

# 1. The push controller on the empty table, three seeds, PushTrainConfig's defaults: 200 episodes of the
#    scripted pusher, then DDPG + HER on the policy's own experience, with a behaviour-cloning term toward
#    the pusher's action on every sampled state (bc_labels=pusher); 1000 episodes each.
for s in $SEEDS; do
  "$HIDE" train arm --seed "$s" --run-dir "runs/arm-table-pusher-s$s" --no-progress
done

# 2. Each seed's controller under the bundled ball planner (4 m cells) in a scratch registry, through the
#    recorded adapter: scale 80, 2.5 cm obstacle clearance, one free cell of table around the grid, and
#    subgoals cut to 8 cm ahead (the controller's training range; agent/ball-arm). Ablation: the same
#    without the cut (agent/ball-arm-noreach). Greedy, the sets' first EPISODES layouts:
#    results/arm-pusher-reach-sS-table-<set>-random.json and results/arm-pusher-sS-... (no cut).
mkdir -p results
for s in $SEEDS; do
  reg="runs/arm-registry-pusher-s$s"
  rm -rf "$reg" && mkdir -p "$reg" && cp -r models/planner "$reg/"
  "$HIDE" import "runs/arm-table-pusher-s$s/export/controller" --kind controller --name arm --registry "$reg"
  "$HIDE" compose --planner ball --controller arm --adapter auto --margin 1 --reach 0.08 --registry "$reg"
  "$HIDE" compose --planner ball --controller arm --adapter auto --margin 1 --name ball-arm-noreach --registry "$reg"
  for set in simple complex; do
    "$HIDE" eval agent/ball-arm --registry "$reg" --mazes "agents/data/table-$set-random.maze" \
      --episodes "$EPISODES" --max-steps 500 --seed 0 --json "results/arm-pusher-reach-s$s-table-$set-random$suffix.json"
    "$HIDE" eval agent/ball-arm-noreach --registry "$reg" --mazes "agents/data/table-$set-random.maze" \
      --episodes "$EPISODES" --max-steps 500 --seed 0 --json "results/arm-pusher-s$s-table-$set-random$suffix.json"
  done
done
for variant in pusher-reach pusher; do
  .venv/bin/python scripts/results_table.py evals results/arm-${variant}-s?-table-simple-random$suffix.json \
    results/arm-${variant}-s?-table-complex-random$suffix.json
done

# 3. Reference: the ball planner on the hand-written pusher itself, without and with the 8 cm cut.
.venv/bin/python scripts/arm_scripted_baseline.py --episodes "$EPISODES" --max-steps 500 \
  --out "results/arm-scripted-baseline$suffix.json"
.venv/bin/python scripts/arm_scripted_baseline.py --episodes "$EPISODES" --max-steps 500 --reach 0.08 \
  --out "results/arm-scripted-baseline-reach$suffix.json"

# 4. Learning curves.
.venv/bin/python scripts/plot_arm_curves.py $(for s in $SEEDS; do echo runs/arm-table-pusher-s$s; done) \
  --out results/arm-curves.png

# 5. Publish seed PUBLISH, its results in the manifest, composed with the bundled ball planner through the
#    same adapter; then all 500 layouts of both sets and the videos.
.venv/bin/python scripts/record_arm_results.py "runs/arm-table-pusher-s$PUBLISH" \
  "results/arm-pusher-reach-s$PUBLISH-table-simple-random.json" "results/arm-pusher-reach-s$PUBLISH-table-complex-random.json"
"$HIDE" import "runs/arm-table-pusher-s$PUBLISH/export/controller" --kind controller --name arm      # controller/arm@3
"$HIDE" compose --planner ball --controller arm@3 --name ball-arm --adapter auto --margin 1 --reach 0.08  # agent/ball-arm@3
for set in simple complex; do
  "$HIDE" eval agent/ball-arm@3 --mazes "agents/data/table-$set-random.maze" --episodes 500 --max-steps 500 \
    --seed 0 --json "results/arm-pusher-reach-s$PUBLISH-table-$set-random-500.json"
done
"$HIDE" video agent/ball-arm@3 --mazes agents/data/table-simple-random.maze --find success --every 4 --size 256 \
  --out docs/img/ball-arm-success.gif
"$HIDE" video agent/ball-arm@3 --mazes agents/data/table-complex-random.maze --find failure --every 8 --size 256 \
  --out docs/img/ball-arm-failure.gif

# 6. The other two seeds on all 500 layouts of both sets (their scratch registries from step 2).
for s in $(echo "$SEEDS" | tr ' ' '\n' | grep -vx "$PUBLISH"); do
  for set in simple complex; do
    "$HIDE" eval agent/ball-arm --registry "runs/arm-registry-pusher-s$s" --mazes "agents/data/table-$set-random.maze" \
      --episodes 500 --max-steps 500 --seed 0 --json "results/arm-pusher-reach-s$s-table-$set-random-500.json"
  done
done

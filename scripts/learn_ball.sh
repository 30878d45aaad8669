#!/usr/bin/env bash
# Issue #19, the ball: a planner without the line-of-sight mask, its reachability learned from subgoal outcomes.
# Reproduces every run and table of research/learning.md. Run from the repository root (bundled registry).
# Choices (recipe, budget, seed to publish) were made on the validation split and committed in
# results/learn/choices.md before the one test-split run. Each step resumes if killed (training checkpoints,
# hide report's .partial.json). One training run at a time, 1 torch thread.
set -euo pipefail
HIDE=${HIDE:-hide}
PY=${PY:-python}
export OMP_NUM_THREADS=1
mkdir -p results/learn

# 1. Diagnosis: the published planner with its mask switched off (validation layouts).
$PY scripts/learn_diagnose.py --episodes 100 --out results/learn/diagnosis-published.json

# 2. Training: the planner over a new random 8x8 layout every episode, on the frozen published controller/ball@2
#    (every subgoal is tested; a miss is penalised and labelled), no line-of-sight mask, the learned reachability map.
train() {  # seed
  nice -n 5 $HIDE train ball --maze random --seed "$1" --episodes 100 --run-dir "runs/learn-reach-s$1" \
    --set controller_from=controller/ball@2 --set planner_layer.line_of_sight=false \
    --set planner_layer.reach_map=true --set planner_updates=20 --set planner_batch=128 --set eval_every=25 \
    --set window_loss=both --no-progress
}
for s in 0 1 2; do train "$s"; done
$PY scripts/learn_diagnose.py --skip-published --run runs/learn-reach-s0 --out results/learn/diagnosis-replay.json

# 3. Validation (choices): each seed in its own record (they ran beside the training of the next seed), the
#    published planner in seed 0's; joined into one table. Rule for the seed to publish: results/learn/choices.md.
report() {  # seed split
  $HIDE report --out "results/learn/ball-$2-s$1" --sets complex,simple,harder --split "$2" \
    --row "learned reach s$1=run:runs/learn-reach-s$1" "${@:3}"
}
report 0 validation --row "published planner/ball@2 (mask)=planner/ball@2+controller/ball@2"
report 1 validation
report 2 validation
$PY scripts/learn_tables.py results/learn/ball-validation-s{0,1,2}.json --label "learned reachability, no mask (3 seeds)" \
  --with results/learn/ball-validation-s0.json --only "published planner/ball@2 (mask)" \
  --out results/learn/ball-validation.json > results/learn/ball-validation.md
$PY scripts/learn_window_ablation.py runs/learn-reach-s0 --split validation \
  --out results/learn/window-ablation-validation-s0.json

# 4. Test (once, after results/learn/choices.md was committed). The baseline rows are the baselines' own test run
#    (results/baselines/ball-test.json: controller/ball@1 = controller/ball@2 byte for byte, same episodes).
for s in 0 1 2; do report "$s" test; done
$PY scripts/learn_tables.py results/learn/ball-test-s{0,1,2}.json --label "learned reachability, no mask (3 seeds)" \
  --with results/baselines/ball-test.json --with results/baselines/ball-rrt-s-star-test.json \
  --out results/learn/ball-test.json > results/learn/ball-test.md

# 5. The window and the value maps.
$PY scripts/learn_figures.py --planner "published planner/ball@2 (mask)=planner/ball@2" \
  --planner "published, mask off=planner/ball@2?line_of_sight=false" \
  --planner "learned reach s0=run:runs/learn-reach-s0" --out results/learn/figures

# 6. Publish the chosen seed (it won on validation; choices.md): planner/ball@3 and agent/ball-ball@3, not promoted.
if [ "${PUBLISH:-0}" = 1 ]; then
  $PY scripts/learn_export.py runs/learn-reach-s0 --results results/learn/ball-validation-s0.json \
    --results results/learn/ball-test-s0.json --out runs/learn-reach-s0/publish/planner
  $HIDE import runs/learn-reach-s0/publish/planner --name ball
  $HIDE compose --planner planner/ball@3 --controller controller/ball@2
  $PY scripts/write_model_cards.py
fi

# 7. The likelihood window with the same recipe (diagnosis of its stall; validation only, not published).
nice -n 5 $HIDE train ball --maze random --seed 0 --episodes 100 --run-dir runs/learn-reachlik-s0 \
  --set controller_from=controller/ball@2 --set planner_layer.line_of_sight=false \
  --set planner_layer.reach_map=true --set planner_updates=20 --set planner_batch=128 --set eval_every=25 \
  --set window_loss=likelihood --no-progress
$HIDE report --out results/learn/ball-validation-likelihood-s0 --sets complex,simple,harder --split validation \
  --row "learned reach, likelihood window s0=run:runs/learn-reachlik-s0"
$PY scripts/learn_figures.py --planner "learned reach, likelihood window s0=run:runs/learn-reachlik-s0" \
  --out results/learn/figures-likelihood

# 8. Check of the reused baseline rows: shortest path with controller/ball@2 (identical to the baselines' record).
$HIDE report --out results/learn/ball-test-shortest-path-ball2 --sets harder,complex/random --split test \
  --row "shortest path (controller/ball@2)=planner/shortest-path+controller/ball@2"

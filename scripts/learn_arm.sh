#!/usr/bin/env bash
# The arm's planner fine-tuned on top of the frozen push controller (issue 19, the arm; recipe, amendments and
# choices in results/arm-learn/choices.md, results in research/learning-arm.md). Every step is resumable:
# run it again after a kill.
#
#   scripts/learn_arm.sh train S      # train seed S (runs/arm-plan-sS, 150 episodes, a snapshot every 25)
#   scripts/learn_arm.sh select S     # choose its snapshot (50, 100, 150) on the complex validation set
#   scripts/learn_arm.sh test S       # the chosen layer on the complex test set, all 500 layouts, once
#                                     # (SETS="complex simple" for both)
#   ROUND=2 scripts/learn_arm.sh ...  # round 2: the passability learns from misses with contact only
#                                     # (runs/arm-plan-r2-sS, results/arm-learn/r2-*)
#   ROUND=3 scripts/learn_arm.sh ...  # round 3: round 1 started from planner/ball@1 (its line-of-sight mask)
#   ROUND=4 scripts/learn_arm.sh ...  # round 4: round 1 with only jammed misses failing the subgoal test
set -euo pipefail
HIDE=${HIDE:-hide}
PY=${PY:-python}
export OMP_NUM_THREADS=1
out=results/arm-learn
round=${ROUND:-1}
case $round in
  1) tag="" ; init=planner/ball@6 ; recipe=(--set planner.reach_weight=0) ;;     # the passability frozen
  2) tag="r2-" ; init=planner/ball@6 ; recipe=(--set miss_label=contact) ;;      # misses with contact label it
  3) tag="r3-" ; init=planner/ball@1 ; recipe=(--set planner.reach_weight=0) ;;  # round 1 from ball@1
  4) tag="r4-" ; init=planner/ball@6 ; recipe=(--set planner.reach_weight=0 --set miss_test=jam) ;;  # jams fail
  *) echo "ROUND must be 1, 2, 3 or 4" >&2; exit 2 ;;
esac
adapter=(--margin 1 --reach 0.08 --clearance 0.025 --scale 1)
train() {  # seed
  $HIDE train arm --maze random --seed "$1" --episodes 150 --run-dir "runs/arm-plan-${tag}s$1" --no-progress \
    --keep-snapshots --set controller_from=controller/arm@3 --set "planner_init=$init" \
    --set subgoal_threshold=0.00625 --set goal_threshold=0.025 --set random_size=9 --set random_p_free=0.75 \
    --set margin=1 --set controller_reach=0.08 --set episode_step_cap=500 --set planner_noise=0.00625 \
    --set clearance=0.025 "${recipe[@]}" --set planner_updates=20 --set planner_batch=128 \
    --set eval_every=25 --set eval_episodes=10
}
select_seed() {  # seed
  $PY scripts/select_snapshot.py "runs/arm-plan-${tag}s$1" --at "${AT:-50,100,150}" --episodes 100 --max-steps 500 "${adapter[@]}" \
    --tasks agents/data/validation/table-complex-random.maze \
    --json "$out/${tag}selection-s$1.json"
}
test_seed() {  # seed: import the chosen planner into a scratch registry, compose as trained, evaluate once
  reg=${REG:-runs/arm-plan-registry}
  [ -d "$reg" ] || cp -r models "$reg"
  $HIDE import "runs/arm-plan-${tag}s$1/selected/planner" --name "arm-table-${tag}s$1" --registry "$reg"
  $HIDE compose --planner "planner/arm-table-${tag}s$1" --controller controller/arm@3 --name "arm-plan-${tag}s$1" \
    "${adapter[@]}" --registry "$reg"
  for set in ${SETS:-complex}; do
    $HIDE eval "agent/arm-plan-${tag}s$1" --mazes "agents/data/table-$set-random.maze" --episodes 500 --max-steps 500 \
      --seed 0 --registry "$reg" --json "$out/${tag}test-$set-s$1.json"
  done
}
case "${1:-}" in
  train) train "$2" ;;
  select) select_seed "$2" ;;
  test) test_seed "$2" ;;
  *) echo "usage: $0 train|select|test SEED" >&2; exit 2 ;;
esac

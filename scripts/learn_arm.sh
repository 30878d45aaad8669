#!/usr/bin/env bash
# The arm's planner fine-tuned on top of the frozen push controller (issue 19, the arm; recipe and choices in
# results/arm-learn/choices.md, results in docs/results/learning-arm.md). Resumable: run it again after a kill.
#
#   scripts/learn_arm.sh train S     # train seed S (runs/arm-plan-sS, 150 episodes, a snapshot every 25)
set -euo pipefail
HIDE=${HIDE:-hide}
export OMP_NUM_THREADS=1
train() {  # seed
  $HIDE train arm --maze random --seed "$1" --episodes 150 --run-dir "runs/arm-plan-s$1" --no-progress \
    --keep-snapshots --set controller_from=controller/arm@3 --set planner_init=planner/ball@6 \
    --set subgoal_threshold=0.00625 --set goal_threshold=0.025 --set random_size=9 --set random_p_free=0.75 \
    --set margin=1 --set controller_reach=0.08 --set episode_step_cap=500 --set planner_noise=0.00625 \
    --set clearance=0.025 --set planner.reach_weight=0 --set planner_updates=20 --set planner_batch=128 --set eval_every=25 --set eval_episodes=10
}
case "${1:-}" in
  train) train "$2" ;;
  *) echo "usage: $0 train SEED" >&2; exit 2 ;;
esac

#!/usr/bin/env bash
# Issue #19, the ant: the ball's round-2 recipe (scripts/learn_ball_round2.sh) on the ant, with no clearance and
# no line-of-sight mask: the planner alone, trained over random layouts on the frozen controller/ant@3 (the
# controller of agent/ant-ant@4), with the learned reachability map and the value gate. Validation only so far;
# choices in results/learn/round2/ant-choices.md. Every step resumes if killed. 1 torch thread.
set -euo pipefail
HIDE=${HIDE:-hide}
export OMP_NUM_THREADS=1
out=results/learn/round2
for s in ${SEEDS:-0 1 2}; do
  $HIDE train ant --maze random --seed "$s" --episodes 100 --run-dir "runs/learn-ant-vgate-s$s" \
    --set controller_from=controller/ant@3 --set planner_layer.line_of_sight=false \
    --set planner_layer.reach_map=true --set planner_layer.value_gate=relative --set planner_updates=20 \
    --set planner_batch=128 --set eval_every=25 --set window_loss=both --no-progress
  $HIDE report --out "$out/ant-validation-s$s" --sets random-8x8,complex,simple --split validation \
    --row "ant, value-gated reach s$s, no clearance, no mask=run:runs/learn-ant-vgate-s$s"
done
# The published agent and its layers without the clearance, on the same validation episodes.
$HIDE report --out "$out/ant-validation-published" --sets random-8x8,complex,simple --split validation \
  --row "HiDe, 1 m clearance + mask (agent/ant-ant@4)=agent/ant-ant@4" \
  --row "the same layers, mask, no clearance=planner/ant@3+controller/ant@3"

#!/usr/bin/env bash
# Issue #19, the ball, round 2: round 1's recipe (scripts/learn_ball.sh) with the value map gated by the learned
# passability (PlannerConfig.value_gate). Reproduces every run and table of research/learning.md § 7.
# Choices were made on validation and committed in results/learn/round2/choices.md before the one test run.
# Every step resumes if killed (training checkpoints, hide report's .partial.json). 1 torch thread.
# STEP=train SEEDS="1 2" scripts/learn_ball_round2.sh trains only those seeds' value-gated runs (seed 0 is
# planner/ball@6).
set -euo pipefail
HIDE=${HIDE:-hide}
PY=${PY:-python}
export OMP_NUM_THREADS=1
out=results/learn/round2
extra=(--mazes "$out/validation-extra/random-8x8.maze" --mazes "$out/validation-extra/random-10x10.maze"
       --mazes "$out/validation-extra/dense-6x6.maze")

# One training run (round 1's recipe + the gate), run by step 2 below.
train() {  # seed gate
  $HIDE train ball --maze random --seed "$1" --episodes 100 --run-dir "runs/learn-$3-s$1" \
    --set controller_from=controller/ball@2 --set planner_layer.line_of_sight=false \
    --set planner_layer.reach_map=true --set planner_layer.value_gate="$2" --set planner_updates=20 \
    --set planner_batch=128 --set eval_every=25 --set window_loss=both --no-progress
}
if [ "${STEP:-all}" = train ]; then  # STEP=train SEEDS="1 2": only the value-gated runs of those seeds
  for s in ${SEEDS:-0 1 2}; do train "$s" relative vgate; done
  exit 0
fi
# 1. Diagnosis on the extra validation pools: round 1's planner/ball@3, and the same weights with the gate.
$PY scripts/learn_escape.py --planner "planner/ball@3 (round 1, seed 0)=planner/ball@3" \
  --planner "planner/ball@3, value gated at evaluation=planner/ball@3?value_gate=relative" "${extra[@]}" \
  --out "$out/escape-validation-extra.json"

# 2. Training, 3 seeds.
train 0 passability gate   # variant 2a: validation only (Amendment 1 of the choices)
for s in 0 1 2; do train "$s" relative vgate; done

# 3. Validation: the 12 named sets, and the extra pools (with the escape counts).
$HIDE report --out "$out/ball-validation-2a-s0" --sets complex,simple,harder --split validation \
  --row "value gate = q (2a) s0=run:runs/learn-gate-s0"
$PY scripts/learn_escape.py --planner "value gate = q (2a) s0=run:runs/learn-gate-s0" --sets random-10x10 \
  --out "$out/escape-validation-2a-s0.json"
for s in 0 1 2; do
  $HIDE report --out "$out/ball-validation-s$s" --sets complex,simple,harder --split validation \
    --row "value-gated reach s$s=run:runs/learn-vgate-s$s"
done
$PY scripts/learn_tables.py "$out"/ball-validation-s{0,1,2}.json --label "value-gated reach (3 seeds)" \
  --with results/learn/ball-validation-s0.json --out "$out/ball-validation.json" > "$out/ball-validation.md"
$PY scripts/learn_escape.py --planner "value-gated reach s0=run:runs/learn-vgate-s0" \
  --planner "value-gated reach s1=run:runs/learn-vgate-s1" --planner "value-gated reach s2=run:runs/learn-vgate-s2" \
  "${extra[@]}" --sets harder \
  --out "$out/escape-validation-round2.json"

# 4. Test (once, after the choices were committed): the baselines' 16 sets; baseline rows from their own record.
for s in 0 1 2; do
  $HIDE report --out "$out/ball-test-s$s" --sets complex,simple,harder,scaling --split test \
    --row "value-gated reach s$s=run:runs/learn-vgate-s$s"
done
$PY scripts/learn_tables.py "$out"/ball-test-s{0,1,2}.json --label "value-gated reach, no mask (3 seeds)" \
  --groups complex,simple,harder,scaling --with results/baselines/ball-test.json \
  --with results/baselines/ball-rrt-s-star-test.json --with results/learn/ball-test.json \
  --out "$out/ball-test.json" > "$out/ball-test.md"

# 5. Pictures and the window: value maps of round 1 and round 2, Σ by surroundings, and the controller's measured
#    H-step reach by surroundings (the ground truth a window would describe).
$PY scripts/learn_figures.py --planner "round 1, planner/ball@3=planner/ball@3" \
  --planner "round 2, planner/ball@6=planner/ball@6" --out "$out/figures"
$PY scripts/learn_reach_probe.py --out "$out/reach-probe.json"

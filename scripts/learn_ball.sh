#!/usr/bin/env bash
# Issue #19, the ball: a planner without the line-of-sight mask, its reachability learned from subgoal outcomes.
# Reproduces every run and table of docs/results/learning.md. Run from the repository root (bundled registry).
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

# 3. Validation (choices): the three seeds and the published agent.
$HIDE report --out results/learn/ball-validation --sets complex,simple,harder --split validation \
  --row "learned reach (3 seeds)=run:runs/learn-reach-s0,run:runs/learn-reach-s1,run:runs/learn-reach-s2" \
  --row "published planner/ball@2 (mask)=planner/ball@2+controller/ball@2"

# 4. Test (once, after results/learn/choices.md was committed).
seeds() { local spec="$1" out=""; for v in 1 2 3; do out="$out,${spec//@V/@$v}"; done; echo "${out#,}"; }
$HIDE report --out results/learn/ball-test --sets complex,simple,harder --split test \
  --row "learned reach, no mask (3 seeds)=run:runs/learn-reach-s0,run:runs/learn-reach-s1,run:runs/learn-reach-s2" \
  --row "published planner/ball@2 (mask)=planner/ball@2+controller/ball@2" \
  --row "untrained planner (mask)=$(seeds 'planner/ball-init@V+controller/ball@2')" \
  --row "shortest path=planner/shortest-path+controller/ball@2" \
  --row "no planner=planner/direct+controller/ball@2"
$PY scripts/baselines_tables.py results/learn/ball-test.json results/baselines/ball-test.json --groups complex,simple,harder

# 5. The window and the value maps.
$PY scripts/learn_figures.py --planner "published planner/ball@2 (mask)=planner/ball@2" \
  --planner "published, mask off=planner/ball@2?line_of_sight=false" \
  --planner "learned reach s0=run:runs/learn-reach-s0" --out results/learn/figures

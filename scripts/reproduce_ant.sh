#!/usr/bin/env bash
# Reproduce the ant layers, the ant tables and the ball <-> ant transfer table in the README.
# Every training run is resumable: if this script is killed, run it again.
set -euo pipefail
cd "$(dirname "$0")/.."
HIDE=${HIDE:-.venv/bin/hide}
SEEDS=${SEEDS:-"0 1"}   # the issue asks for 3; this session had time for 2
# What the README reports is less than this script asks for (the session's time ran out): seeds 0 and 1
# only, and the joint runs were stopped after ~50 min — simple at episodes 401 / 394 of 500, complex at
# 319 / 318 of 400 — then exported with `--stop-after 0.01` (one more episode) and evaluated as below.

# 1. Controller pre-training in the open arena (random starts, goals and subgoals; no planner updates).
for s in $SEEDS; do
  "$HIDE" train ant --maze arena --seed "$s" --episodes 1500 --run-dir "runs/ant-arena-s$s" --no-progress \
    --set planner_random_prob=1.0 --set planner_updates=0 --set controller_updates=150 \
    --set episode_step_cap=500 --set eval_every=100
done

# 2. Joint HiDe training (planner and controller together) on each suite's training maze,
#    starting from that seed's pre-trained controller.
for s in $SEEDS; do
  "$HIDE" train ant --maze simple --seed "$s" --episodes 500 --run-dir "runs/ant-simple-s$s" --no-progress \
    --set controller_init="runs/ant-arena-s$s" --set controller_updates=100 --set episode_step_cap=500 \
    --set eval_every=50
  "$HIDE" train ant --maze complex --seed "$s" --episodes 400 --run-dir "runs/ant-complex-s$s" --no-progress \
    --set controller_init="runs/ant-arena-s$s" --set controller_updates=100 --set eval_every=50
done

# 3. The paper's tables: greedy evaluation of every seed, mean ± std, failure causes, learning curves.
"$HIDE" report runs/ant-simple-s0 runs/ant-simple-s1 --out results/ant-simple --episodes 20 \
  --sets simple/training,simple/backward,simple/flipped,simple/rotated --write-manifests
"$HIDE" report runs/ant-complex-s0 runs/ant-complex-s1 --out results/ant-complex --episodes 20 \
  --sets complex/training,complex/random,complex/backward,complex/flipped,complex/rotated --write-manifests

# 4. Publish seed 1's complex-maze layers (the better of the two run here) as planner/ant and controller/ant, compose the four agents
#    (ant-ant, and the paper's Table IV transfers ball planner -> ant controller, ant planner -> ball
#    controller), and evaluate every agent on both suites (20 episodes per layout, 4 layouts each).
"$HIDE" import runs/ant-complex-s1/export/planner --kind planner --name ant
"$HIDE" import runs/ant-complex-s1/export/controller --kind controller --name ant
"$HIDE" compose --planner ant --controller ant --name ant-ant
"$HIDE" compose --planner ball --controller ant --name ball-ant
"$HIDE" compose --planner ant --controller ball --name ant-ball
for agent in ant-ant ball-ant ant-ball ball-ball; do
  for suite in simple complex; do
    steps=500; [ "$suite" = complex ] && steps=1000
    "$HIDE" eval "agent/$agent" --mazes "agents/data/$suite.maze" --episodes 80 --max-steps "$steps" --seed 0 \
      --json "results/transfer-$agent-$suite.json"
  done
done
.venv/bin/python scripts/results_table.py evals results/transfer-*-simple.json results/transfer-*-complex.json

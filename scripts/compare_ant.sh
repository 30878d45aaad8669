#!/usr/bin/env bash
# The ant's comparison table (the paper's Table I sets) on the test split: HiDe against the baselines.
# Choices fixed in results/baselines/choices.md before this ran. Run from the repository root.
# A killed run resumes: rerun the same command (finished results are kept in results/baselines/*.partial.json).
# Budget: an ant episode costs ~1-2 s on the 2-core machine, so a row of the 9 sets (1,400 episodes) takes
# 20-40 min; the untrained planner runs one seed on the fixed mazes and three on the random layouts.
set -euo pipefail
HIDE=${HIDE:-hide}
$HIDE report --out results/baselines/ant-test --sets complex,simple --split test --paper \
  --row "HiDe (agent/ant-ant@4)=agent/ant-ant@4" \
  --row "untrained planner (seed 0)=planner/ant-init@1+controller/ant@3?clearance=1" \
  --row "shortest path=planner/shortest-path+controller/ant@3?clearance=1"
INIT="planner/ant-init@1+controller/ant@3?clearance=1,planner/ant-init@2+controller/ant@3?clearance=1"
INIT="$INIT,planner/ant-init@3+controller/ant@3?clearance=1"
# Planners that often fail on the fixed mazes run every failing episode to its 1000-step cap (RRT-S took
# 1,020 s for 100 complex/training episodes): these rows run on the random layouts only.
$HIDE report --out results/baselines/ant-random-test --sets complex/random --split test \
  --row "untrained planner (3 seeds)=$INIT" \
  --row "RRT-S + HiDe controller=planner/rrt-s+controller/ant@3" \
  --row "RRT + HiDe controller=planner/rrt+controller/ant@3" \
  --row "no planner=planner/direct+controller/ant@3"
# The harder random set that the learning issue targets (>= 97 %), for the published agent and shortest path.
$HIDE report --out results/baselines/ant-8x8-test --sets random-8x8 --split test \
  --row "HiDe (agent/ant-ant@4)=agent/ant-ant@4" \
  --row "untrained planner (3 seeds)=$INIT" \
  --row "shortest path=planner/shortest-path+controller/ant@3?clearance=1"

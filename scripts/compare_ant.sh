#!/usr/bin/env bash
# The ant's comparison table (the paper's Table I sets) on the test split: HiDe against the baselines.
# Choices fixed in results/baselines/choices.md before this ran. Run from the repository root.
# A killed run resumes: rerun the same command (finished results are kept in results/baselines/*.partial.json).
set -euo pipefail
HIDE=${HIDE:-hide}
INIT="planner/ant-init@1+controller/ant@3?clearance=1,planner/ant-init@2+controller/ant@3?clearance=1"
INIT="$INIT,planner/ant-init@3+controller/ant@3?clearance=1"
$HIDE report --out results/baselines/ant-test --sets complex,simple --split test --paper \
  --row "HiDe (agent/ant-ant@4)=agent/ant-ant@4" \
  --row "untrained planner=$INIT" \
  --row "shortest path=planner/shortest-path+controller/ant@3?clearance=1" \
  --row "RRT-S + HiDe controller=planner/rrt-s+controller/ant@3"
# Planners that often fail on the fixed mazes run every episode to its 1000-step cap (~1 h per row on 2 cores):
# these rows are measured on the random layouts only.
$HIDE report --out results/baselines/ant-random-test --sets complex/random --split test \
  --row "RRT + HiDe controller=planner/rrt+controller/ant@3" \
  --row "no planner=planner/direct+controller/ant@3"

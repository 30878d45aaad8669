#!/usr/bin/env bash
# The ant's comparison table (the paper's Table I sets) on the test split: HiDe against the baselines.
# Choices fixed in results/baselines/choices.md before this ran. Run from the repository root.
set -euo pipefail
HIDE=${HIDE:-hide}
INIT="planner/ant-init@1+controller/ant@3?clearance=1,planner/ant-init@2+controller/ant@3?clearance=1"
INIT="$INIT,planner/ant-init@3+controller/ant@3?clearance=1"
$HIDE report --out results/baselines/ant-test --sets complex,simple --split test --paper \
  --row "HiDe (agent/ant-ant@4)=agent/ant-ant@4" \
  --row "untrained planner=$INIT" \
  --row "shortest path=planner/shortest-path+controller/ant@3?clearance=1" \
  --row "RRT + HiDe controller=planner/rrt+controller/ant@3" \
  --row "RRT-S + HiDe controller=planner/rrt-s+controller/ant@3" \
  --row "no planner=planner/direct+controller/ant@3"

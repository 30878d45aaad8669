#!/usr/bin/env bash
# The ant on the harder sets and the scaling series (test split), and the untrained planner's other two seeds
# on the paper's fixed mazes. Choices fixed in results/baselines/choices.md ("Ant, harder sets") before this ran.
# A killed run resumes: rerun the same command. Run from the repository root.
set -euo pipefail
HIDE=${HIDE:-hide}
C="controller/ant@3"
INIT="planner/ant-init@1+$C?clearance=1,planner/ant-init@2+$C?clearance=1,planner/ant-init@3+$C?clearance=1"
$HIDE report --out results/baselines/ant-harder-test --sets random-10x10,dense-6x6 --split test \
  --row "HiDe (agent/ant-ant@4)=agent/ant-ant@4" \
  --row "untrained planner (3 seeds)=$INIT" \
  --row "shortest path=planner/shortest-path+$C?clearance=1" \
  --row "no planner=planner/direct+$C"
# The success-vs-size series (scripts/plot_scaling.py draws it). No planner is not run here: the goal is never
# in sight of the start in these mazes (0 %, `hide maze sets`), and every episode would run to its cap.
$HIDE report --out results/baselines/ant-scaling-test --sets scaling --split test \
  --row "HiDe (agent/ant-ant@4)=agent/ant-ant@4" \
  --row "untrained planner (seed 0)=planner/ant-init@1+$C?clearance=1" \
  --row "shortest path=planner/shortest-path+$C?clearance=1"
$HIDE report --out results/baselines/ant-init-fixed-test --sets complex,simple --split test \
  --row "untrained planner (seeds 1, 2)=planner/ant-init@2+$C?clearance=1,planner/ant-init@3+$C?clearance=1"

#!/usr/bin/env bash
# The ant's RRT+LL and RRT-S+LL rows (the paper's Table I) with controllers trained in the empty arena only
# (controller/ant-arena@1..3, seeds 0 1 2; recipe in results/baselines/choices.md "Ant, harder sets and
# RRT+LL"), on the test split. RRT-S+LL* (controller/ant-arena-noise@V) joins when those layers exist.
# Cheap random sets first, the fixed mazes last; each report resumes when rerun after a kill.
set -euo pipefail
HIDE=${HIDE:-hide}
VERSIONS=${VERSIONS:-"1 2 3"}  # controller/ant-arena versions = training seeds 0 1 2 (this session: VERSIONS=1)
seeds() { local spec="$1" out=""; for v in $VERSIONS; do out="$out,${spec//@V/@$v}"; done; echo "${out#,}"; }
n=$(wc -w <<< "$VERSIONS"); label="$n seed"; [ "$n" -gt 1 ] && label="$n seeds"
rows=(--row "RRT+LL ($label)=$(seeds 'planner/rrt+controller/ant-arena@V')"
      --row "RRT-S+LL ($label)=$(seeds 'planner/rrt-s+controller/ant-arena@V')")
if [ -e models/controller/ant-arena-noise/3 ]; then
  rows+=(--row "RRT-S+LL* ($label)=$(seeds 'planner/rrt-s+controller/ant-arena-noise@V')")
fi
$HIDE report --out results/baselines/ant-rrt-random-test --sets complex/random,random-8x8,random-10x10,dense-6x6 \
  --split test "${rows[@]}"
$HIDE report --out results/baselines/ant-rrt-fixed-test --sets simple,complex --split test --paper "${rows[@]}"

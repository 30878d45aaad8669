#!/usr/bin/env bash
# The ant's RRT-S+LL* row (the paper's Table I): RRT with its safety margin over controllers trained in the empty
# arena with more start noise (controller/ant-arena-noise@V = training seeds 0 1 2, `start_noise=0.3`, recipe in
# results/baselines/choices.md), on the test split, in its own record beside compare_ant_rrt.sh's (as the ball's
# ball-rrt-s-star-test). Random sets first, the fixed mazes last; each report resumes when rerun after a kill
# (cells are kept per controller version, so a run with VERSIONS="1 2" is resumed by VERSIONS="1 2 3").
set -euo pipefail
HIDE=${HIDE:-hide}
VERSIONS=${VERSIONS:-"1 2 3"}
SETS=${SETS:-"random fixed"}
seeds() { local spec="$1" out=""; for v in $VERSIONS; do out="$out,${spec//@V/@$v}"; done; echo "${out#,}"; }
n=$(wc -w <<< "$VERSIONS"); label="$n seed"; [ "$n" -gt 1 ] && label="$n seeds"
row=(--row "RRT-S+LL* ($label)=$(seeds 'planner/rrt-s+controller/ant-arena-noise@V')")
if [[ " $SETS " == *" random "* ]]; then
  $HIDE report --out results/baselines/ant-rrt-s-star-random-test \
    --sets complex/random,random-8x8,random-10x10,dense-6x6 --split test "${row[@]}"
fi
if [[ " $SETS " == *" fixed "* ]]; then
  $HIDE report --out results/baselines/ant-rrt-s-star-fixed-test --sets simple,complex --split test --paper "${row[@]}"
fi

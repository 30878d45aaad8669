#!/usr/bin/env bash
# The ant's RRT+LL and RRT-S+LL rows (the paper's Table I) with controllers trained in the empty arena only
# (controller/ant-arena@1..3, seeds 0 1 2; recipe in results/baselines/choices.md "Ant, harder sets and
# RRT+LL"), and RRT-S+LL* over the start-noise controllers (controller/ant-arena-noise@V), on the test split.
# The random sets first, the fixed mazes last (REPORTS="fixed random" turns it round); each report resumes when
# rerun after a kill.
set -euo pipefail
HIDE=${HIDE:-hide}
VERSIONS=${VERSIONS:-"1 2 3"}  # controller/ant-arena versions = training seeds 0 1 2
REPORTS=${REPORTS:-"random fixed"}  # which reports, in this order
seeds() { local spec="$1" out=""; for v in $VERSIONS; do out="$out,${spec//@V/@$v}"; done; echo "${out#,}"; }
n=$(wc -w <<< "$VERSIONS"); label="$n seed"; [ "$n" -gt 1 ] && label="$n seeds"
rows=(--row "RRT+LL ($label)=$(seeds 'planner/rrt+controller/ant-arena@V')"
      --row "RRT-S+LL ($label)=$(seeds 'planner/rrt-s+controller/ant-arena@V')")
rows+=(--row "RRT-S+LL* ($label)=$(seeds 'planner/rrt-s+controller/ant-arena-noise@V')")
# The fixed mazes' report takes complex/random from the random sets' record (or its checkpoint) where measured,
# and any cell measured by a side report of the same layers (results/baselines/ant-rrt-*-fixed-test*.json, e.g.
# one row run on the other core); the list is made when that report starts, after the random sets finished.
random=results/baselines/ant-rrt-random-test
for report in $REPORTS; do
  case $report in
    random) $HIDE report --out "$random" --sets complex/random,random-8x8,random-10x10,dense-6x6 --split test "${rows[@]}" ;;
    fixed)  reuse=()
            for f in "$random.json" "$random.partial.json" results/baselines/ant-rrt-*-fixed-test.json \
                     results/baselines/ant-rrt-*-fixed-test.partial.json; do
              if [ -e "$f" ]; then reuse+=(--reuse "$f"); fi
            done
            $HIDE report --out results/baselines/ant-rrt-fixed-test --sets simple,complex --split test --paper \
              "${rows[@]}" "${reuse[@]}" ;;
    *) echo "$0: REPORTS are random and fixed, not $report" >&2; exit 2 ;;
  esac
done

#!/usr/bin/env bash
# The paper's Table III on our harness: HiDe and its ablations (trained and published by
# scripts/reproduce_ablations.sh BODY SUITE, one version per training seed), with the untrained planner and the
# shortest-path planner on HiDe's seed-0 controller, evaluated on the test split of the training suite, once.
# Writes results/ablations/BODY-SUITE-test.{json,md} (`hide report`, resumable after a kill: run it again) and
# results/ablations/BODY-SUITE-table3.md (ours, then the paper's numbers: the ant on the simple suite).
#
#   scripts/reproduce_table3.sh ball complex
#   scripts/reproduce_table3.sh ant simple        # the paper's own setting, once its ablations are published
#
# Every row is written as PLANNER+CONTROLLER pairs with no adapter fields: each method's layers plan as they were
# trained (no hand-set clearance or reach added by the composer), so the rows differ only in what they learned.
#
# Environment: HIDE (the hide executable), PYTHON, SETS (the ball: SUITE,random-8x8,dense-6x6; the ant: SUITE),
# HIDE_PAIRS (HiDe's seeds; for the ball
# planner/ball@2+controller/ball@2 is seed 0 — the published recipe — and the next versions seeds 1, 2 from
# reproduce_ablations.sh with VARIANTS=hide SEEDS="1 2"), CONTROLLER (the controller under the baselines'
# planners), RRT (HiDe-RRT's planner, planner/rrt@1).
set -euo pipefail
cd "$(dirname "$0")/.."
HIDE=${HIDE:-.venv/bin/hide}
PYTHON=${PYTHON:-.venv/bin/python}
BODY=${1:?usage: $0 BODY SUITE}
SUITE=${2:?usage: $0 BODY SUITE}
RRT=${RRT:-planner/rrt@1}
case $BODY in
  ball) SETS=${SETS:-$SUITE,random-8x8,dense-6x6}   # results/ablations/choices.md: the suite cannot rank them
        HIDE_PAIRS=${HIDE_PAIRS:-planner/ball@2+controller/ball@2,planner/ball@4+controller/ball@3,planner/ball@5+controller/ball@4}
        CONTROLLER=${CONTROLLER:-controller/ball@2} ;;
  ant)  SETS=${SETS:-$SUITE}
        HIDE_PAIRS=${HIDE_PAIRS:?for the ant, name the three seeds of HiDe: HIDE_PAIRS=planner/ant@…+controller/ant@…,…}
        CONTROLLER=${CONTROLLER:-controller/ant@3} ;;   # the controller of agent/ant-ant@4 (stable)
  *) echo "$0: BODY is ball or ant, not $BODY" >&2; exit 2 ;;
esac
seeds() {  # VARIANT -> its three seeds (reproduce_ablations.sh publishes seeds 0 1 2 as versions 1 2 3)
  local planner v out=""
  for v in 1 2 3; do
    planner=planner/$BODY-$1@$v; [ "$1" = rrt ] && planner=$RRT
    out="$out,$planner+controller/$BODY-$1@$v"
  done
  echo "${out#,}"
}
out=results/ablations/$BODY-$SUITE-test
reuse=()  # cells of the same layers measured before (interim reports of finished seeds, an earlier run) are not rerun
for f in results/ablations/interim/*.json results/ablations/*-test.json; do if [ -e "$f" ]; then reuse+=(--reuse "$f"); fi; done
"$HIDE" report --out "$out" --sets "$SETS" --split test \
  --row "HiDe=$HIDE_PAIRS" \
  --row "HiDe-A=$(seeds absolute)" \
  --row "HiDe-3x3=$(seeds fixed3)" \
  --row "HiDe-5x5=$(seeds fixed5)" \
  --row "HiDe-9x9=$(seeds fixed9)" \
  --row "HiDe-RRT=$(seeds rrt)" \
  --row "untrained planner=planner/$BODY-init@1+$CONTROLLER,planner/$BODY-init@2+$CONTROLLER,planner/$BODY-init@3+$CONTROLLER" \
  --row "shortest path=planner/shortest-path+$CONTROLLER" \
  "${reuse[@]}"
{
  echo "Made by \`scripts/reproduce_table3.sh $BODY $SUITE\` from \`$out.json\` (test split, evaluated once)."
  echo
  "$PYTHON" scripts/baselines_tables.py "$out.json" --groups "$SETS" --paper III
  "$PYTHON" scripts/baselines_tables.py "$out.json" --groups "$SETS" --steps
  "$PYTHON" scripts/baselines_tables.py "$out.json" --groups "$SETS" --causes
} > "results/ablations/$BODY-$SUITE-table3.md"
echo "wrote results/ablations/$BODY-$SUITE-table3.md"

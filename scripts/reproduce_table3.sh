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
# Environment: HIDE (the hide executable), PYTHON, SETS (default: SUITE), HIDE_AGENTS (HiDe's seeds; for the
# ball, agent/ball-ball@2 is seed 0 — the published recipe — and @4, @5 seeds 1, 2 from reproduce_ablations.sh
# with VARIANTS=hide SEEDS="1 2"), CONTROLLER (the controller under the baselines' planners).
set -euo pipefail
cd "$(dirname "$0")/.."
HIDE=${HIDE:-.venv/bin/hide}
PYTHON=${PYTHON:-.venv/bin/python}
BODY=${1:?usage: $0 BODY SUITE}
SUITE=${2:?usage: $0 BODY SUITE}
SETS=${SETS:-$SUITE}
case $BODY in
  ball) HIDE_AGENTS=${HIDE_AGENTS:-agent/ball-ball@2,agent/ball-ball@4,agent/ball-ball@5}
        CONTROLLER=${CONTROLLER:-controller/ball@2} ;;
  ant)  HIDE_AGENTS=${HIDE_AGENTS:?for the ant, name the three seeds of HiDe: HIDE_AGENTS=agent/ant-ant@…,…}
        CONTROLLER=${CONTROLLER:-controller/ant@3} ;;   # the controller of agent/ant-ant@4 (stable)
  *) echo "$0: BODY is ball or ant, not $BODY" >&2; exit 2 ;;
esac
seeds() { echo "$1@1,$1@2,$1@3"; }   # reproduce_ablations.sh publishes seeds 0 1 2 as versions 1 2 3
out=results/ablations/$BODY-$SUITE-test
"$HIDE" report --out "$out" --sets "$SETS" --split test \
  --row "HiDe=$HIDE_AGENTS" \
  --row "HiDe-A=$(seeds agent/$BODY-absolute)" \
  --row "HiDe-3x3=$(seeds agent/$BODY-fixed3)" \
  --row "HiDe-5x5=$(seeds agent/$BODY-fixed5)" \
  --row "HiDe-9x9=$(seeds agent/$BODY-fixed9)" \
  --row "HiDe-RRT=$(seeds agent/$BODY-rrt)" \
  --row "untrained planner=planner/$BODY-init@1+$CONTROLLER,planner/$BODY-init@2+$CONTROLLER,planner/$BODY-init@3+$CONTROLLER" \
  --row "shortest path=planner/shortest-path+$CONTROLLER"
{
  echo "Made by \`scripts/reproduce_table3.sh $BODY $SUITE\` from \`$out.json\` (test split, evaluated once)."
  echo
  "$PYTHON" scripts/baselines_tables.py "$out.json" --groups "$SETS" --paper III
  "$PYTHON" scripts/baselines_tables.py "$out.json" --groups "$SETS" --steps
} > "results/ablations/$BODY-$SUITE-table3.md"
echo "wrote results/ablations/$BODY-$SUITE-table3.md"

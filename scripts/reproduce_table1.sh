#!/usr/bin/env bash
# The paper's Table I on our harness, one body and suite per report: HiDe, the flat HRL baselines HAC and HIRO
# (trained on that suite's training layout by scripts/reproduce_hac.sh / reproduce_hiro.sh; a row appears once
# its agents are published), RRT+LL, RRT-S+LL and RRT-S+LL* (arena controllers, 3 seeds each), the untrained
# planner, the shortest-path planner and no planner, on the test split, with the paper's numbers (the ant's)
# below ours. Cells already measured with the same layers, set, split and seed in the committed records
# (results/baselines, results/ablations, results/table1) are reused (`hide report --reuse`), so the command costs
# only what is new; each report resumes after a kill.
#
#   scripts/reproduce_table1.sh ball            # results/table1/ball-{simple,complex}-test.{json,md}
#   scripts/reproduce_table1.sh ant complex     # one suite
#
# Environment: HIDE (the hide executable), PYTHON.
set -euo pipefail
cd "$(dirname "$0")/.."
HIDE=${HIDE:-.venv/bin/hide}
PYTHON=${PYTHON:-.venv/bin/python}
BODY=${1:?usage: $0 BODY [SUITE…]}
shift
SUITES=${*:-simple complex}

published() {  # REF-STEM VERSIONS… -> the comma-joined refs of the versions that are published
  local stem=$1 out="" v; shift
  for v in "$@"; do [ -e "models/${stem%%@*}/$v" ] && out="$out,$stem@$v"; done
  echo "${out#,}"
}
pairs() {  # PLANNER CONTROLLER-NAME VERSIONS… -> PLANNER+CONTROLLER@V,…
  local planner=$1 controller=$2 out="" v; shift 2
  for v in "$@"; do out="$out,$planner+$controller@$v"; done
  echo "${out#,}"
}

case $BODY in
  ball) hide_row=$(published agent/ball-ball 2 4 5)   # seed 0 (the published recipe), seeds 1 and 2
        arena=controller/ball-arena noise=controller/ball-arena-noise ctrl=controller/ball@2 adapt=""
        declare -A hac=([simple]=hac-ball-simple [complex]=hac-ball) hiro=([simple]=hiro-ball-simple [complex]=hiro-ball)
        hiro_versions="4 5 6" ;;   # 1-3 were trained with the bounded critics and the sparse top reward (baselines-hrl.md)
  ant)  hide_row=agent/ant-ant@4
        arena=controller/ant-arena noise=controller/ant-arena-noise ctrl=controller/ant@3 adapt="?clearance=1"
        declare -A hac=([simple]=hac-ant [complex]=hac-ant-complex) hiro=([simple]=hiro-ant [complex]=hiro-ant-complex)
        hiro_versions="1 2 3" ;;
  *) echo "$0: BODY is ball or ant, not $BODY" >&2; exit 2 ;;
esac
count() { local n; n=$(tr ',' '\n' <<< "$1" | wc -l); if [ "$n" -gt 1 ]; then echo "$n seeds"; else echo "1 seed"; fi; }
label="HiDe ($(count "$hide_row"))"
reuse=()
for f in results/baselines/*.json results/ablations/*.json results/table1/*.json; do
  if [ -e "$f" ] && "$PYTHON" -c 'import json, sys; d = json.load(open(sys.argv[1]))
sys.exit(0 if isinstance(d, dict) and "rows" in d else 1)' "$f"; then reuse+=(--reuse "$f"); fi
done
mkdir -p results/table1
for suite in $SUITES; do
  rows=(--row "$label=$hide_row")
  for method in HAC HIRO; do
    if [ $method = HAC ]; then name=${hac[$suite]} versions="1 2 3"; else name=${hiro[$suite]} versions=$hiro_versions; fi
    # shellcheck disable=SC2086
    refs=$(published "agent/$name" $versions)
    if [ -n "$refs" ]; then rows+=(--row "$method ($(count "$refs"), trained on $suite)=$refs"); fi
  done
  rows+=(--row "RRT+LL=$(pairs planner/rrt $arena 1 2 3)"
         --row "RRT-S+LL=$(pairs planner/rrt-s $arena 1 2 3)"
         --row "RRT-S+LL*=$(pairs planner/rrt-s $noise 1 2 3)"
         --row "untrained planner=planner/$BODY-init@1+$ctrl$adapt,planner/$BODY-init@2+$ctrl$adapt,planner/$BODY-init@3+$ctrl$adapt"
         --row "shortest path=planner/shortest-path+$ctrl$adapt"
         --row "no planner=planner/direct+$ctrl")
  "$HIDE" report --out "results/table1/$BODY-$suite-test" --sets "$suite" --split test --paper "${rows[@]}" "${reuse[@]}"
done

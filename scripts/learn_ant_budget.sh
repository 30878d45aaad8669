#!/usr/bin/env bash
# Issue #19, the ant, Amendment 3 of results/learn/round2/ant-choices.md: the round-2 ant recipe
# (scripts/learn_ant.sh) with a longer budget: 300 episodes, validated at 200 and at 300, then the table of the
# three budgets (the 100-episode records are scripts/learn_ant.sh's). Every step resumes if killed: a finished
# report is not run again, and an export kept for a budget is not replaced. 1 torch thread.
#   SEEDS="0 1" scripts/learn_ant_budget.sh     # the table in ant-budget.md (seed 2 ran later: its own records)
set -euo pipefail
HIDE=${HIDE:-hide}
export OMP_NUM_THREADS=1
out=results/learn/round2
read -r -a seeds <<< "${SEEDS:-0 1 2}"
for s in "${seeds[@]}"; do
  run="runs/learn-ant-budget-s$s"
  for ep in 200 300; do
    [ -f "$out/ant-budget-s$s-ep$ep.json" ] && continue
    if [ ! -d "$run-ep$ep/export" ]; then
      $HIDE train ant --maze random --seed "$s" --episodes 300 --until-episode "$ep" --run-dir "$run" \
        --set controller_from=controller/ant@3 --set planner_layer.line_of_sight=false \
        --set planner_layer.reach_map=true --set planner_layer.value_gate=relative --set planner_updates=20 \
        --set planner_batch=128 --set eval_every=25 --set window_loss=both --no-progress > /dev/null
      mkdir -p "$run-ep$ep" && cp -r "$run/export" "$run-ep$ep/export.tmp" && mv "$run-ep$ep/export.tmp" "$run-ep$ep/export"
    fi
    $HIDE report --out "$out/ant-budget-s$s-ep$ep" --sets random-8x8,complex,simple --split validation \
      --row "ant, value-gated reach, $ep episodes, s$s, no clearance, no mask=run:$run-ep$ep"
  done
done
# The table: each budget's seeds joined into one row, beside the round's rows on the same validation episodes.
e100=() e200=() e300=()
for s in "${seeds[@]}"; do
  e100+=("$out/ant-validation-s$s.json") e200+=("$out/ant-budget-s$s-ep200.json") e300+=("$out/ant-budget-s$s-ep300.json")
done
tables() { ${PY:-python} scripts/learn_tables.py "$@" --groups random-8x8,complex,simple; }
tables "${e100[@]}" --label "value-gated reach, 100 episodes (seeds ${seeds[*]})" --out "$out/ant-budget-ep100.json" > /dev/null
tables "${e300[@]}" --label "value-gated reach, 300 episodes (seeds ${seeds[*]})" --out "$out/ant-budget-ep300.json" > /dev/null
tables "${e200[@]}" --label "value-gated reach, 200 episodes (seeds ${seeds[*]})" --with "$out/ant-budget-ep100.json" \
  --with "$out/ant-budget-ep300.json" --with "$out/ant-validation.json" --out "$out/ant-budget.json" > "$out/ant-budget.md"
rm -f "$out/ant-budget-ep100.json"

#!/usr/bin/env bash
# Issue #19, the ant: the ball's round-2 recipe (scripts/learn_ball_round2.sh) on the ant, with no clearance and
# no line-of-sight mask: the planner alone, trained over random layouts on the frozen controller/ant@3 (the
# controller of agent/ant-ant@4), with the learned reachability map and the value gate. Validation only so far;
# choices in results/learn/round2/ant-choices.md. Every step resumes if killed. 1 torch thread.
set -euo pipefail
HIDE=${HIDE:-hide}
export OMP_NUM_THREADS=1
out=results/learn/round2
for s in ${SEEDS:-0 1 2}; do
  $HIDE train ant --maze random --seed "$s" --episodes 100 --run-dir "runs/learn-ant-vgate-s$s" \
    --set controller_from=controller/ant@3 --set planner_layer.line_of_sight=false \
    --set planner_layer.reach_map=true --set planner_layer.value_gate=relative --set planner_updates=20 \
    --set planner_batch=128 --set eval_every=25 --set window_loss=both --no-progress
  $HIDE report --out "$out/ant-validation-s$s" --sets random-8x8,complex,simple --split validation \
    --row "ant, value-gated reach s$s, no clearance, no mask=run:runs/learn-ant-vgate-s$s"
done
# The published agent and its layers without the clearance, on the same validation episodes.
$HIDE report --out "$out/ant-validation-published" --sets random-8x8,complex,simple --split validation \
  --row "HiDe, 1 m clearance + mask (agent/ant-ant@4)=agent/ant-ant@4" \
  --row "the same layers, mask, no clearance=planner/ant@3+controller/ant@3"
# The baselines on the same validation episodes, same controller, no clearance.
$HIDE report --out "$out/ant-validation-baselines-a" --sets random-8x8,complex,simple --split validation \
  --row "shortest path, no clearance=planner/shortest-path+controller/ant@3" \
  --row "untrained planner (seed 0), no clearance=planner/ant-init@1+controller/ant@3"
$HIDE report --out "$out/ant-validation-baselines-b" --sets random-8x8,complex,simple --split validation \
  --row "untrained planner (seeds 1, 2), no clearance=planner/ant-init@2+controller/ant@3,planner/ant-init@3+controller/ant@3"
# The untrained planner's three seeds as one row, then the table (learned seeds joined, every row beside them).
${PY:-python} - <<'PYEOF'
import json
from hide.comparison import summarise_row
out = "results/learn/round2"
a = json.load(open(f"{out}/ant-validation-baselines-a.json"))
b = json.load(open(f"{out}/ant-validation-baselines-b.json"))
members = a["rows"][1]["members"] + b["rows"][0]["members"]
row = {"label": "untrained planner (3 seeds), no clearance", "members": members,
       "summary": summarise_row(members, a["sets"])}
json.dump({"split": a["split"], "sets": a["sets"], "rows": [a["rows"][0], row],
           "sources": [f"{out}/ant-validation-baselines-a.json", f"{out}/ant-validation-baselines-b.json"]},
          open(f"{out}/ant-validation-baselines.json", "w"), indent=2)
PYEOF
${PY:-python} scripts/learn_tables.py "$out"/ant-validation-s{0,1,2}.json \
  --label "ant, value-gated reach, no clearance, no mask (3 seeds)" --groups random-8x8,complex,simple \
  --with "$out/ant-validation-published.json" --with "$out/ant-validation-baselines.json" \
  --out "$out/ant-validation.json" > "$out/ant-validation.md"

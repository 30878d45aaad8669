#!/usr/bin/env bash
# The flat HRL baseline HAC (the paper's Table I, docs/baselines-hrl.md): train one run per seed, publish its two
# layers and compose agent/$NAME, one version per seed. The seeds train side by side as one `hide sweep train
# --method $METHOD` on a local Ray (pip install 'hide[ray]'; SWEEP_BACKEND=sequential runs them one after the
# other, SWEEP_CPUS sets how many at a time). Every training run is resumable: if this script is killed, run it
# again (finished seeds are kept, the others resume); a seed already published (runs/<run>/published) is not
# published again.
#
#   scripts/reproduce_hac.sh ant simple          # agent/hac-ant, seeds 0 1 2 (the paper's Table I, left)
#   scripts/reproduce_hac.sh ball complex        # agent/hac-ball
#
# Environment: SEEDS ("0 1 2"), EPISODES (3000), STEPS (max_env_steps, 2000000: set it to the env steps of the
# HiDe row the HAC row is compared with), NAME (hac-BODY), RUNS (runs: where the run folders go), EXTRA (more `hide train` options, e.g. for a smoke
# test), HIDE (the hide executable), HIDE_REGISTRY (where to publish; default the bundled models/), METHOD (hac;
# scripts/reproduce_hiro.sh runs this script with METHOD=hiro).
set -euo pipefail
cd "$(dirname "$0")/.."
HIDE=${HIDE:-.venv/bin/hide}
BODY=${1:?usage: $0 BODY MAZE}
MAZE=${2:?usage: $0 BODY MAZE}
SEEDS=${SEEDS:-"0 1 2"}
EPISODES=${EPISODES:-3000}
STEPS=${STEPS:-2000000}
METHOD=${METHOD:-hac}   # hac or hiro (scripts/reproduce_hiro.sh sets it)
NAME=${NAME:-$METHOD-$BODY}
RUNS=${RUNS:-runs}
read -r -a extra <<< "${EXTRA:-}"
[ "$BODY" = ant ] && extra=(--set flip_ends_episode=true "${extra[@]}")   # as HiDe's ant runs
[ "$MAZE" = simple ] && extra=(--set episode_step_cap=500 "${extra[@]}")   # as HiDe's simple-maze runs

seeds=()
for s in $SEEDS; do seeds+=(--seed "$s"); done
"$HIDE" sweep train "$BODY" --method "$METHOD" --maze "$MAZE" "${seeds[@]}" --episodes "$EPISODES" \
  --run-dir "$RUNS/$METHOD-$BODY-$MAZE-s{seed}" --out "$RUNS/sweeps/$METHOD-$BODY-$MAZE" \
  --backend "${SWEEP_BACKEND:-ray}" --num-cpus "${SWEEP_CPUS:-3}" --set max_env_steps="$STEPS" "${extra[@]}"
for s in $SEEDS; do
  run="$RUNS/$METHOD-$BODY-$MAZE-s$s"
  [ -e "$run/published" ] && continue
  planner=$("$HIDE" import "$run/export/planner" --kind planner --name "$NAME" | awk '/^published/ {print $2}')
  controller=$("$HIDE" import "$run/export/controller" --kind controller --name "$NAME" | awk '/^published/ {print $2}')
  "$HIDE" compose --planner "$planner" --controller "$controller" --name "$NAME"
  echo "$planner $controller" > "$run/published"
done
"$HIDE" list | grep -E "(^|/)$NAME\b" || true

#!/usr/bin/env bash
# The flat HRL baseline HAC (the paper's Table I, docs/baselines-hrl.md): train one run per seed, publish its two
# layers and compose agent/$NAME, one version per seed. Every training run is resumable: if this script is
# killed, run it again; a seed already published (runs/<run>/published) is not published again.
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

for s in $SEEDS; do
  run="$RUNS/$METHOD-$BODY-$MAZE-s$s"
  "$HIDE" train "$BODY" --method "$METHOD" --maze "$MAZE" --seed "$s" --episodes "$EPISODES" --run-dir "$run" \
    --no-progress --set max_env_steps="$STEPS" "${extra[@]}"
  [ -e "$run/published" ] && continue
  planner=$("$HIDE" import "$run/export/planner" --kind planner --name "$NAME" | awk '/^published/ {print $2}')
  controller=$("$HIDE" import "$run/export/controller" --kind controller --name "$NAME" | awk '/^published/ {print $2}')
  "$HIDE" compose --planner "$planner" --controller "$controller" --name "$NAME"
  echo "$planner $controller" > "$run/published"
done
"$HIDE" list | grep -E "(^|/)$NAME\b" || true

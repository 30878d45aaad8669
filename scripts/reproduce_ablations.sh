#!/usr/bin/env bash
# The ablations of HiDe in the paper's Table III (docs/ablations.md): for each seed, train HiDe itself, HiDe-A
# (absolute subgoals), HiDe with fixed 3x3 / 5x5 / 9x9 windows and HiDe-RRT (the controller trained under the
# frozen RRT planner) with the recipe of the published HiDe run of that body, publish each seed's layers and
# compose agent/<PREFIX>-<variant>, one version per seed; HiDe's own seeds are published on its main line
# (planner/BODY, controller/BODY, agent/BODY-BODY; publishing never moves `stable`). Every training run is resumable: if this script is killed, run
# it again; a seed already published (<run>/published) is not published again.
#
#   scripts/reproduce_ablations.sh ant simple      # the paper's Table III (the ant, simple suite)
#   scripts/reproduce_ablations.sh ball complex    # the same ablations of the ball
#
# The recipes (read from the published HiDe runs' manifests, training.command):
#   ball (planner/ball@2):  hide train ball --maze SUITE --seed S --set eval_every=50          (300 episodes)
#   ant  (planner/ant@4):   the open-arena controller pre-training of controller/ant-arena (1,500 episodes), then
#     hide train ant --maze SUITE --seed S --episodes 800 --set controller_updates=100 --set eval_every=50
#       --set flip_ends_episode=True --set physics=RK4:0.02:10 --set rehearsal_every=2 --set controller_init=ARENA
#   and on the simple suite --set episode_step_cap=500, as every HiDe simple-suite run.
# Each ablation adds one option to that (HiDe, variant `hide`, none): --set subgoals=absolute | --set window=fixed3|fixed5|fixed9 |
# --set planner_from=planner/rrt@1. The ant's fixed-window and RRT runs start from one shared arena pre-training
# per seed (HiDe's own: relative subgoals); HiDe-A's controller observes its position and takes world subgoals,
# so it has its own arena pre-training with --set subgoals=absolute.
#
# Environment: SEEDS ("0 1 2"), VARIANTS ("hide absolute fixed3 fixed5 fixed9 rrt"), PREFIX (BODY: the published
# names, e.g. planner/ant-absolute, controller/ant-rrt), RUNS (runs/ablations), RRT (planner/rrt@1), EPISODES and
# ARENA_EPISODES (the recipe's), EXTRA / ARENA_EXTRA (more `hide train` options for the joint / arena stage, e.g.
# for a smoke test), COMPOSE (`hide compose` options; the ball's agents were composed with "--adapter none", as
# agent/ball-ball@2 = HiDe's seed 0: every variant plans as it was trained, with no clearance added), HIDE (the hide executable), HIDE_REGISTRY (where to publish; default the bundled models/).
set -euo pipefail
cd "$(dirname "$0")/.."
HIDE=${HIDE:-.venv/bin/hide}
BODY=${1:?usage: $0 BODY SUITE}
SUITE=${2:?usage: $0 BODY SUITE}
SEEDS=${SEEDS:-"0 1 2"}
VARIANTS=${VARIANTS:-"hide absolute fixed3 fixed5 fixed9 rrt"}
PREFIX=${PREFIX:-$BODY}
RUNS=${RUNS:-runs/ablations}
RRT=${RRT:-planner/rrt@1}
read -r -a extra <<< "${EXTRA:-}"
read -r -a arena_extra <<< "${ARENA_EXTRA:-}"
read -r -a compose <<< "${COMPOSE:-}"
[ "$SUITE" = simple ] && extra=(--set episode_step_cap=500 "${extra[@]}")   # as HiDe's simple-suite runs

case $BODY in
  ball) EPISODES=${EPISODES:-300}; recipe=(--set eval_every=50) ;;
  ant)  EPISODES=${EPISODES:-800}; ARENA_EPISODES=${ARENA_EPISODES:-1500}
        ant_physics=(--set physics=RK4:0.02:10 --set flip_ends_episode=true)
        recipe=(--set controller_updates=100 --set eval_every=50 "${ant_physics[@]}" --set rehearsal_every=2) ;;
  *) echo "$0: BODY is ball or ant (the bodies with a published HiDe recipe), not $BODY" >&2; exit 2 ;;
esac

ablation() {  # variant -> its one `hide train` option
  case $1 in
    hide) echo "" ;;
    absolute) echo "--set subgoals=absolute" ;;
    fixed3|fixed5|fixed9) echo "--set window=$1" ;;
    rrt) echo "--set planner_from=$RRT" ;;
    *) echo "$0: unknown ablation $1 (hide absolute fixed3 fixed5 fixed9 rrt)" >&2; return 2 ;;
  esac
}

arena() {  # seed, frame (relative | absolute) -> the ant's arena pre-training run dir (trained if need be)
  local dir="$RUNS/$BODY-arena-s$1" frame=()
  [ "$2" = absolute ] && dir="$RUNS/$BODY-arena-absolute-s$1" && frame=(--set subgoals=absolute)
  "$HIDE" train "$BODY" --maze arena --seed "$1" --episodes "$ARENA_EPISODES" --run-dir "$dir" --no-progress \
    "${ant_physics[@]}" --set planner_random_prob=1.0 --set planner_updates=0 --set controller_updates=150 \
    --set episode_step_cap=500 --set eval_every=100 "${frame[@]}" "${arena_extra[@]}" >&2
  echo "$dir"
}

for s in $SEEDS; do
  for v in $VARIANTS; do
    read -r -a option <<< "$(ablation "$v")"
    run="$RUNS/$BODY-$SUITE-$v-s$s"
    init=()
    if [ "$BODY" = ant ]; then
      frame=relative; [ "$v" = absolute ] && frame=absolute
      init=(--set controller_init="$(arena "$s" "$frame")")
    fi
    "$HIDE" train "$BODY" --maze "$SUITE" --seed "$s" --episodes "$EPISODES" --run-dir "$run" --no-progress \
      "${recipe[@]}" "${init[@]}" "${option[@]}" "${extra[@]}"
    [ -e "$run/published" ] && continue
    name="$PREFIX-$v" agent="$PREFIX-$v"
    [ "$v" = hide ] && name="$PREFIX" agent="$PREFIX-$PREFIX"   # HiDe's main line: planner/ball, agent/ball-ball
    controller=$("$HIDE" import "$run/export/controller" --kind controller --name "$name" | awk '/^published/ {print $2}')
    if [ "$v" = rrt ]; then  # the planner is the published classical one (the run's export/planner is a copy of it)
      planner=$RRT
    else
      planner=$("$HIDE" import "$run/export/planner" --kind planner --name "$name" | awk '/^published/ {print $2}')
    fi
    "$HIDE" compose --planner "$planner" --controller "$controller" --name "$agent" "${compose[@]}"
    echo "$planner $controller" > "$run/published"
  done
done
for v in $VARIANTS; do  # what each seed published: planner, controller (agent/$PREFIX-<variant>, one version each)
  for s in $SEEDS; do echo "$BODY $v seed $s: $(cat "$RUNS/$BODY-$SUITE-$v-s$s/published")"; done
done

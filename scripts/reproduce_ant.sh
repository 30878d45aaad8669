#!/usr/bin/env bash
# Reproduce the ant layers, the ant tables, the ball <-> ant transfer table and the flip probe in the README.
# Every training run is resumable: if this script is killed, run it again.
# Stages 1-2 ran when the ant integrated with Euler at 0.02 s (the body's scheme until 2026-12-14); they
# keep that scheme (--set physics=Euler:0.02:10), and stage 2b continues the joint runs under the
# reference's RK4 (the ant's scheme now, which every evaluation below uses).
set -euo pipefail
cd "$(dirname "$0")/.."
HIDE=${HIDE:-.venv/bin/hide}
SEEDS=${SEEDS:-"0 1 2"}

# 1. Controller pre-training in the open arena (random starts, goals and subgoals; no planner updates).
for s in $SEEDS; do
  "$HIDE" train ant --maze arena --seed "$s" --episodes 1500 --run-dir "runs/ant-arena-s$s" --no-progress \
    --set physics=Euler:0.02:10 --set planner_random_prob=1.0 --set planner_updates=0 --set controller_updates=150 \
    --set episode_step_cap=500 --set eval_every=100
done

# 2. Joint HiDe training (planner and controller together) on each suite's training maze, starting from
#    that seed's pre-trained controller, for `budget` episodes (simple, complex), then the same runs
#    continued to twice that (a finished run resumes with a larger --episodes). Before going on, each
#    run's exported layers and curve are kept as runs/<run>-ep<budget>, which `hide report` reads.
snapshot() {  # run dir, episode
  [ -e "$1-ep$2/export" ] && return 0
  mkdir -p "$1-ep$2" && cp -r "$1/export" "$1/progress.csv" "$1-ep$2/"
}
joint() {  # seed, suite, episodes, physics
  local extra=(); [ "$2" = simple ] && extra=(--set episode_step_cap=500)
  "$HIDE" train ant --maze "$2" --seed "$1" --episodes "$3" --run-dir "runs/ant-$2-s$1" --no-progress \
    --set controller_init="runs/ant-arena-s$1" --set controller_updates=100 --set eval_every=50 "${extra[@]}" \
    --set physics="${4:-Euler:0.02:10}"
}
for s in $SEEDS; do
  joint "$s" simple 500 && snapshot "runs/ant-simple-s$s" 500
  joint "$s" complex 400 && snapshot "runs/ant-complex-s$s" 400
done
for s in $SEEDS; do
  joint "$s" simple 1000 && snapshot "runs/ant-simple-s$s" 1000
  joint "$s" complex 800 && snapshot "runs/ant-complex-s$s" 800
done
# 2b. The same joint runs continued for 500 more episodes under the reference's RK4 (0.02 s x 10): the
#     Euler-trained gait flipped 5-16x as often as it does under RK4 (step 5), so the hierarchy is fine-tuned
#     on the physics it is evaluated on. The checkpoint records the switch (counters.config_changes).
for s in $SEEDS; do
  joint "$s" simple 1500 RK4:0.02:10
  joint "$s" complex 1300 RK4:0.02:10
done
# 2c. Controller rehearsal: each run forked (runs/<run>-rehearse) and continued with one open-arena
#     episode (random subgoals, controller updates only) after every second maze episode — 300 more maze
#     episodes on the simple suite; on the complex one 100 (kept as runs/<run>-rehearse-ep1400, which
#     planner/ant@2 and controller/ant@2 come from) and then 300 — and, as the control, seed 0's simple
#     run continued the same 300 episodes without it (runs/ant-simple-s0-more).
rehearse() {  # seed, suite, episodes, fork suffix, rehearsal_every
  local d="runs/ant-$2-s$1-$4" extra=(); [ "$2" = simple ] && extra=(--set episode_step_cap=500)
  [ -e "$d" ] || cp -r "runs/ant-$2-s$1" "$d"  # the fork: a copy of the finished run, continued
  "$HIDE" train ant --maze "$2" --seed "$1" --episodes "$3" --run-dir "$d" --no-progress \
    --set controller_init="runs/ant-arena-s$1" --set controller_updates=100 --set eval_every=50 "${extra[@]}" \
    --set physics=RK4:0.02:10 --set rehearsal_every="$5"
}
for s in $SEEDS; do
  rehearse "$s" simple 1800 rehearse 2
  rehearse "$s" complex 1400 rehearse 2 && snapshot "runs/ant-complex-s$s-rehearse" 1400
  rehearse "$s" complex 1600 rehearse 2
done
rehearse 0 simple 1800 more 0

# 3. The paper's tables (under RK4): greedy evaluation of every seed, mean ± std, failure causes, learning
#    curves — for the Euler-trained layers at the first budget, after the RK4 fine-tune,
#    and after the rehearsal; the seed-0 rehearsal A/B; and the layer swap (seed 0's simple planner with
#    its own joint-trained controller and with the arena controller it started from).
runs() { for s in $SEEDS; do printf 'runs/ant-%s-s%s%s ' "$1" "$s" "$2"; done; }
SIMPLE_SETS=simple/training,simple/backward,simple/flipped,simple/rotated
COMPLEX_SETS=complex/training,complex/random,complex/backward,complex/flipped,complex/rotated
report() {  # suite, run suffix, out
  local sets=$SIMPLE_SETS; [ "$1" = complex ] && sets=$COMPLEX_SETS
  # shellcheck disable=SC2046
  "$HIDE" report $(runs "$1" "$2") --out "results/$3" --episodes 20 --sets "$sets" "${@:4}"
}
report simple -ep500 ant-simple
report complex -ep400 ant-complex
report simple "" ant-simple-rk4 --write-manifests   # the main runs end at 1,500 / 1,300 episodes
report complex "" ant-complex-rk4 --write-manifests
report simple -rehearse ant-simple-rehearse --write-manifests
report complex -rehearse-ep1400 ant-complex-rehearse --write-manifests  # made when the runs stood there
report complex -rehearse ant-complex-rehearse-1600
for v in rehearse more; do
  "$HIDE" report "runs/ant-simple-s0-$v" --out "results/ant-simple-s0-$v" --episodes 20 --sets "$SIMPLE_SETS"
done
swap=(--registry runs/swap-registry)
"$HIDE" import runs/ant-simple-s0-ep500/export/planner --kind planner --name ant-s0-ep500 "${swap[@]}"
"$HIDE" import runs/ant-simple-s0-ep500/export/controller --kind controller --name ant-s0-ep500 "${swap[@]}"
"$HIDE" import runs/ant-arena-s0/export/controller --kind controller --name ant-arena-s0 "${swap[@]}"
for c in ant-s0-ep500 ant-arena-s0; do
  "$HIDE" eval "${swap[@]}" --planner planner/ant-s0-ep500 --controller "controller/$c" --mazes agents/data/simple.maze \
    --episodes 80 --max-steps 500 --seed 0 --json "results/ant-swap-s0-$c.json"
done

# 4. Publish. planner/ant@1 and controller/ant@1 (published last round) are seed 1's complex-maze run at
#    Euler-trained episode 319; the same schedule, paused there, rebuilds them:
"$HIDE" train ant --maze complex --seed 1 --episodes 400 --until-episode 319 --run-dir runs/ant-complex-s1-ep319 \
  --no-progress --set controller_init=runs/ant-arena-s1 --set controller_updates=100 --set eval_every=50 \
  --set physics=Euler:0.02:10
"$HIDE" import runs/ant-complex-s1-ep319/export/planner --kind planner --name ant       # planner/ant@1
"$HIDE" import runs/ant-complex-s1-ep319/export/controller --kind controller --name ant # controller/ant@1
"$HIDE" compose --planner ant@1 --controller ant@1 --name ant-ant                      # agent/ant-ant@1
"$HIDE" compose --planner ball --controller ant@1 --name ball-ant                      # agent/ball-ant@1
"$HIDE" compose --planner ball --controller ant@1 --name ball-ant --reach 4.5          # agent/ball-ant@2
"$HIDE" compose --planner ant@1 --controller ball --name ant-ball                      # agent/ant-ball@1
#    planner/ant@2 and controller/ant@2 are seed 1's complex run after the rehearsal stage (the best of the
#    three seeds over the five complex sets, step 3; its manifests hold those results).
"$HIDE" import runs/ant-complex-s1-rehearse-ep1400/export/planner --kind planner --name ant
"$HIDE" import runs/ant-complex-s1-rehearse-ep1400/export/controller --kind controller --name ant
"$HIDE" compose --planner ant@2 --controller ant@2 --name ant-ant                      # agent/ant-ant@2
"$HIDE" compose --planner ball --controller ant@2 --name ball-ant --reach 4.5          # agent/ball-ant@3
"$HIDE" compose --planner ant@2 --controller ball --name ant-ball                      # agent/ant-ball@2
# The paper's Table IV transfers (and the ant's own planner), each on both suites (20 episodes per layout,
# 4 layouts each); the 4.5 m reach is the ant planner's 90th-percentile subgoal distance.
.venv/bin/python scripts/subgoal_distances.py agent/ant-ant@1 agent/ball-ant@1 agent/ball-ant@2 \
  --mazes agents/data/simple.maze --json results/subgoal-distances-simple.json
transfers() {  # ant controller version (for the no-adapter row; - for none), agents...: 80 episodes per suite
  local v=$1 suite steps agent; shift
  for suite in simple complex; do
    steps=500; [ "$suite" = complex ] && steps=1000
    for agent in "$@"; do
      "$HIDE" eval "agent/$agent" --mazes "agents/data/$suite.maze" --episodes 80 --max-steps "$steps" --seed 0 \
        --json "results/transfer-${agent/@/-v}-$suite.json"
    done
    [ "$v" = - ] && continue
    "$HIDE" eval --planner planner/ball@1 --controller "controller/ant@$v" --mazes "agents/data/$suite.maze" \
      --episodes 80 --max-steps "$steps" --seed 0 --json "results/transfer-ball-ant-noadapter-ant$v-$suite.json"
  done
}
transfers 2 ant-ant@1 ball-ant@1 ball-ant@2 ant-ball@1 ant-ant@2 ball-ant@3 ant-ball@2
.venv/bin/python scripts/results_table.py evals results/transfer-ant-ant-v2-*.json results/transfer-ball-ant-v3-*.json \
  results/transfer-ant-ball-v2-*.json

# 5. What the controller does alone (flips per subgoal) under three integration schemes, and the
#    flip_ends_episode experiment (seed 0; trained under Euler like stage 1).
arena=(--set physics=Euler:0.02:10 --set planner_random_prob=1.0 --set planner_updates=0 --set controller_updates=150
       --set episode_step_cap=500 --set eval_every=100 --set controller_init=runs/ant-arena-s0)
"$HIDE" train ant --maze arena --seed 0 --episodes 500 --run-dir runs/ant-arenamore-s0 --no-progress "${arena[@]}"
"$HIDE" train ant --maze arena --seed 0 --episodes 500 --run-dir runs/ant-arenaflip-s0 --no-progress "${arena[@]}" \
  --set flip_ends_episode=true
.venv/bin/python scripts/controller_probe.py models/controller/ant/1 runs/ant-arena-s0 runs/ant-arenamore-s0 \
  runs/ant-arenaflip-s0 --episodes 60 --subgoals 10 --scheme RK4:0.02:10 --scheme Euler:0.02:10 \
  --scheme Euler:0.00666667:30 --json results/ant-controller-probe.json

# 6. Round 3: the schedule under the reference's RK4 from the first step, with flip_ends_episode (a flip ends
#    the training episode as a -H failure) in both stages and controller rehearsal from the first joint
#    episode — 1,500 arena episodes, then 800 joint episodes on each suite (fixed in advance).
for s in $SEEDS; do
  "$HIDE" train ant --maze arena --seed "$s" --episodes 1500 --run-dir "runs/ant-arena-rk4-s$s" --no-progress \
    --set physics=RK4:0.02:10 --set flip_ends_episode=true --set planner_random_prob=1.0 --set planner_updates=0 \
    --set controller_updates=150 --set episode_step_cap=500 --set eval_every=100
done
joint_rk4() {  # seed, suite, episodes, run dir, extra train options...
  local extra=(); [ "$2" = simple ] && extra=(--set episode_step_cap=500)
  "$HIDE" train ant --maze "$2" --seed "$1" --episodes "$3" --run-dir "$4" --no-progress \
    --set controller_init="runs/ant-arena-rk4-s$1" --set controller_updates=100 --set eval_every=50 "${extra[@]}" \
    --set physics=RK4:0.02:10 --set flip_ends_episode=true --set rehearsal_every=2 "${@:5}"
}
for s in $SEEDS; do
  joint_rk4 "$s" simple 800 "runs/ant-simple-s$s-rk4r"
  joint_rk4 "$s" complex 800 "runs/ant-complex-s$s-rk4r"
done
.venv/bin/python scripts/controller_probe.py models/controller/ant/1 models/controller/ant/2 $(runs arena-rk4 "") --episodes 60 --subgoals 10 \
  --scheme RK4:0.02:10 --json results/ant-controller-probe-rk4.json
report simple -rk4r ant-simple-rk4r
report complex -rk4r ant-complex-rk4r --write-manifests
# Publish round 3: seed 0's complex run (the best of the three over the five complex sets; the report above
# wrote its results into the run's manifests), and the transfers.
"$HIDE" import runs/ant-complex-s0-rk4r/export/planner --kind planner --name ant         # planner/ant@3
"$HIDE" import runs/ant-complex-s0-rk4r/export/controller --kind controller --name ant   # controller/ant@3
"$HIDE" compose --planner ant@3 --controller ant@3 --name ant-ant                        # agent/ant-ant@3
"$HIDE" compose --planner ball --controller ant@3 --name ball-ant --reach 4.5            # agent/ball-ant@4
"$HIDE" compose --planner ant@3 --controller ball --name ant-ball                        # agent/ant-ball@3
transfers 3 ant-ant@3 ball-ant@4 ant-ball@3
.venv/bin/python scripts/results_table.py evals results/transfer-ant-ant-v3-*.json results/transfer-ball-ant-v4-*.json \
  results/transfer-ant-ball-v3-*.json
# The simple runs continued 300 more joint episodes as forks (800 -> 1,100), and their report.
for s in $SEEDS; do
  d="runs/ant-simple-s$s-rk4r-more"; [ -e "$d" ] || cp -r "runs/ant-simple-s$s-rk4r" "$d"
  joint_rk4 "$s" simple 1100 "$d"
done
report simple -rk4r-more ant-simple-rk4r-1100

# 7. Round 4: the round-3 layers deployed with the planner's obstacles grown by 1 m (one planner pixel; the
#    ant's legs reach about 1 m from its centre). The clearance was chosen (0 or 1 m: at 1 m per pixel 0.5 m
#    grows nothing and 2 m closes the corridors) on the training maze and on random validation layouts,
#    before any test set ran with it; then the test sets, once.
for suite in simple complex; do
  # shellcheck disable=SC2046
  .venv/bin/python scripts/clearance_validation.py $(runs "$suite" -rk4r) --suite "$suite" --clearance 0 \
    --clearance 1 --json "results/ant-clearance-validation-$suite.json"
done
report simple -rk4r ant-simple-rk4r-clear1 --clearance 1
report complex -rk4r ant-complex-rk4r-clear1 --clearance 1
"$HIDE" compose --planner ant@3 --controller ant@3 --clearance 1 --name ant-ant   # agent/ant-ant@4
transfers - ant-ant@4
.venv/bin/python scripts/results_table.py evals results/transfer-ant-ant-v4-*.json
# The symmetry-augmentation experiment: round 3's joint stage with controller_symmetry=true (each controller
# batch row mapped by one of the ant's 8 symmetries), from the same arena controllers, no clearance.
for s in $SEEDS; do
  joint_rk4 "$s" simple 800 "runs/ant-simple-s$s-sym" --set controller_symmetry=true
  joint_rk4 "$s" complex 800 "runs/ant-complex-s$s-sym" --set controller_symmetry=true
done
report simple -sym ant-simple-sym
report complex -sym ant-complex-sym
# The README's two pictures of the published agents without and with the clearance (simple/flipped).
for v in 3 4; do
  MUJOCO_GL=egl "$HIDE" demo --agent "agent/ant-ant@$v" --suite simple --out "out/demo-ant-ant-v$v"
  cp "out/demo-ant-ant-v$v/simple-flipped.png" "docs/img/ant-ant-v$v-simple-flipped.png"
done

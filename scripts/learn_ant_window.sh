#!/usr/bin/env bash
# Issue #19, the ant (Amendment 4 of results/learn/round2/ant-choices.md): planner/ball@6 with its window fitted to
# the ant's fixed-duration probes (scripts/learn_window_probes.py --body ant), the window frozen, fine-tuned over
# random layouts on the frozen controller/ant@3 with no clearance and no line-of-sight mask. Validation only
# unless every seed meets the targets there. Every step resumes if killed. 1 torch thread.
#
#   scripts/learn_ant_window.sh            # seeds 0 1 2, then the untuned starts as baselines
#   SEEDS=1 scripts/learn_ant_window.sh    # one seed
set -euo pipefail
HIDE=${HIDE:-hide}
export OMP_NUM_THREADS=1
out=results/learn/round2
reg=${REG:-runs/ant-window-registry}   # the scratch registry: the bundled one plus the fitted planner
if [ ! -d "$reg" ]; then
  cp -r models "$reg.tmp"
  $HIDE import results/learn/window-probes/ant/planner --kind planner --name ball-window-ant --registry "$reg.tmp"
  mv "$reg.tmp" "$reg"
fi
export HIDE_REGISTRY=$reg
for s in ${SEEDS:-0 1 2}; do
  $HIDE train ant --maze random --seed "$s" --episodes 100 --run-dir "runs/learn-ant-wprobe-s$s" \
    --set controller_from=controller/ant@3 --set planner_init=planner/ball-window-ant --set window_loss=frozen \
    --set planner_updates=20 --set planner_batch=128 --set eval_every=25 --no-progress
  [ -f "$out/ant-validation-wprobe-s$s.json" ] || $HIDE report --out "$out/ant-validation-wprobe-s$s" \
    --sets random-8x8,complex,simple --split validation \
    --row "ant, window fitted to its probes (frozen), fine-tuned s$s, no clearance, no mask=run:runs/learn-ant-wprobe-s$s"
done
if [ "${BASELINES:-1}" = 1 ] && [ ! -f "$out/ant-validation-wprobe-starts.json" ]; then
  $HIDE report --out "$out/ant-validation-wprobe-starts" --sets random-8x8,complex,simple --split validation \
    --row "start: ball@6 with the ant's probe window, untuned=planner/ball-window-ant+controller/ant@3" \
    --row "planner/ball@6 untuned, no adapter=planner/ball@6+controller/ant@3"
fi
# Amendment 5: the ball's round-2 planners untouched on the ant, no adapter at all (seed 0 is planner/ball@6,
# measured above; seeds 1 and 2 retrained by the ball's own recipe).
if [ "${BALL_SEEDS:-0}" = 1 ] && [ ! -f "$out/ant-validation-ball-round2.json" ]; then
  STEP=train SEEDS="1 2" HIDE=$HIDE scripts/learn_ball_round2.sh
  for s in 1 2; do  # into the scratch registry, to pair each with the ant's controller
    $HIDE list --registry "$reg" | grep -q "planner/ball-vgate-s$s" ||
      $HIDE import "runs/learn-vgate-s$s/export/planner" --kind planner --name "ball-vgate-s$s" --registry "$reg"
  done
  $HIDE report --out "$out/ant-validation-ball-round2" --sets random-8x8,complex,simple --split validation \
    --row "ball round-2 planner (seeds 1, 2) untouched, no adapter=planner/ball-vgate-s1+controller/ant@3,planner/ball-vgate-s2+controller/ant@3"
fi

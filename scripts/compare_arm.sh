#!/usr/bin/env bash
# The arm's comparison on the table sets (test split, the first 100 layouts of each, as the arm's results so
# far): the published agent against the pusher in the controller's seat and the baseline planners, all with the
# published agent's adapter (scale 80 and 2.5 cm clearance derived, 1 free cell of margin, 8 cm reach).
# Run from the repository root; a killed run resumes when rerun.
set -euo pipefail
HIDE=${HIDE:-hide}
A="clearance=0.025&reach=0.08&margin=1"  # agent/ball-arm@3's adapter; the scale (80) is derived
$HIDE report --out results/baselines/arm-test --sets table --split test --episodes 100 \
  --row "HiDe (agent/ball-arm@3)=agent/ball-arm@3" \
  --row "scripted pusher under planner/ball=planner/ball@1+controller/arm-pusher?$A" \
  --row "shortest path + arm controller=planner/shortest-path+controller/arm@3?$A" \
  --row "shortest path + scripted pusher=planner/shortest-path+controller/arm-pusher?$A" \
  --row "untrained planner + arm controller=planner/ball-init@1+controller/arm@3?$A"

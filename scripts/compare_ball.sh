#!/usr/bin/env bash
# The ball's comparison table on the test split: HiDe against the baselines on the paper's suites, the harder
# random sets and the scaling series. Choices fixed in results/baselines/choices.md before this ran.
# Run from the repository root (uses the bundled registry models/). A killed run resumes when rerun.
# RRT-S+LL*: arena controllers trained with more start noise (start_noise=0.3; with 1.0 seed 0 did not learn:
# 0 % greedy arena success after 200 episodes).
set -euo pipefail
HIDE=${HIDE:-hide}
seeds() { local spec="$1" out=""; for v in 1 2 3; do out="$out,${spec//@V/@$v}"; done; echo "${out#,}"; }
$HIDE report --out results/baselines/ball-test --sets complex,simple,harder,scaling --split test \
  --row "HiDe (agent/ball-ball)=agent/ball-ball@1" \
  --row "untrained planner=$(seeds 'planner/ball-init@V+controller/ball@1')" \
  --row "shortest path=planner/shortest-path+controller/ball@1" \
  --row "RRT+LL=$(seeds 'planner/rrt+controller/ball-arena@V')" \
  --row "RRT-S+LL=$(seeds 'planner/rrt-s+controller/ball-arena@V')" \
  --row "no planner=planner/direct+controller/ball@1"
# RRT-S+LL* in its own record (it ran beside the first command on the second core); same sets, split and seeds.
$HIDE report --out results/baselines/ball-rrt-s-star-test --sets complex,simple,harder,scaling --split test \
  --row "RRT-S+LL*=$(seeds 'planner/rrt-s+controller/ball-arena-noise@V')"

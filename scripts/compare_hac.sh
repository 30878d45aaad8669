#!/usr/bin/env bash
# HAC or HIRO (issue #18, the paper's Table I "HAC" and "HIRO" rows; docs/baselines-hrl.md) on the test split, beside HiDe's published
# agent of the same body, on the paper's suites (100 episodes per fixed layout). The recipe was written to
# results/baselines/choices.md before training. A killed run resumes when rerun.
#   scripts/compare_hac.sh ball                    # agent/hac-ball@1..3 (trained on the complex maze)
#   scripts/compare_hac.sh ball hac-ball-simple    # agent/hac-ball-simple@1..3 (trained on the simple maze)
#   scripts/compare_hac.sh ball hiro-ball          # agent/hiro-ball@1..3 (HIRO; the method is NAME's first word)
# REUSE: records whose cells (same layers, set, split, episodes, seed) are taken instead of evaluated again.
set -euo pipefail
HIDE=${HIDE:-hide}
BODY=${1:?usage: $0 BODY [NAME]}
NAME=${2:-hac-$BODY}
HIDE_AGENT=${HIDE_AGENT:-agent/$BODY-$BODY}
METHOD=$(tr '[:lower:]' '[:upper:]' <<< "${NAME%%-*}")   # hac-ball-simple -> HAC, hiro-ball -> HIRO
reuse=()
for f in ${REUSE:-}; do reuse+=(--reuse "$f"); done
$HIDE report --out "results/baselines/$NAME-test" --sets complex,simple --split test \
  --row "HiDe ($HIDE_AGENT)=$HIDE_AGENT" \
  --row "$METHOD (3 seeds)=agent/$NAME@1,agent/$NAME@2,agent/$NAME@3" "${reuse[@]}"

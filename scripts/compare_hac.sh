#!/usr/bin/env bash
# HAC or HIRO (issue #18, the paper's Table I "HAC" and "HIRO" rows; docs/baselines-hrl.md) on the test split, beside HiDe's published
# agent of the same body, on the paper's suites (100 episodes per fixed layout). The recipe was written to
# results/baselines/choices.md before training. A killed run resumes when rerun.
#   scripts/compare_hac.sh ball                    # agent/hac-ball@1..3 (trained on the complex maze)
#   scripts/compare_hac.sh ball hac-ball-simple    # agent/hac-ball-simple@1..3 (trained on the simple maze)
#   scripts/compare_hac.sh ball hiro-ball          # agent/hiro-ball@1..3 (HIRO; the method is NAME's first word)
# REUSE: records whose cells (same layers, set, split, episodes, seed) are taken instead of evaluated again.
# VERSIONS: the agent versions of the row ("1 2 3"); OUT: the record's stem (results/baselines/NAME-test).
#   VERSIONS="4 5 6" OUT=results/baselines/hiro-ball-v4-test scripts/compare_hac.sh ball hiro-ball
set -euo pipefail
HIDE=${HIDE:-hide}
BODY=${1:?usage: $0 BODY [NAME]}
NAME=${2:-hac-$BODY}
HIDE_AGENT=${HIDE_AGENT:-agent/$BODY-$BODY}
METHOD=$(tr '[:lower:]' '[:upper:]' <<< "${NAME%%-*}")   # hac-ball-simple -> HAC, hiro-ball -> HIRO
VERSIONS=${VERSIONS:-1 2 3}
OUT=${OUT:-results/baselines/$NAME-test}
reuse=()
for f in ${REUSE:-}; do reuse+=(--reuse "$f"); done
refs="" n=0
for v in $VERSIONS; do refs="$refs,agent/$NAME@$v"; n=$((n + 1)); done
$HIDE report --out "$OUT" --sets complex,simple --split test \
  --row "HiDe ($HIDE_AGENT)=$HIDE_AGENT" \
  --row "$METHOD ($n seeds)=${refs#,}" "${reuse[@]}"

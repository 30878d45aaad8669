#!/usr/bin/env bash
# The flat HRL baseline HIRO (the paper's Table I, docs/baselines-hrl.md): train one run per seed, publish its two
# layers and compose agent/$NAME, one version per seed. Every training run is resumable: if this script is
# killed, run it again; a seed already published (runs/<run>/published) is not published again.
#
#   scripts/reproduce_hiro.sh ant simple         # agent/hiro-ant, seeds 0 1 2 (the paper's Table I, left)
#   scripts/reproduce_hiro.sh ant complex        # Table I, right (NAME=hiro-ant-complex to keep them apart)
#   scripts/reproduce_hiro.sh ball complex       # agent/hiro-ball
#
# Environment: SEEDS ("0 1 2"), EPISODES (3000), STEPS (max_env_steps, 2000000: set it to the env steps of the
# HiDe row the HIRO row is compared with), NAME (hiro-BODY), RUNS (runs: where the run folders go), EXTRA (more
# `hide train` options, e.g. for a smoke test), HIDE (the hide executable), HIDE_REGISTRY (where to publish;
# default the bundled models/).
set -euo pipefail
# One script trains, publishes and composes both flat baselines; this one names the method.
METHOD=hiro exec "$(dirname "$0")/reproduce_hac.sh" "$@"

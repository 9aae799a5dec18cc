#!/usr/bin/env bash
# Retrains the shipped models in poseagent/models/ from the committed tables:
#   ranker.json (+ .meta.json)         poseagent rank train
#   verifier_geometric.*               poseagent verify train --verifier geometric
#   pvn.pt                             poseagent verify train --verifier pvn --preset $PVN_PRESET
# PVN_PRESET=shipped (default) takes minutes; PVN_PRESET=hour is the documented full run
# (about an hour on 2 cores; resumable with `--resume`, see `poseagent verify train --help`).
# PVN_PRESET=none keeps the current PVN checkpoint.
set -euo pipefail
cd "$(dirname "$0")/.."
SHARED=${SHARED:-../shared/data}
THREADS=${THREADS:-2}
PVN_PRESET=${PVN_PRESET:-shipped}
P=.venv/bin/poseagent
$P rank train --tables data/tables --out poseagent/models --threads "$THREADS" --quiet
$P verify train --verifier geometric --tables data/tables --data "$SHARED" --threads "$THREADS" --quiet
if [ "$PVN_PRESET" != none ]; then
  $P verify train --verifier pvn --preset "$PVN_PRESET" --tables data/tables --data "$SHARED" \
    --threads "$THREADS" --run-dir "runs/pvn_$PVN_PRESET" --quiet
fi

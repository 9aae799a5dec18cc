#!/usr/bin/env bash
# Retrains the shipped models in poseagent/models/ from the committed tables:
#   ranker.json (+ .meta.json)         poseagent rank train
#   verifier_geometric.*               poseagent verify train --verifier geometric
#   pvn.pt                             poseagent verify train --verifier pvn --preset $PVN_PRESET
# PVN_PRESET=hour (default) is the documented run that made the shipped checkpoint (about an
# hour on 2 cores, one thread; a killed run continues with RESUME=1, see `poseagent verify train
# --help`);
# PVN_PRESET=quick takes minutes; PVN_PRESET=none keeps the current PVN checkpoint.
set -euo pipefail
cd "$(dirname "$0")/.."
SHARED=${SHARED:-../shared/data}
THREADS=${THREADS:-2}
PVN_PRESET=${PVN_PRESET:-hour}
P=.venv/bin/poseagent
$P rank train --tables data/tables --out poseagent/models --threads "$THREADS" --quiet
$P verify train --verifier geometric --tables data/tables --data "$SHARED" --threads "$THREADS" --quiet
if [ "$PVN_PRESET" != none ]; then
  # A retrain starts from scratch; RESUME=1 continues a killed run in the same folder instead.
  if [ "${RESUME:-0}" = 1 ]; then resume=--resume; else rm -rf "runs/pvn_$PVN_PRESET"; resume=; fi
  $P verify train --verifier pvn --preset "$PVN_PRESET" --tables data/tables --data "$SHARED" \
    --threads 1 --run-dir "runs/pvn_$PVN_PRESET" --quiet $resume
fi

#!/usr/bin/env bash
# Rebuilds (or resumes) the committed tables for every set in ../shared/data:
#   data/tables/<set>/profiles.parquet    one row per pair (the profile features)
#   data/tables/<set>/candidates.parquet  one row per (pair, estimator), default estimator set
# Resumable: re-running skips what is done. Pairs run in one seeded random order per set, in
# passes that add STAGES[i] new pairs to every set before the next pass (the last pass runs the
# rest), so a build stopped at any point leaves a uniform sample of every set.
set -euo pipefail
cd "$(dirname "$0")/.."
SHARED=${SHARED:-../shared/data}
STAGES=${STAGES:-"40 60 100"}
WORKERS=${WORKERS:-2}
sets=$(find "$SHARED" -mindepth 1 -maxdepth 1 -type d -exec test -f {}/pairs.jsonl \; -printf "%f\n" | sort)
for set in $sets; do
  .venv/bin/poseagent profile --data "$SHARED/$set" --out "data/tables/$set/profiles.parquet" --quiet
done
for limit in $STAGES ""; do
  for set in $sets; do
    .venv/bin/poseagent table build "$SHARED/$set" --out "data/tables/$set/candidates.parquet" \
      --shuffle-seed 0 --workers "$WORKERS" --quiet ${limit:+--limit "$limit"}
  done
done

#!/usr/bin/env bash
# Rebuilds (or resumes) the committed tables for every set in ../shared/data:
#   data/tables/<set>/profiles.parquet    one row per pair (the profile features)
#   data/tables/<set>/candidates.parquet  one row per (pair, estimator), default estimator set
# Resumable: re-running skips what is done. Pairs run in a seeded random order, in two passes
# (first STAGE1 pairs of every set, then the rest), so a build stopped early still leaves a
# uniform sample of every set.
set -euo pipefail
cd "$(dirname "$0")/.."
SHARED=${SHARED:-../shared/data}
STAGE1=${STAGE1:-40}
WORKERS=${WORKERS:-1}
sets=$(find "$SHARED" -mindepth 1 -maxdepth 1 -type d -exec test -f {}/pairs.jsonl \; -printf "%f\n" | sort)
for set in $sets; do
  .venv/bin/poseagent profile --data "$SHARED/$set" --out "data/tables/$set/profiles.parquet" --quiet
done
for limit in "$STAGE1" ""; do
  for set in $sets; do
    .venv/bin/poseagent table build "$SHARED/$set" --out "data/tables/$set/candidates.parquet" \
      --shuffle-seed 0 --workers "$WORKERS" --quiet ${limit:+--limit "$limit"}
  done
done

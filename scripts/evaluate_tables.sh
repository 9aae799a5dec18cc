#!/usr/bin/env bash
# Every table-based figure in BENCHMARKS.md, from the committed tables (no estimator runs):
#   1. per-estimator figures and coverage          (poseagent table report)
#   2. the ranking evaluation                      (poseagent rank eval)
#   3. the verifier evaluation, both verifiers     (poseagent verify eval)
#   4. the PoseAgent evaluation report             (poseagent eval, on step 3's predictions)
# Reports land in $OUT (default runs/evaluation) and are copied to benchmarks/results/.
# Needs ../shared/data for the verifier inputs (images are read once per pair and cached in
# runs/cache/verifier). THREADS sets torch / XGBoost threads.
set -euo pipefail
cd "$(dirname "$0")/.."
SHARED=${SHARED:-../shared/data}
OUT=${OUT:-runs/evaluation}
THREADS=${THREADS:-2}
P=.venv/bin/poseagent
mkdir -p "$OUT"
$P table report --tables data/tables --data "$SHARED" > "$OUT/table_report.md"
$P rank eval --tables data/tables --out "$OUT/rank_eval" --threads "$THREADS" --quiet > /dev/null
$P verify eval --tables data/tables --data "$SHARED" --verifiers geometric,pvn \
  --threads "$THREADS" --out "$OUT/verify_eval" --quiet > /dev/null
$P eval --tables data/tables --predictions "$OUT/verify_eval/predictions.csv" \
  --out "$OUT/eval" > /dev/null
results=benchmarks/results
mkdir -p "$results/rank_eval" "$results/eval"
cp "$OUT/table_report.md" "$results/table_report.md"
cp "$OUT/rank_eval/"*.md "$OUT/rank_eval/"*.png "$results/rank_eval/"
cp "$OUT/verify_eval/report.md" "$results/verify_eval_report.md"
cp "$OUT/verify_eval/"calibration_*.png "$results/"
cp "$OUT/eval/"*.md "$OUT/eval/"*.png "$results/eval/"
echo "reports in $OUT, copied to $results/"

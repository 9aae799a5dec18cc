#!/usr/bin/env bash
# The main job on the bundled sample: sets up the environment if needed, runs PoseAgent on all
# 54 pairs of poseagent/sample/tum_fr3_office_small, writes traces and a summary under
# runs/sample/ (replacing the previous run there) and prints the result table.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/poseagent run --data poseagent/sample/tum_fr3_office_small --out runs/sample --overwrite "$@"

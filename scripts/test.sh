#!/usr/bin/env bash
# Sets up the environment if needed, then runs lint, format check, type check and the tests.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/ruff check .
.venv/bin/ruff format --check .
.venv/bin/mypy
.venv/bin/python -m agentkit.trace_schema --check
.venv/bin/pytest "$@"

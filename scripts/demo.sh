#!/usr/bin/env bash
# README command 1: set everything up (idempotent) and run `graspkit demo`.
# Extra arguments go to the demo, e.g. `bash scripts/demo.sh --quick`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec "${VENV:-.venv}/bin/graspkit" demo "$@"

#!/usr/bin/env bash
# README command 2: set everything up (idempotent), lint, and run the whole test suite
# (browser tests included). Extra arguments go to pytest.
set -uo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
bash scripts/setup.sh || { echo "test: set-up failed (see above)" >&2; exit 1; }
export PYTHONDONTWRITEBYTECODE=1 MPLBACKEND=Agg

"$VENV/bin/ruff" check . || { echo "test: ruff found problems (see above)" >&2; exit 1; }

"$VENV/bin/python" -m pytest "$@"
rc=$?
if [ "$rc" = "5" ]; then
  echo "test: ERROR: pytest collected no tests; the suite is missing or mis-configured" >&2
  exit 1
fi
exit "$rc"

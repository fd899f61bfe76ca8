#!/usr/bin/env bash
# README command 2: set everything up (idempotent): the demo's Python environment, then the
# browser and dbus-daemon the tests need (scripts/setup-test.sh: found, or installed with
# apt on Debian as root/sudo, or it says what to install); lint; run the whole test suite
# (browser tests included): in parallel, then the real-time tests alone. Extra arguments
# go to one pytest run instead.
set -uo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
BIN="$VENV/bin"
bash scripts/setup.sh || { echo "test: set-up failed (see above)" >&2; exit 1; }
[ -d "$VENV/Scripts" ] && [ ! -d "$VENV/bin" ] && BIN="$VENV/Scripts"  # Windows venv layout
bash scripts/setup-test.sh || { echo "test: the tests' browser / dbus-daemon are missing (see above)" >&2; exit 1; }
GRASPKIT_CHROMIUM=$(cat "$VENV/chromium-path")
export GRASPKIT_CHROMIUM MPLBACKEND=Agg
# Bytecode caches on (they are gitignored): pytest caches its assertion-rewritten test
# modules there, which halves each worker's collection (21 s -> 11 s here) and spares every
# subprocess the tests start a recompile. Some hosts switch them off for every process.
unset PYTHONDONTWRITEBYTECODE

"$BIN/ruff" check . || { echo "test: ruff found problems (see above)" >&2; exit 1; }

# pytest's exit code 5 means it collected nothing: a missing or mis-configured suite is an
# error here, never a pass.
run_pytest() {
  "$BIN/python" -m pytest "$@"
  local rc=$?
  if [ "$rc" = "5" ]; then
    echo "test: ERROR: pytest collected no tests ($*); the suite is missing or mis-configured" >&2
    return 1
  fi
  return "$rc"
}

if [ "$#" -gt 0 ]; then  # a subset the user chose: one run, as asked
  run_pytest "$@"
  exit $?
fi
# The whole suite in two phases: everything but the real-time tests in parallel on every
# core (pytest-xdist; a module's tests on one worker, so that a module fixture such as the
# quick demo runs once, the longest first: tests/conftest.py), then the real-time tests
# (records on real threads and asserts timing) alone, so that the other tests' load cannot
# stall them.
run_pytest -n "${GRASPKIT_TEST_WORKERS:-auto}" --dist loadscope -m "not realtime" --durations=15
rc1=$?
run_pytest -m realtime -p no:xdist --durations=10
rc2=$?
[ "$rc1" = "0" ] && [ "$rc2" = "0" ] && exit 0
echo "test: FAILED (parallel phase exit $rc1, real-time phase exit $rc2; see above)" >&2
exit 1

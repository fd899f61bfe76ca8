#!/usr/bin/env bash
# A virtual environment with graspkit and the extras $EXTRAS (default: all, what the tests
# need; scripts/demo.sh asks for demo: no device drivers, no Ray, no test tools). Needs only
# Python 3.10+: no root, no browser, no system packages; Linux, macOS or Windows (Git Bash /
# WSL). Idempotent. The browser tests need more: scripts/setup-test.sh.
#
# pip's own output goes to $VENV/setup.log; it is shown only when something fails.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
VENV=${VENV:-.venv}
EXTRAS=${EXTRAS:-all}

say() { echo "setup: $*"; }
fail() { echo "setup: ERROR: $*" >&2; exit 1; }

if ! command -v "$PYTHON" >/dev/null 2>&1; then
  if [ "$PYTHON" = python3 ] && command -v python >/dev/null 2>&1; then PYTHON=python
  else fail "no '$PYTHON' on PATH; install Python 3.10 or newer (python.org, or your package manager) or set PYTHON=/path/to/python3"
  fi
fi
"$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 10))' \
  || fail "$("$PYTHON" -V 2>&1) is too old; graspkit needs Python 3.10 or newer (set PYTHON=/path/to/python3.11)"

BIN="$VENV/bin"
[ -d "$VENV/Scripts" ] && [ ! -d "$VENV/bin" ] && BIN="$VENV/Scripts"  # Windows venv layout
if [ ! -x "$BIN/python" ] && [ ! -x "$BIN/python.exe" ]; then
  say "creating $VENV with $("$PYTHON" -V 2>&1)"
  "$PYTHON" -m venv "$VENV" || fail "could not create $VENV (Debian/Ubuntu: the python3-venv package provides it)"
  [ -d "$VENV/Scripts" ] && [ ! -d "$VENV/bin" ] && BIN="$VENV/Scripts"
fi

LOG="$VENV/setup.log"
STAMP="$VENV/.graspkit-installed-$EXTRAS"
fresh() { [ -f "$1" ] && [ ! pyproject.toml -nt "$1" ]; }
if ! fresh "$STAMP" && ! fresh "$VENV/.graspkit-installed-all"; then  # `all` holds every other set
  : >"$LOG"
  pip_quiet() {  # pip, its output to the log; on failure the log's tail and where it is
    if ! "$BIN/python" -m pip "$@" >>"$LOG" 2>&1; then
      echo "setup: ERROR: pip $* failed; the last lines of $LOG:" >&2
      tail -n 40 "$LOG" >&2
      exit 1
    fi
  }
  # uv installs (its cache makes a reinstall of the 5.5 GB torch take seconds instead of
  # about 100 s), from the sources pip is configured with (scripts/uv_sources.py); pip
  # itself when uv cannot be had, or with GRASPKIT_INSTALLER=pip.
  UV=""
  if [ "${GRASPKIT_INSTALLER:-uv}" = uv ]; then
    if [ -x "$BIN/uv" ] || "$BIN/python" -m pip install -q --disable-pip-version-check uv >>"$LOG" 2>&1; then
      UV="$BIN/uv"
    else
      say "uv could not be installed (see $LOG); installing with pip instead"
    fi
  fi
  if [ -n "$UV" ]; then
    say "installing graspkit[$EXTRAS] with uv (torch included; a few minutes the first time; log: $LOG)"
    UV_SOURCES=()  # a read loop, not mapfile: macOS's bash 3.2 has none
    while IFS= read -r option; do [ -n "$option" ] && UV_SOURCES+=("$option"); done \
      < <("$BIN/python" scripts/uv_sources.py)
    if ! "$UV" pip install --python "$BIN/python" ${UV_SOURCES[@]+"${UV_SOURCES[@]}"} -e ".[$EXTRAS]" >>"$LOG" 2>&1; then
      # e.g. an index that needs pip's keyring or a setting uv does not share: pip decides
      say "uv could not install (its last lines: below); installing with pip instead"
      tail -n 5 "$LOG" | sed 's/^/setup:   /'
      UV=""
    fi
  fi
  if [ -z "$UV" ]; then
    say "updating pip"
    pip_quiet install -q --disable-pip-version-check --upgrade pip
    say "installing graspkit[$EXTRAS] (torch included; a few minutes the first time; log: $LOG)"
    pip_quiet install -q --disable-pip-version-check -e ".[$EXTRAS]"
  fi
  touch "$STAMP"
fi
say "ready: $("$BIN/graspkit" --version) in $VENV"

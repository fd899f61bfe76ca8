"""Print, one per line, the `uv pip install` options that give uv the package sources pip
is configured with on this machine.

Why: scripts/setup.sh installs with uv (its cache turns a 5.5 GB torch install from about
100 s into a few seconds), but uv does not read pip's configuration (pip.conf, PIP_*
variables). A machine whose pip points at local wheel folders, a mirror or a constraints
file (this project's machines do all three) must get the same packages from uv as from
pip, so the sources pip would use are handed over explicitly. pip's precedence is kept:
PIP_* variables over the [install] section over [global]. pip considers every index and
every find-links folder and takes the best version among them; uv only does that with
`--index-strategy unsafe-best-match`, which is therefore passed whenever more than one
source is configured.

Run with the environment's own python: `python scripts/uv_sources.py`.
"""

from __future__ import annotations

import subprocess
import sys

# pip option -> uv option; the multi-valued ones hold whitespace-separated lists in pip.
_SINGLE = {"index-url": "--index-url"}
_MULTI = {
    "extra-index-url": "--extra-index-url",
    "find-links": "--find-links",
    "constraint": "--constraint",
}
_FLAGS = {"no-index": "--no-index"}
_PRECEDENCE = (":env:", "install", "global")  # first found wins, as in pip


def parse_pip_config(text: str) -> dict[str, str]:
    """`pip config list` lines (`section.key='value'`) -> key: value by pip's precedence."""
    found: dict[tuple[str, str], str] = {}
    for line in text.splitlines():
        name, sep, value = line.partition("=")
        if not sep or "." not in name:
            continue
        section, _, key = name.rpartition(".")
        found[(section, key)] = value.strip().strip("'\"")
    settings: dict[str, str] = {}
    for key in {key for _, key in found}:
        for section in _PRECEDENCE:
            if (section, key) in found:
                settings[key] = found[(section, key)]
                break
    return settings


def uv_options(settings: dict[str, str]) -> list[str]:
    """The uv options for pip's settings (unknown or unset keys add nothing)."""
    options: list[str] = []
    sources = 0
    for key, flag in _SINGLE.items():
        if settings.get(key):
            options += [flag, settings[key]]
    for key, flag in _MULTI.items():
        for value in settings.get(key, "").split():
            options += [flag, value]
            sources += key != "constraint"
    for key, flag in _FLAGS.items():
        if settings.get(key, "").lower() in ("1", "true", "yes", "on"):
            options.append(flag)
    if sources:
        options += ["--index-strategy", "unsafe-best-match"]
    return options


def main() -> int:
    listed = subprocess.run(
        [sys.executable, "-m", "pip", "config", "list"], capture_output=True, text=True
    )
    if listed.returncode != 0:  # no pip, or a broken config: uv's own defaults
        return 0
    print("\n".join(uv_options(parse_pip_config(listed.stdout))))
    return 0


if __name__ == "__main__":
    sys.exit(main())

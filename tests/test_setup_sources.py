"""scripts/uv_sources.py hands uv the package sources pip is configured with, so that
scripts/setup.sh installs the same packages with uv as pip would: read from a real pip's
`pip config list`, with pip's precedence."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "uv_sources.py"


def _run(config_text: str | None, env_extra: dict[str, str], tmp_path: Path) -> list[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PIP_", "UV_"))}
    conf = tmp_path / "pip.conf"
    if config_text is None:
        env["PIP_CONFIG_FILE"] = os.devnull  # pip then reads no configuration file at all
    else:
        conf.write_text(config_text)
        env["PIP_CONFIG_FILE"] = str(conf)
    env.update(env_extra)
    out = subprocess.run(
        [sys.executable, str(SCRIPT)], env=env, capture_output=True, text=True, check=True
    )
    return out.stdout.split()


def test_no_configuration_gives_uv_its_defaults(tmp_path):
    assert _run(None, {}, tmp_path) == []


def test_environment_variables_and_lists_become_options(tmp_path):
    got = _run(
        None,
        {
            "PIP_FIND_LINKS": "/wheels/a /wheels/b",
            "PIP_EXTRA_INDEX_URL": "file:///mirror/simple",
            "PIP_INDEX_URL": "https://example.invalid/simple",
        },
        tmp_path,
    )
    assert got == [
        "--index-url", "https://example.invalid/simple",
        "--extra-index-url", "file:///mirror/simple",
        "--find-links", "/wheels/a",
        "--find-links", "/wheels/b",
        # pip takes the best version over all sources; uv only with this strategy
        "--index-strategy", "unsafe-best-match",
    ]


def test_pips_precedence_env_over_install_over_global(tmp_path):
    config = (
        "[global]\nfind-links = /from/global\nconstraint = /from/global.txt\n"
        "extra-index-url = file:///global/simple\n"
        "[install]\nfind-links = /from/install\n"
    )
    got = _run(config, {"PIP_EXTRA_INDEX_URL": "file:///env/simple"}, tmp_path)
    assert got == [
        "--extra-index-url", "file:///env/simple",
        "--find-links", "/from/install",
        "--constraint", "/from/global.txt",
        "--index-strategy", "unsafe-best-match",
    ]


def test_a_constraints_file_alone_keeps_uvs_index_strategy(tmp_path):
    got = _run("[global]\nconstraint = /c.txt\nno-index = true\n", {}, tmp_path)
    assert got == ["--constraint", "/c.txt", "--no-index"]

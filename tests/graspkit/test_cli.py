import json
import subprocess
import sys

import pytest

from graspkit import cli


def run(*args, check=True):
    proc = subprocess.run([sys.executable, "-m", "graspkit", *args], capture_output=True, text=True, timeout=120)
    if check and proc.returncode != 0:
        raise AssertionError(f"graspkit {args} exited {proc.returncode}: {proc.stderr}")
    return proc


def test_version():
    from graspkit import __version__

    assert __version__ in run("--version").stdout


def test_every_subcommand_has_help():
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    names = list(sub.choices)
    assert {"demo", "ranking"} <= set(names)
    for name in names:
        out = run(name, "--help").stdout
        assert "usage: graspkit " + name in out


def test_ranking_compare_worked_example():
    out = json.loads(run("ranking", "compare", "0,1,2,3,4", "0,2,1,3,4", "--json").stdout)
    assert out["average_overlap"] == pytest.approx(0.9)
    assert out["chance"] == pytest.approx(0.6)


def test_bad_ranking_is_a_clear_error_without_traceback():
    proc = run("ranking", "compare", "0,0,1,2,3", "0,1,2,3,4", check=False)
    assert proc.returncode == 2
    assert "repeats grasp index 0" in proc.stderr and "Traceback" not in proc.stderr
    proc = run("ranking", "fit", "open_palm,hook", check=False)
    assert proc.returncode == 2 and "unknown grasp 'hook'" in proc.stderr

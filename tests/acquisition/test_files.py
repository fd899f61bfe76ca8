"""Crash safety (SIGKILL then recover), inspect on foreign files, disk full, config."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from acquisition.config import load_config
from acquisition.devices.base import DeviceError
from acquisition.factory import open_devices
from acquisition.inspect import inspect_path
from acquisition.recover import recover
from acquisition.stills import read_stills

ROOT = Path(__file__).resolve().parents[2]
SHARED_MCAP = ROOT.parent / "shared" / "data" / "mcap"

DEVICES_TOML = """
[recorder]
flush_interval_s = 0.2
reserve_mb = 0
[sim]
eye_width = 160
eye_height = 120
hand_width = 320
hand_height = 240
hand_video_width = 96
hand_video_height = 64
hand_time_scale = 0.1
"""


def _cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "graspkit", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=120, **kw)


def test_sigkill_then_recover(tmp_path):
    cfg = tmp_path / "devices.toml"
    cfg.write_text(DEVICES_TOML)
    proc = subprocess.Popen([sys.executable, "-m", "graspkit", "record", "--session", "K", "--object", "mug",
                             "--orientation", "h0", "--simulate", "--duration", "30", "--config", str(cfg),
                             "--out", str(tmp_path), "--quiet"], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    path = tmp_path / "K" / "mug--h0--t000.mcap"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not path.exists() or path.stat().st_size < 200_000):
        time.sleep(0.1)
    time.sleep(0.5)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    assert path.stat().st_size >= 200_000
    with open(path, "rb") as f:  # truncated: no footer, so no summary for an indexed reader
        try:
            summary = make_reader(f).get_summary()
        except Exception:  # noqa: BLE001 - the reader may also fail outright on the garbage tail
            summary = None
        assert summary is None
    info = inspect_path(path)["files"][0]
    assert not info["indexed"] and "recover" in info["notes"][0]
    r = _cli("recover", str(path))
    assert r.returncode == 0, r.stderr
    out = path.with_name("mug--h0--t000.recovered.mcap")
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        counts = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
        events = [json.loads(m.data) for _s, ch, m in reader.iter_messages(topics=["/events"])]
    assert counts["/eye/image"] > 10 and counts["/myo/emg"] > 50 and counts["/hand/still"] == 1
    assert any("recovered" in e.get("detail", "") for e in events)
    assert {s.view for s in read_stills(out)} == {"eye", "hand"}  # the later stages can use it
    assert summary.chunk_indexes and summary.metadata_indexes


def test_inspect_reads_foreign_files():
    assert SHARED_MCAP.exists(), f"third-party MCAP files missing at {SHARED_MCAP}; shared/ ships beside the repo"
    rep = inspect_path(SHARED_MCAP)
    assert not rep["errors"], rep["errors"]
    by_name = {Path(f["path"]).name: f for f in rep["files"]}
    assert len(by_name) >= 10
    lb = by_name["lichtblick_custom-camera-model.mcap"]
    assert any(t["schema"] == "foxglove.CompressedImage" and t["count"] > 0 for t in lb["topics"])
    talker = by_name["rosbag2_talker.mcap"]
    assert sum(t["count"] for t in talker["topics"]) > 0 and talker["duration_s"] > 0
    r = _cli("inspect", str(SHARED_MCAP / "rosbag2_talker.mcap"), "--json")
    assert r.returncode == 0 and json.loads(r.stdout)["files"][0]["topics"]


def test_disk_full_closes_a_valid_file(tmp_path):
    cfg = tmp_path / "devices.toml"
    cfg.write_text(DEVICES_TOML)
    code = (
        "import resource, signal, sys\n"
        "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
        "resource.setrlimit(resource.RLIMIT_FSIZE, (300_000, 300_000))\n"
        "from graspkit.cli import main\n"
        f"sys.exit(main(['record','--session','D','--object','o','--orientation','r','--simulate',"
        f"'--duration','30','--config',{str(cfg)!r},'--out',{str(tmp_path)!r},'--quiet']))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=90)
    assert r.returncode == 1, r.stderr
    assert "disk full" in r.stderr and "rebuilt" in r.stderr
    path = tmp_path / "D" / "o--r--t000.mcap"
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics.message_count > 0
    s = json.loads((tmp_path / "D" / "session.json").read_text())
    assert s["trials"][0]["status"] == "incomplete"


def test_device_that_will_not_open(tmp_path, make_config):
    c = make_config()
    c.myo.simulate = False
    c.eye.simulate = c.hand.simulate = True
    with pytest.raises(DeviceError, match="myo"):
        open_devices(c, simulate={"eye", "hand"})
    r = _cli("record", "--session", "X", "--object", "a", "--orientation", "b", "--simulate", "eye,hand",
             "--duration", "1", "--out", str(tmp_path))
    assert r.returncode == 2 and "myo" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "X").exists() or not list((tmp_path / "X").glob("*.mcap"))


def test_config_errors_name_the_key(tmp_path):
    p = tmp_path / "d.toml"
    p.write_text("[eye]\nfps = 'fast'\n")
    with pytest.raises(ValueError, match=r"\[eye\].fps"):
        load_config(p)
    p.write_text("[eye]\nfpz = 30\n")
    with pytest.raises(ValueError, match="fpz"):
        load_config(p)
    p.write_text("[myo]\nlatency_ms = 30\n[sim]\nmyo_loss = 0.0\n")
    c = load_config(p)
    assert c.myo.latency_ms == 30.0 and c.sim.myo_loss == 0.0
    with pytest.raises(FileNotFoundError):
        load_config(tmp_path / "missing.toml")


def test_recover_refuses_non_mcap(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_bytes(b"not an mcap")
    with pytest.raises(ValueError, match="not an MCAP"):
        recover(p)
    assert os.path.getsize(p) == 11

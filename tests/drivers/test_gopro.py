"""The GoPro driver over real HTTP against the Open GoPro emulator on 127.0.0.1."""

from __future__ import annotations

import datetime as dt
import socket
import time

import cv2
import numpy as np
import pytest
import requests

from acquisition.devices.base import DeviceError, host_now_ns
from acquisition.drivers.gopro import (
    GoProCamera,
    GoProConfig,
    configured_host,
    parse_media_list,
    parse_state,
    usb_host,
)
from acquisition.drivers.shutter_timing import (
    FlashTrial,
    ShutterLatency,
    calibrate_shutter_latency,
    estimate_capture_time,
    flash_intervals,
    region_brightness,
)


def _cfg(emu, **kw):
    base = dict(host="127.0.0.1", port=emu.port, poll_s=0.01, keep_alive_s=0.0, timeout_s=2.0,
                ready_timeout_s=2, capture_timeout_s=3)
    return GoProConfig(**{**base, **kw})


def _paths(emu):
    return [p for p, _a, _t in emu.requests]


# -- addressing and parsing --------------------------------------------------------------
def test_usb_address_from_serial_as_documented():
    assert usb_host("C0000123456789") == "172.27.189.51"  # the spec's own example
    assert GoProCamera(GoProConfig(serial="C3441324567890")).base_url == "http://172.28.190.51:8080"
    assert GoProCamera(GoProConfig(connection="wifi")).base_url == "http://10.5.5.9:8080"
    assert configured_host(GoProConfig(host="127.0.0.1", serial="C3441324567890")) == "127.0.0.1"
    assert configured_host(GoProConfig()) is None  # discovered from the network at connect
    with pytest.raises(ValueError, match="fewer than 3 digits"):
        usb_host("AB1")


def test_parse_state_and_media_list_shapes():
    st = parse_state({"status": {"8": 1, "10": 0, "70": 55}, "settings": {"2": 1}})
    assert st == {"status": {8: 1, 10: 0, 70: 55}, "settings": {2: 1}}
    files = parse_media_list({"id": "1", "media": [{"d": "100GOPRO", "fs": [
        {"n": "GOPR0001.JPG", "cre": "1696600109", "mod": "1696600109", "s": "2806303"},
        {"n": "GX010002.MP4", "cre": "1696600200", "mod": "1696600210", "s": "9000000"}]}]})
    assert [f.path for f in files] == ["100GOPRO/GOPR0001.JPG", "100GOPRO/GX010002.MP4"]
    assert files[0].is_photo and files[1].is_video and files[0].size == 2806303


# -- connect, capture, download ----------------------------------------------------------
def test_connect_takes_control_sets_clock_and_photo_preset(gopro_emulator):
    emu = gopro_emulator()
    cam = GoProCamera(_cfg(emu))
    before = dt.datetime.now().astimezone()
    with cam:
        info = cam.info()
        paths = _paths(emu)
        assert paths[:3] == ["/gopro/camera/control/wired_usb", "/gopro/version", "/gopro/camera/info"]
        assert "/gopro/camera/presets/load" in paths
        assert emu.state.usb_controlled == 1 and emu.state.preset == 65536
        date = dt.datetime.strptime(emu.state.clock["date"] + " " + emu.state.clock["time"], "%Y_%m_%d %H_%M_%S")
        assert abs((date - before.replace(tzinfo=None)).total_seconds()) < 5
        assert emu.state.clock["tzone"] == int(before.utcoffset().total_seconds() // 60)
        assert info["model"] == "HERO11 Black" and info["serial"] == "C3441324567890"
        assert info["open_gopro_version"] == "2.0"
        assert "uncalibrated" in info["shutter_latency"]


def test_capture_downloads_the_cameras_jpeg_and_estimates_its_time(gopro_emulator):
    emu = gopro_emulator(photo_size=(912, 684), shutter_latency_s=0.08)
    cam = GoProCamera(_cfg(emu, shutter_latency_ms=80, shutter_uncertainty_ms=5, shutter_latency_calibrated=True))
    with cam:
        s1 = cam.capture()
        s2 = cam.capture()
    assert [s1.filename, s2.filename] == ["100GOPRO/GOPR0001.JPG", "100GOPRO/GOPR0002.JPG"]
    assert s1.data == emu.state.media[0].data and s2.data == emu.state.media[1].data
    assert (s1.width, s1.height) == (912, 684)
    assert cv2.imdecode(np.frombuffer(s1.data, np.uint8), cv2.IMREAD_COLOR).shape == (684, 912, 3)
    for s, true_ns in zip((s1, s2), emu.exposures, strict=True):
        assert s.trigger_ns <= s.ack_ns <= s.host_ns
        err = abs(s.capture_ns - true_ns)
        assert err <= max(3 * s.capture_uncertainty_ns, 5_000_000)
        assert s.capture_uncertainty_ns >= 5_000_000
    # no command but status queries was sent while the camera was busy/encoding
    shutter_times = [t for p, _a, t in emu.requests if p.endswith("/shutter/start")]
    assert len(shutter_times) == 2


def test_waits_while_busy_before_firing(gopro_emulator):
    emu = gopro_emulator()
    cam = GoProCamera(_cfg(emu))
    with cam:
        emu.state.busy_until = time.monotonic() + 0.3  # e.g. the SD card is being written
        t0 = host_now_ns()
        cam.capture()
    shutter_at = next(t for p, _a, t in emu.requests if p.endswith("/shutter/start"))
    assert (shutter_at - t0) / 1e9 >= 0.29
    polls = [p for p, _a, t in emu.requests if p == "/gopro/camera/state" and t0 <= t < shutter_at]
    assert len(polls) >= 3


def test_camera_rejects_commands_while_busy_with_503(gopro_emulator):
    emu = gopro_emulator()
    emu.state.busy_until = time.monotonic() + 5
    r = requests.get(f"{emu.url}/gopro/media/list", timeout=2)
    assert r.status_code == 503 and r.json() == {"message": "Camera is busy"}
    assert requests.get(f"{emu.url}/gopro/camera/state", timeout=2).json()["status"]["8"] == 1


def test_busy_forever_is_a_clear_error(gopro_emulator):
    emu = gopro_emulator()
    with GoProCamera(_cfg(emu, ready_timeout_s=0.3)) as cam:
        emu.state.busy_until = time.monotonic() + 60
        with pytest.raises(DeviceError, match=r"GoPro 'hand' stayed busy.*status 8 = 1.*power-cycle"):
            cam.capture()


def test_http_errors_name_the_device_endpoint_and_remedy(gopro_emulator):
    emu = gopro_emulator()
    with GoProCamera(_cfg(emu)) as cam:
        emu.fail_next["/gopro/camera/shutter/start"] = (500, {"error": 1})
        with pytest.raises(DeviceError, match=r"GoPro 'hand': GET /gopro/camera/shutter/start answered HTTP 500.*power-cycle"):
            cam.capture()
        with pytest.raises(DeviceError, match="HTTP 400.*preset"):
            cam.load_preset(12345)
    emu.fail_next["/gopro/camera/control/wired_usb"] = (403, {"error": "forbidden"})
    with pytest.raises(DeviceError, match="HTTP 403.*GoPro Connect"):
        GoProCamera(_cfg(emu)).connect()


def test_no_camera_at_the_address(gopro_emulator):
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cam = GoProCamera(GoProConfig(name="hand", host="127.0.0.1", port=port, timeout_s=0.5))
    with pytest.raises(DeviceError, match=r"GoPro 'hand': no answer from http://127.0.0.1:\d+/gopro/camera/control/wired_usb.*USB-C cable"):
        cam.connect()
    assert not cam.is_connected


def test_photo_that_never_arrives(gopro_emulator):
    emu = gopro_emulator()
    with GoProCamera(_cfg(emu, capture_timeout_s=0.4)) as cam:
        emu._add = lambda name, data: None  # an SD card that stores nothing
        with pytest.raises(DeviceError, match="no new photo appeared.*SD card"):
            cam.capture()


def test_download_by_media_entry_and_missing_file(gopro_emulator, tmp_path):
    emu = gopro_emulator()
    with GoProCamera(_cfg(emu, keep_copies_in=str(tmp_path / "copies"))) as cam:
        cam.capture()
        media = cam.media_list()[0]
        assert cam.download(media) == emu.state.media[0].data
        assert (tmp_path / "copies" / "100GOPRO_GOPR0001.JPG").read_bytes() == emu.state.media[0].data
        with pytest.raises(DeviceError, match="HTTP 404"):
            cam.download("100GOPRO/GOPR9999.JPG")


def test_keep_alive_thread(gopro_emulator):
    emu = gopro_emulator()
    with GoProCamera(_cfg(emu, keep_alive_s=0.05)) as cam:
        deadline = time.monotonic() + 5
        while cam.stats().extra.get("keep_alive_ok", 0) < 3 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert cam.stats().extra["keep_alive_ok"] >= 3 and emu.state.keep_alives >= 3
    n = emu.state.keep_alives
    time.sleep(0.15)
    assert emu.state.keep_alives == n  # stopped with the camera


def test_video_clip_with_start_time(gopro_emulator, tmp_path):
    emu = gopro_emulator(shutter_latency_s=0.05)
    cam = GoProCamera(_cfg(emu, shutter_latency_ms=50, shutter_uncertainty_ms=5))
    with cam:
        cam.start_video()
        assert emu.state.recording and emu.status_map(time.monotonic())["96"] == 1000
        with pytest.raises(DeviceError, match="already recording"):
            cam.start_video()
        time.sleep(0.4)
        clip = cam.stop_video()
        assert emu.state.preset == 65536  # back in photo mode for the stills
        assert cam.stop_video() is None
    assert clip.name.startswith("GX01") and clip.name.endswith(".MP4")
    assert clip.media_type == "video/mp4" and clip.data[4:8] == b"ftyp"
    assert abs(clip.start_ns - emu.exposures[0]) < 30_000_000
    assert 0.35 < clip.duration_s < 1.5
    mp4 = tmp_path / clip.name  # the clip must decode as video
    mp4.write_bytes(clip.data)
    ok, frame = cv2.VideoCapture(str(mp4)).read()
    assert ok and frame.shape[:2] == (240, 320)


# -- capture-time estimation and calibration ---------------------------------------------
def test_estimate_capture_time_combines_latency_and_round_trip():
    lat = ShutterLatency(mean_s=0.1, sd_s=0.01)
    est = estimate_capture_time(1_000_000_000, 1_020_000_000, lat)
    assert est.capture_ns == 1_110_000_000
    assert est.uncertainty_ns == round(np.hypot(10_000_000, 20_000_000 / np.sqrt(12)))
    with pytest.raises(ValueError):
        estimate_capture_time(2, 1, lat)


def test_calibration_recovers_latency_from_synthetic_trials():
    true_lat = 0.137
    rng = np.random.default_rng(3)
    trials = []
    for off in np.linspace(-0.05, 0.25, 31):  # flash starts `off` s after the command midpoint
        mid = int(10e9 + rng.integers(0, 1e9))
        rtt = int(rng.integers(2e6, 8e6))
        on, off_ns = mid + int(off * 1e9), mid + int((off + 0.05) * 1e9)
        exposure = mid + true_lat * 1e9
        trials.append(FlashTrial(mid - rtt // 2, mid + rtt // 2, on, off_ns, on <= exposure < off_ns))
    lat = calibrate_shutter_latency(trials, frame_period_s=0)
    assert lat.calibrated and lat.consistent == len(trials)
    assert abs(lat.mean_s - true_lat) < 0.006
    assert lat.sd_s < 0.01
    with pytest.raises(ValueError, match="straddle the flash"):
        calibrate_shutter_latency([FlashTrial(0, 1, 10, 20, False)] * 5)
    with pytest.raises(ValueError, match="at least 4"):
        calibrate_shutter_latency(trials[:2])


def test_flash_intervals_from_webcam_frames():
    t = [0, 10, 20, 30, 40, 50]
    assert flash_intervals(t, [5, 200, 210, 4, 3, 220], 100) == [(10, 30), (50, 2**62)]


def test_shutter_latency_calibration_against_the_emulator(gopro_emulator):
    """End to end: a sync flash drawn into the emulated photos, the real driver over HTTP,
    the brightness of the flash region, the pure calibration."""
    flashes: list[tuple[int, int]] = []

    def flash(t_ns):
        return any(a <= t_ns < b for a, b in flashes)

    emu = gopro_emulator(shutter_latency_s=0.1, photo_encode_s=0.01, photo_size=(160, 120), flash=flash)
    cam = GoProCamera(_cfg(emu))
    trials = []
    with cam:
        for k, lead in enumerate(np.linspace(0.02, 0.2, 10)):
            start = host_now_ns() + int(lead * 1e9)
            flashes.append((start, start + 60_000_000))  # a 60 ms flash `lead` s from now
            still = cam.capture()
            lit = region_brightness(still.data, (0.0, 0.0, 0.25, 0.25)) > 128
            trials.append(FlashTrial(still.trigger_ns, still.ack_ns, *flashes[k], lit))
    assert 0 < sum(t.lit for t in trials) < len(trials)
    lat = calibrate_shutter_latency(trials, frame_period_s=1 / 30)
    # a trial whose round trip is long can sit on the edge of the flash; the rest agree
    assert lat.consistent >= len(trials) - 2
    assert abs(lat.mean_s - 0.1) < 0.03
    # the calibrated latency now makes the estimate match the emulator's true exposure
    cam2 = GoProCamera(_cfg(emu, shutter_latency_ms=lat.mean_s * 1e3, shutter_uncertainty_ms=lat.sd_s * 1e3,
                          shutter_latency_calibrated=True))
    with cam2:
        s = cam2.capture()
    assert abs(s.capture_ns - emu.exposures[-1]) < 30_000_000


def test_emulator_command_line_serves_a_camera():
    """``python -m acquisition.emulators.gopro_http`` (what users run) answers like a camera."""
    import re
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    proc = subprocess.Popen([sys.executable, "-m", "acquisition.emulators.gopro_http", "--port", "0"],
                            stdout=subprocess.PIPE, text=True, cwd=root)
    try:
        line = proc.stdout.readline()
        port = int(re.search(r"127\.0\.0\.1:(\d+)", line).group(1))
        assert requests.get(f"http://127.0.0.1:{port}/gopro/version", timeout=5).json() == {"version": "2.0"}
    finally:
        proc.terminate()
        proc.wait(timeout=10)

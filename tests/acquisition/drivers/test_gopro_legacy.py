"""The legacy (gpControl) GoPro driver over real HTTP and UDP against its emulator on 127.0.0.1.

Every packet stays on the loopback interface: the cameras are told the emulator's ports, and
Wake-on-LAN / keep-alive datagrams go to 127.0.0.1 only.
"""

from __future__ import annotations

import datetime as dt
import socket
import time

import cv2
import numpy as np
import pytest
import requests

from acquisition.config import GoProConfig
from acquisition.devices.base import DeviceError, host_now_ns
from acquisition.drivers.gopro_legacy import (
    GoProLegacyCamera,
    decode_date_time,
    encode_date_time,
    normalize_mac,
    parse_gpmedia_list,
    wol_packet,
)
from acquisition.emulators.gopro_legacy_http import GoProLegacyEmulator, LegacySettings

QUICK = dict(shutter_latency_s=0.08, photo_encode_s=0.05, mode_busy_s=0.02, video_finalize_s=0.05,
             wake_s=0.05, app_connect_s=0.05, photo_size=(320, 240), video_size=(160, 120))


@pytest.fixture
def legacy():
    """Start emulators with quick timings; all are stopped at the end of the test."""
    emus: list[GoProLegacyEmulator] = []

    def make(model: str = "HERO5 Black", **kw) -> GoProLegacyEmulator:
        emu = GoProLegacyEmulator(LegacySettings(model=model, **{**QUICK, **kw})).start()
        emus.append(emu)
        return emu

    yield make
    for emu in emus:
        emu.stop()


def _cam(emu, mac: str = "", wake_timeout_s: float = 2.0, **kw) -> GoProLegacyCamera:
    base = dict(type="gopro-legacy", host="127.0.0.1", port=emu.port, media_port=emu.media_port,
                poll_s=0.01, keep_alive_s=0.0, timeout_s=1.0, ready_timeout_s=2.0, capture_timeout_s=3.0)
    return GoProLegacyCamera(GoProConfig(**{**base, **kw}), mac=mac, wake_ports=(emu.wake_port,),
                             stream_port=emu.stream_port, wake_timeout_s=wake_timeout_s)


def _wait(cond, timeout: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)
    return True


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# -- pure helpers ------------------------------------------------------------------------
def test_wake_packet_clock_and_media_list_formats():
    pkt = wol_packet("D6:D9:19:FC:23:DD")
    assert len(pkt) == 102 and pkt[:6] == b"\xff" * 6 and pkt[6:12] == bytes.fromhex("d6d919fc23dd") == pkt[-6:]
    assert normalize_mac("d6-d9-19-fc-23-dd") == "d6d919fc23dd" and normalize_mac("nope") == ""
    with pytest.raises(ValueError):
        wol_packet("12:34")
    # the documented example: %11%0b%10%11%29%2c = 2017-11-16 17:41:44
    when = dt.datetime(2017, 11, 16, 17, 41, 44)
    assert encode_date_time(when) == "%11%0b%10%11%29%2c"
    assert decode_date_time("%11%0b%10%11%29%2c") == when == decode_date_time("%11%b%10%11%29%2c")
    assert decode_date_time("") is None
    files = parse_gpmedia_list({"id": "1", "media": [{"d": "131GOPRO", "fs": [
        {"n": "GOPR8204.MP4", "mod": "1495712610", "ls": "-1", "s": "54447740"},
        {"n": "GOPR8205.JPG", "mod": "1495729970", "ls": "-1", "s": "2036141"}]}]})
    assert [f.path for f in files] == ["131GOPRO/GOPR8204.MP4", "131GOPRO/GOPR8205.JPG"]
    assert files[0].is_video and files[1].is_photo and files[0].created == 1495712610


def test_defaults_are_the_cameras_own_address_and_ports():
    cam = GoProLegacyCamera(GoProConfig(type="gopro-legacy"))
    assert cam.base_url == "http://10.5.5.9:80" and cam.media_url == "http://10.5.5.9:8080"
    assert cam.wake_ports == (9, 7) and cam.stream_port == 8554
    assert not cam.is_connected  # nothing was sent


# -- connect, identity, clock -------------------------------------------------------------
def test_connect_reads_identity_sets_clock_and_photo_mode(legacy):
    emu = legacy("HERO5 Black")
    before = dt.datetime.now()
    with _cam(emu) as cam:
        info = cam.info()
        assert info["model"] == "HERO5 Black" and info["serial"] == "C3161324567890"
        assert info["firmware"] == "HD5.02.02.60.00" and info["api"] == "gpControl"
        assert info["mac"] == "d6d919fc23dd"  # learned from /gp/gpControl/info for later wake-ups
        assert abs((emu.clock() - before).total_seconds()) < 5
        assert emu.state.clock_sets == 1
        assert abs((cam.camera_clock() - before).total_seconds()) < 5
        raw = next(a for p, a, _t in emu.requests if p.endswith("/setup/date_time"))
        assert len(raw["p"]) == 6  # six bytes, sent as %XX escapes
        assert (emu.state.mode, emu.state.sub_mode) == (1, 1)  # photo, single (HERO5+)
        assert cam.battery_percent() == 87 and cam.battery_bars() == 3


@pytest.mark.parametrize("model,percent", [("HERO Session", None), ("HERO8 Black", 87)])
def test_probe_keys(legacy, model, percent):
    emu = legacy(model)
    got = _cam(emu, mac=emu.settings.mac).probe()
    assert {"api", "version", "model", "serial", "firmware", "ready", "battery_percent",
            "battery_bars", "photos"} <= set(got)
    assert got["api"] == "gpControl" and got["model"] == model and got["ready"] is True
    assert got["battery_percent"] == percent and got["battery_bars"] == 3 and got["photos"] == 0
    assert got["session"] is (model == "HERO Session")


# -- capture ------------------------------------------------------------------------------
def test_capture_downloads_jpeg_from_media_port_and_estimates_its_time(legacy):
    emu = legacy("HERO Session", start_asleep=False, photo_size=(480, 360), shutter_latency_s=0.1)
    cam = _cam(emu, shutter_latency_ms=100, shutter_uncertainty_ms=5, shutter_latency_calibrated=True)
    with cam:
        assert (emu.state.mode, emu.state.sub_mode) == (1, 0)  # single photo is 0 on a Session
        s1 = cam.capture()
        s2 = cam.capture()
    assert [s1.filename, s2.filename] == ["100GOPRO/GOPR0001.JPG", "100GOPRO/GOPR0002.JPG"]
    assert s1.data == emu.state.media[0].data and (s1.width, s1.height) == (480, 360)
    assert cv2.imdecode(np.frombuffer(s2.data, np.uint8), cv2.IMREAD_COLOR).shape == (360, 480, 3)
    for s, true_ns in zip((s1, s2), emu.exposures, strict=True):
        assert s.trigger_ns <= s.ack_ns <= s.host_ns
        assert abs(s.capture_ns - true_ns) <= max(3 * s.capture_uncertainty_ns, 10_000_000)
    assert ("media", "/videos/DCIM/100GOPRO/GOPR0001.JPG") in emu.hits
    assert ("media", "/gp/gpMediaList") in emu.hits


def test_video_start_stop_gives_an_mp4_clip(legacy, tmp_path):
    emu = legacy("HERO7 Black", shutter_latency_s=0.05)
    with _cam(emu, shutter_latency_ms=50, shutter_uncertainty_ms=5) as cam:
        cam.start_video()
        assert emu.state.recording and emu.state.mode == 0
        with pytest.raises(DeviceError, match="already recording"):
            cam.start_video()
        time.sleep(0.3)
        clip = cam.stop_video()
        assert cam.stop_video() is None
        assert emu.state.mode == 1  # back in photo mode for the stills
    assert clip.name.endswith(".MP4") and clip.media_type == "video/mp4" and clip.data[4:8] == b"ftyp"
    assert abs(clip.start_ns - emu.exposures[0]) < 60_000_000
    assert 0.25 < clip.duration_s < 2.0
    (tmp_path / clip.name).write_bytes(clip.data)
    ok, frame = cv2.VideoCapture(str(tmp_path / clip.name)).read()
    assert ok and frame.shape[:2] == (120, 160)


# -- busy -----------------------------------------------------------------------------------
def test_waits_while_busy_before_firing(legacy):
    emu = legacy()
    with _cam(emu) as cam:
        emu.state.busy_until = time.monotonic() + 0.3
        t0 = host_now_ns()
        cam.capture()
    shutter_at = next(t for p, _a, t in emu.requests if p.endswith("/command/shutter"))
    assert (shutter_at - t0) / 1e9 >= 0.29
    assert sum(p.endswith("/status") and t0 <= t < shutter_at for p, _a, t in emu.requests) >= 3


def test_camera_rejects_commands_while_busy_and_files_appear_after_encoding(legacy):
    emu = legacy(photo_encode_s=1.0)
    url = emu.url + "/gp/gpControl"
    assert requests.get(f"{url}/command/mode?p=1", timeout=2).status_code == 200
    assert _wait(lambda: not emu.busy(time.monotonic()))
    assert requests.get(f"{url}/command/shutter?p=1", timeout=2).status_code == 200
    st = requests.get(f"{url}/status", timeout=2).json()["status"]
    assert st["8"] == 1 and st["10"] == 1
    assert requests.get(f"{url}/command/mode?p=0", timeout=2).status_code == 503
    assert requests.get(f"{emu.media_url}/gp/gpMediaList", timeout=2).status_code == 503
    assert _wait(lambda: requests.get(f"{url}/status", timeout=2).json()["status"]["8"] == 0)
    media = requests.get(f"{emu.media_url}/gp/gpMediaList", timeout=2).json()["media"]
    assert [f["n"] for f in media[0]["fs"]] == ["GOPR0001.JPG"]


def test_busy_forever_is_a_clear_error(legacy):
    emu = legacy()
    with _cam(emu, ready_timeout_s=0.3) as cam:
        emu.state.busy_until = time.monotonic() + 60
        with pytest.raises(DeviceError, match=r"GoPro HERO5 Black 'hand' stayed busy.*status 8 = 1"):
            cam.capture()


# -- sleep, wake-up, keep-alive ----------------------------------------------------------------
def test_session_answers_only_after_wake_on_lan(legacy):
    emu = legacy("HERO Session")
    assert emu.state.asleep
    with pytest.raises(requests.ConnectionError):
        requests.get(f"{emu.url}/gp/gpControl/status", timeout=1)
    with _cam(emu, mac="D6:D9:19:FC:23:DD") as cam:
        assert emu.state.wake_packets >= 1 and emu.state.wakes == 1
        assert cam.info()["model"] == "HERO Session" and cam.is_session
        assert cam.stats().extra["wakeups"] == 1
        cam.capture()
    # a HERO Session has no Open GoPro API at all
    assert requests.get(f"{emu.url}/gopro/version", timeout=1).status_code == 404
    assert requests.get(f"{emu.url}/gopro/camera/control/wired_usb?p=1", timeout=1).status_code == 404


def test_session_asleep_without_mac_says_how_to_wake_it(legacy):
    emu = legacy("HERO Session")
    with pytest.raises(DeviceError) as err:
        _cam(emu).connect()
    msg = str(err.value)
    assert "GoPro 'hand': no answer from http://127.0.0.1" in msg
    assert "App mode" in msg and "Wake-on-LAN" in msg and "MAC" in msg
    assert "update" not in msg.lower()  # a HERO Session never gets newer firmware
    assert emu.state.wake_packets == 0


def test_wrong_mac_does_not_wake_it(legacy):
    emu = legacy("HERO Session")
    with pytest.raises(DeviceError, match=r"did not wake up within 0.4 s.*MAC 001122334455.*ap_mac"):
        _cam(emu, mac="00:11:22:33:44:55", wake_timeout_s=0.4).connect()
    assert emu.state.bad_wake_packets >= 1 and emu.state.asleep


def test_idle_camera_falls_asleep_and_the_driver_wakes_it(legacy):
    emu = legacy("HERO6 Black", auto_off_s=0.3)
    with _cam(emu) as cam:  # MAC learned from /gp/gpControl/info
        assert _wait(lambda: emu.asleep)
        with pytest.raises(requests.ConnectionError):
            requests.get(f"{emu.url}/gp/gpControl/status", timeout=1)
        still = cam.capture()
        assert still.filename.endswith(".JPG")
        assert emu.state.wakes >= 1 and cam.stats().extra["wakeups"] >= 1


def test_keep_alive_keeps_it_awake(legacy):
    emu = legacy("HERO5 Black", auto_off_s=0.6)
    with _cam(emu, keep_alive_s=0.1) as cam:
        time.sleep(1.5)
        assert emu.state.sleeps == 0 and not emu.asleep
        assert emu.state.keep_alives >= 3  # _GPHD_ datagrams on the stream port
        assert cam.stats().extra["keep_alive_ok"] >= 3
    assert _wait(lambda: emu.asleep)  # no keep-alive once closed: Auto Off


def test_sleep_command_then_wake(legacy):
    emu = legacy("HERO8 Black")
    with _cam(emu) as cam:
        cam._json("gp/gpControl/command/system/sleep")
        assert _wait(lambda: emu.asleep)
        assert cam.battery_percent() == 87  # the status request woke it
        assert emu.state.wakes == 1


# -- errors -----------------------------------------------------------------------------------
def test_no_camera_at_the_address():
    cam = GoProLegacyCamera(GoProConfig(type="gopro-legacy", host="127.0.0.1", port=_free_port(),
                                        timeout_s=0.5), wake_ports=(_free_port(),))
    with pytest.raises(DeviceError, match=r"GoPro 'hand': no answer from http://127.0.0.1:\d+/gp/gpControl .*Wi-Fi"):
        cam.connect()
    assert not cam.is_connected


@pytest.mark.parametrize("card,match", [("missing", "has no SD card"), ("full", "SD card is full")])
def test_sd_card_missing_or_full(legacy, card, match):
    emu = legacy(sd_card=card)
    with _cam(emu) as cam:
        assert cam.probe()["sd_card"] == card
        with pytest.raises(DeviceError, match=match):
            cam.capture()
        with pytest.raises(DeviceError, match=match):
            cam.start_video()
    assert emu.exposures == []


def test_open_gopro_camera_is_told_to_use_the_other_type(gopro_emulator):
    emu = gopro_emulator()
    cam = GoProLegacyCamera(GoProConfig(type="gopro-legacy", host="127.0.0.1", port=emu.port, timeout_s=1))
    with pytest.raises(DeviceError, match=r'Open GoPro.*type = "gopro"'):
        cam.connect()


def test_http_errors_name_camera_and_remedy(legacy):
    emu = legacy("HERO Session", start_asleep=False)
    with _cam(emu) as cam:
        emu.fail_next["/gp/gpControl/command/shutter"] = (500, {})
        with pytest.raises(DeviceError, match=r"GoPro HERO Session 'hand': GET .*shutter\?p=1 answered HTTP 500.*power it off"):
            cam.capture()
        with pytest.raises(DeviceError, match="HTTP 404") as err:
            cam.download("100GOPRO/GOPR9999.JPG")
        assert "never gets newer firmware" in str(err.value) and "update" not in str(err.value).lower()


def test_emulator_command_line_serves_a_camera():
    import re
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[3]
    proc = subprocess.Popen([sys.executable, "-m", "acquisition.emulators.gopro_legacy_http",
                             "--model", "HERO5 Black", "--port", "0"], stdout=subprocess.PIPE, text=True, cwd=root)
    try:
        line = proc.stdout.readline()
        port = int(re.search(r"127\.0\.0\.1:(\d+)", line).group(1))
        info = requests.get(f"http://127.0.0.1:{port}/gp/gpControl/info", timeout=5).json()["info"]
        assert info["model_name"] == "HERO5 Black"
        assert requests.get(f"http://127.0.0.1:{port}/gopro/version", timeout=5).status_code == 404
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_clock_fields_that_look_like_characters_are_sent_as_written(legacy):
    """45 s is %2d ("-") and 48 s is %30 ("0"): the URL must keep the escapes."""
    emu = legacy()
    with _cam(emu, set_clock=False) as cam:
        for when in (dt.datetime(2026, 12, 16, 6, 45, 45), dt.datetime(2030, 1, 9, 23, 48, 57)):
            cam.set_clock(when)
            assert abs((emu.clock() - when).total_seconds()) < 2
    assert emu.state.clock_sets == 2

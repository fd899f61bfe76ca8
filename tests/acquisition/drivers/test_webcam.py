"""The webcam driver through the real cv2.VideoCapture path, on MJPEG files and image sequences.

A V4L2 loopback device (v4l2loopback) is not available in this container, so the live-camera
path is covered by the missing-device errors here and the opt-in test at the end.
"""

from __future__ import annotations

import os
import time

import cv2
import numpy as np
import pytest

from acquisition.devices.base import DeviceError
from acquisition.drivers.jpeg import (
    ensure_huffman_tables,
    has_huffman_tables,
    iter_segments,
    jpeg_size,
)
from acquisition.drivers.webcam import (
    WebcamCamera,
    WebcamConfig,
    dropped_between,
    list_webcams,
    parse_v4l2ctl_formats,
)


def _drain(cam, timeout=3.0):
    frames = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        f = cam.read(timeout=0.2)
        if f is not None:
            frames.append(f)
        elif cam.eof and cam.read(timeout=0) is None:
            break
    return frames


# -- pure JPEG helpers ------------------------------------------------------------------
def test_jpeg_size_reads_sof_without_decoding():
    ok, buf = cv2.imencode(".jpg", np.zeros((1200, 1600, 3), np.uint8))
    assert jpeg_size(buf.tobytes()) == (1600, 1200)
    with pytest.raises(ValueError, match="not a JPEG"):
        jpeg_size(b"\x89PNG....")


def test_missing_huffman_tables_are_restored_bit_exact(media):
    img = media.frame_image(7, (160, 120))
    ok, buf = cv2.imencode(".jpg", img)
    full = buf.tobytes()
    # a UVC-style frame: same bytes with the DHT segments cut out
    segs = list(iter_segments(full))
    stripped = full[:2] + b"".join(full[s:e] for m, s, e in segs if m != 0xC4) + full[segs[-1][2]:]
    assert has_huffman_tables(full) and not has_huffman_tables(stripped)
    fixed = ensure_huffman_tables(stripped)
    assert has_huffman_tables(fixed)
    a = cv2.imdecode(np.frombuffer(full, np.uint8), cv2.IMREAD_COLOR)
    b = cv2.imdecode(np.frombuffer(fixed, np.uint8), cv2.IMREAD_COLOR)
    assert np.array_equal(a, b)
    assert ensure_huffman_tables(full) is full  # complete frames are left alone


def test_dropped_between_counts_missing_periods():
    p = 33_333_333
    assert dropped_between(None, 0, p) == 0
    assert dropped_between(0, p, p) == 0
    assert dropped_between(0, p + p // 3, p) == 0  # jitter is not a drop
    assert dropped_between(0, 3 * p, p) == 2
    assert dropped_between(5 * p, p, p) == 0  # a file restarting


# -- files through VideoCapture -----------------------------------------------------------
def test_mjpeg_file_passthrough_keeps_the_files_jpeg_bytes(mjpeg_avi, media):
    path = mjpeg_avi(n=12)
    cam = WebcamCamera(WebcamConfig(device=str(path), fps=30, realtime="no"))
    with cam:
        assert cam.passthrough
        frames = _drain(cam)
        info = cam.info()
    assert [f.seq for f in frames] == list(range(12))
    assert [media.grey_index(f.data) for f in frames] == list(range(12))
    assert all((f.width, f.height) == (320, 240) for f in frames)
    # the bytes are OpenCV/FFmpeg's MJPEG packets (their encoder's comment), not re-encoded by us
    assert all(b"Lavc" in f.data[:64] for f in frames)
    # driver timestamps: 0, 33.3 ms, ... ; host receipt always set and increasing
    assert [round(f.device_ns / 1e6) for f in frames[:4]] == [0, 33, 67, 100]
    assert all(b.host_ns >= a.host_ns for a, b in zip(frames, frames[1:], strict=False))
    assert info["jpeg_path"].startswith("passthrough")
    assert cam.stats().extra.get("dropped_frames", 0) == 0
    assert not cam.is_connected  # file ended, reader stopped


def test_decode_encode_fallback_gives_jpeg_frames(mjpeg_avi, media):
    path = mjpeg_avi(n=5)
    cam = WebcamCamera(WebcamConfig(device=str(path), passthrough=False, realtime="no"))
    with cam:
        assert not cam.passthrough
        frames = _drain(cam)
        assert "decoded" in cam.info()["jpeg_path"]
    assert [media.grey_index(f.data) for f in frames] == list(range(5))
    assert all(b"Lavc" not in f.data[:64] and f.data[:2] == b"\xff\xd8" for f in frames)


def test_image_sequence_through_the_same_path(image_sequence, media):
    pattern = image_sequence(n=6)
    cam = WebcamCamera(WebcamConfig(device=pattern, realtime="no"))
    with cam:
        frames = _drain(cam)
        assert cam.passthrough
    assert [media.grey_index(f.data) for f in frames] == list(range(6))
    assert (frames[0].width, frames[0].height) == (160, 120)


def test_bounded_queue_drops_oldest_and_latest_is_newest(mjpeg_avi):
    path = mjpeg_avi(n=20)
    cam = WebcamCamera(WebcamConfig(device=str(path), queue_size=3, realtime="no"))
    with cam:
        deadline = time.monotonic() + 3
        while not cam.eof and time.monotonic() < deadline:
            time.sleep(0.01)
        latest = cam.latest()
        queued = [cam.read(timeout=0) for _ in range(4)]
    assert latest.seq == 19
    assert [f.seq for f in queued[:3]] == [17, 18, 19] and queued[3] is None
    assert cam.stats().dropped_queue_full == 17
    assert cam.stats().received == 20


def test_realtime_reader_serves_fresh_frames(mjpeg_avi):
    path = mjpeg_avi(n=25, fps=60)
    cam = WebcamCamera(WebcamConfig(device=str(path), fps=60, realtime="yes"))
    with cam:
        first = cam.latest()
        newer = cam.wait_newer(first.seq, timeout=2)
        assert newer is not None and newer.seq > first.seq
        assert cam.is_connected


def test_large_frames_sizes_from_header(mjpeg_avi):
    path = mjpeg_avi(n=3, size=(1600, 1200))
    with WebcamCamera(WebcamConfig(device=str(path), realtime="no")) as cam:
        frames = _drain(cam)
    assert [(f.width, f.height) for f in frames] == [(1600, 1200)] * 3


# -- errors and discovery -----------------------------------------------------------------
def test_missing_camera_index_is_a_clear_error():
    index = next(i for i in range(40, 64) if not os.path.exists(f"/dev/video{i}"))
    with pytest.raises(DeviceError) as e:
        WebcamCamera(WebcamConfig(name="eye", device=str(index))).connect()
    msg = str(e.value)
    assert "'eye'" in msg and f"video{index}" in msg and "graspkit devices" in msg


def test_missing_device_path_and_file_are_clear_errors(tmp_path):
    with pytest.raises(DeviceError, match=r"/dev/video63 does not exist.*devices.toml"):
        WebcamCamera(WebcamConfig(device="/dev/video63")).connect()
    with pytest.raises(DeviceError, match="does not exist"):
        WebcamCamera(WebcamConfig(device=str(tmp_path / "nope.avi"))).connect()
    bad = tmp_path / "bad.avi"
    bad.write_bytes(b"not a video at all" * 100)
    with pytest.raises(DeviceError, match="could not open|gave no frame"):
        WebcamCamera(WebcamConfig(device=str(bad))).connect()


def test_list_webcams_reads_sysfs(tmp_path):
    for idx, name, sub in ((0, "HD USB Camera", "0"), (1, "HD USB Camera", "1"), (10, "Loopback", "0")):
        d = tmp_path / f"video{idx}"
        d.mkdir()
        (d / "name").write_text(name + "\n")
        (d / "index").write_text(sub + "\n")
    cams = list_webcams(tmp_path)
    assert [(c.index, c.name, c.capture_node) for c in cams] == [
        (0, "HD USB Camera", True), (1, "HD USB Camera", False), (10, "Loopback", True)]
    assert list_webcams(tmp_path / "absent") == []


V4L2CTL = """ioctl: VIDIOC_ENUM_FMT
	Type: Video Capture

	[0]: 'MJPG' (Motion-JPEG, compressed)
		Size: Discrete 1600x1200
			Interval: Discrete 0.033s (30.000 fps)
			Interval: Discrete 0.067s (15.000 fps)
		Size: Discrete 640x480
			Interval: Discrete 0.033s (30.000 fps)
	[1]: 'YUYV' (YUYV 4:2:2)
		Size: Discrete 640x480
			Interval: Discrete 0.033s (30.000 fps)
"""


def test_realtime_setting_is_checked():
    with pytest.raises(ValueError, match="realtime must be"):
        WebcamCamera(WebcamConfig(realtime="sometimes"))


def test_parse_v4l2ctl_modes():
    assert parse_v4l2ctl_formats(V4L2CTL) == [
        "MJPG 1600x1200@30", "MJPG 1600x1200@15", "MJPG 640x480@30", "YUYV 640x480@30"]


@pytest.mark.skipif(not os.environ.get("GRASPKIT_V4L2_LOOPBACK"),
                    reason="needs a v4l2loopback device fed with MJPEG (set GRASPKIT_V4L2_LOOPBACK=/dev/videoN)")
def test_v4l2_loopback_live_device():  # pragma: no cover - not available in CI containers
    dev = os.environ["GRASPKIT_V4L2_LOOPBACK"]
    with WebcamCamera(WebcamConfig(device=dev, width=640, height=480)) as cam:
        f = cam.wait_newer(None, timeout=3)
        assert f is not None and f.data[:2] == b"\xff\xd8"

"""Webcam path: frames/s and CPU per frame through the driver's reader thread.

    python bench/webcam.py [--frames 150] [--size 1600x1200] [--quick]

An MJPEG AVI at the eye camera's 1600x1200 is written to a temporary folder (OpenCV's
encoder), then read back through ``WebcamCamera`` (the same cv2.VideoCapture path as a live
camera, unpaced) in two modes: *passthrough* (the file's JPEG packets handed on undecoded, as
V4L2 MJPEG buffers are with CONVERT_RGB off) and *decode+encode* (decode to BGR, re-encode
once: what a driver must do when the backend cannot give the buffers). A third row reads the
file with a plain ``cap.read()`` loop (decode only, no thread, no JPEG out) for reference.
CPU is the process CPU time (all threads) per frame. Goal: passthrough at least 5x cheaper in
CPU per frame than decode+encode, and far above the camera's 30 fps.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from acquisition.drivers.webcam import WebcamCamera, WebcamConfig  # noqa: E402


def make_file(path: Path, n: int, size: tuple[int, int]) -> None:
    w, h = size
    rng = np.random.default_rng(0)
    base = cv2.GaussianBlur(rng.integers(0, 255, (h, w, 3), dtype=np.uint8), (0, 0), 3)
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, size)
    for i in range(n):
        frame = np.roll(base, 8 * i, axis=1)
        cv2.putText(frame, f"frame {i}", (50, 100), cv2.FONT_HERSHEY_SIMPLEX, 2, (255, 255, 255), 3)
        vw.write(frame)
    vw.release()


def run_driver(path: Path, passthrough: bool) -> tuple[int, float, float, int]:
    """Frames, wall seconds (open to last frame), CPU seconds, mean bytes per frame."""
    cam = WebcamCamera(WebcamConfig(device=str(path), passthrough=passthrough, realtime=False,
                                    queue_size=100000))
    c0, t0 = time.process_time(), time.perf_counter()
    n = nbytes = 0
    t_last, c_last = t0, c0
    with cam:
        while True:
            f = cam.read(timeout=0.05)
            if f is None:
                if cam.eof or not cam.is_connected:
                    break
                continue
            n += 1
            nbytes += len(f.data)
            t_last, c_last = time.perf_counter(), time.process_time()
    return n, t_last - t0, c_last - c0, nbytes // max(n, 1)


def run_plain(path: Path) -> tuple[int, float, float, int]:
    cap = cv2.VideoCapture(str(path))
    c0, t0 = time.process_time(), time.perf_counter()
    n = 0
    while True:
        ok, _img = cap.read()
        if not ok:
            break
        n += 1
    return n, time.perf_counter() - t0, time.process_time() - c0, 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--size", default="1600x1200")
    ap.add_argument("--quick", action="store_true", help="40 frames")
    args = ap.parse_args()
    n = 40 if args.quick else args.frames
    size = tuple(int(v) for v in args.size.lower().split("x"))
    print(f"cv2 {cv2.__version__}, {cv2.getNumberOfCPUs()} CPUs, OpenCV threads {cv2.getNumThreads()}")
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "eye.avi"
        t = time.perf_counter()
        make_file(path, n, size)
        print(f"wrote {n} frames {size[0]}x{size[1]} MJPEG ({path.stat().st_size / 1e6:.1f} MB) "
              f"in {time.perf_counter() - t:.1f} s")
        rows = [("passthrough (driver)", *run_driver(path, True)),
                ("decode+encode (driver)", *run_driver(path, False)),
                ("cap.read() decode only", *run_plain(path))]
    base_cpu = rows[1][3] / rows[1][1]
    print()
    print(f"{'path':24} {'frames':>6} {'fps':>8} {'CPU ms/frame':>13} {'CPU vs dec+enc':>15} {'kB/frame':>9}")
    for name, frames, wall, cpu, size_b in rows:
        per = cpu / frames
        print(f"{name:24} {frames:6d} {frames / wall:8.1f} {per * 1e3:13.2f} {per / base_cpu:14.3f}x "
              f"{size_b / 1024 if size_b else float('nan'):9.0f}")
    ratio = base_cpu / (rows[0][3] / rows[0][1])
    print(f"\npassthrough uses {ratio:.1f}x less CPU per frame than decode+encode "
          f"(goal >= 5x): {'OK' if ratio >= 5 else 'BELOW GOAL'}")


if __name__ == "__main__":
    main()

"""Frame-to-probability latency of the live loop, per backbone and runtime, against the camera.

    python bench/predict_latency.py [--backbones mobilenet_v3_small,resnet18,tiny] [--image-size 224]
                                    [--frame-size 640x480] [--frames 200] [--quick] [--json out.json]
                                    [--crop box]

What is timed is what ``graspkit predict MODEL --live`` does per frame: decode a camera JPEG
(640x480 unless ``--frame-size``), preprocess it as the trainer does, run the model, softmax
(:func:`dataset.trainer.predictor.frame_input` + the model); with ``--crop box`` (a model trained
with ``--crop box``, the demo's) also find the object with the segmenter and cut its square, on
frames of an object on a black curtain (what the segmenter expects). Per backbone (random weights:
the time does not depend on them) three runtimes: torch eager, ONNX Runtime on the exported
file (the whole GraspNet forward, as ``graspkit export`` writes it) and ONNX Runtime on its
static int8 copy; each on one CPU thread and on all of them. On a machine with CUDA, torch
and (where installed) ONNX Runtime's CUDA provider get rows of their own; none is needed.

The rows are measured interleaved (a few frames of each configuration per round), so a
shared machine's load falls on all of them alike, and compared with the baseline in the
same run: torch eager on one thread for the same backbone (``x base``: its p50 over this
row's). ``fits`` says whether p99 is under the camera's frame interval (``--fps``, 30:
33.3 ms). Goal: mobilenet_v3_small under 15 ms p99 per frame on one core.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from augment.segment import object_box  # noqa: E402
from dataset.object_crop import CROPS, CropSpec  # noqa: E402
from dataset.plackett_luce import top1_probabilities  # noqa: E402
from dataset.taxonomy import DEFAULT_TAXONOMY  # noqa: E402
from dataset.trainer.predictor import frame_input  # noqa: E402

GOAL_BACKBONE, GOAL_MS = "mobilenet_v3_small", 15.0


def camera_frames(n: int, size=(640, 480), seed: int = 0, curtain: bool = False) -> list[bytes]:
    """``n`` distinct JPEGs like a palm camera's: an object on a textured background (or, with
    ``curtain``, on the study's black curtain)."""
    rng = np.random.default_rng(seed)
    w, h = size
    base = cv2.GaussianBlur(rng.integers(0, 255, (h, w, 3), dtype=np.uint8), (0, 0), 2)
    if curtain:
        base = (base // 16).astype(np.uint8)
    out = []
    for i in range(n):
        img = np.roll(base, 7 * i, axis=1).copy()
        cv2.circle(img, (w // 2 + 3 * (i % 20), h // 2), 90, (40, 60, 200), -1)
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 85])
        out.append(buf.tobytes())
    return out


@dataclass
class Config:
    backbone: str
    runtime: str  # torch | onnx | onnx-int8 | torch-cuda | onnx-cuda
    threads: int
    run: object  # x (1, 3, S, S) -> log-worths
    lat_ms: list[float] = field(default_factory=list)
    model_ms: list[float] = field(default_factory=list)
    cpu_ms: list[float] = field(default_factory=list)  # process CPU (all threads) per frame

    @property
    def label(self) -> str:
        return f"{self.backbone:<19} {self.runtime:<10} {self.threads:>2}"


def set_threads(n: int) -> None:
    import torch

    torch.set_num_threads(n)
    cv2.setNumThreads(n)


def build(backbone: str, size: int, tmp: Path, all_threads: int, calib: np.ndarray) -> list[Config]:
    import torch

    from dataset.trainer.export import export_metadata, quantize_onnx, write_onnx
    from dataset.trainer.exported import ExportedModel
    from dataset.trainer.models import build_model

    model = build_model(backbone, DEFAULT_TAXONOMY.n, weights="none", image_size=size).eval()
    model.set_temperature(0.8)
    ckpt = {"model_spec": {"backbone": backbone, "head": "logworth", "n": DEFAULT_TAXONOMY.n},
            "taxonomy": DEFAULT_TAXONOMY.to_dict(), "config": {"image_size": size}, "temperature": 0.8}
    meta = export_metadata(ckpt, run="bench", checkpoint="best", fmt="onnx")
    f32 = write_onnx(model, meta, tmp / f"{backbone}.onnx")
    i8 = quantize_onnx(f32, tmp / f"{backbone}.int8.onnx", "static", calib)

    def torch_run(device: str):
        m = model.to(device)

        def run(x):
            with torch.no_grad():
                return m(torch.from_numpy(x).to(device)).float().cpu().numpy()
        return run

    out = []
    for threads in sorted({1, all_threads}):
        out.append(Config(backbone, "torch", threads, torch_run("cpu")))
        out.append(Config(backbone, "onnx", threads, ExportedModel(f32, threads=threads).log_worths))
        out.append(Config(backbone, "onnx-int8", threads, ExportedModel(i8, threads=threads).log_worths))
    if torch.cuda.is_available():
        out.append(Config(backbone, "torch-cuda", all_threads, torch_run("cuda")))
        import onnxruntime as ort

        if "CUDAExecutionProvider" in ort.get_available_providers():
            out.append(Config(backbone, "onnx-cuda", all_threads, ExportedModel(f32, device="cuda").log_worths))
    return out


def measure(cfg: Config, frames: list[bytes], size: int, k: int, start: int, crop: CropSpec | None = None) -> None:
    set_threads(cfg.threads)
    for j in range(k):
        jpeg = frames[(start + j) % len(frames)]
        c0, t0 = time.process_time(), time.perf_counter()
        x = frame_input(jpeg, size, crop=crop, find_box=object_box)
        t1 = time.perf_counter()
        top1_probabilities(cfg.run(x))
        t2, c2 = time.perf_counter(), time.process_time()
        cfg.lat_ms.append((t2 - t0) * 1e3)
        cfg.model_ms.append((t2 - t1) * 1e3)
        cfg.cpu_ms.append((c2 - c0) * 1e3)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backbones", default="mobilenet_v3_small,resnet18,tiny")
    ap.add_argument("--image-size", type=int, default=224, help="the model's input (the trainer's default 224)")
    ap.add_argument("--frames", type=int, default=200, help="timed frames per configuration")
    ap.add_argument("--rounds", type=int, default=10, help="interleaved rounds (frames are split over them)")
    ap.add_argument("--frame-size", default="640x480", help="the camera's JPEG frames, WxH")
    ap.add_argument("--fps", type=float, default=30.0, help="the camera's rate: its frame interval is the budget")
    ap.add_argument("--quick", action="store_true", help="mobilenet_v3_small and tiny, 60 frames")
    ap.add_argument("--json", help="also write the rows here")
    ap.add_argument("--crop", default="none", choices=CROPS,
                    help="box: find the object (the segmenter) and cut its square first, as for a --crop box model")
    a = ap.parse_args(argv)
    backbones = ["mobilenet_v3_small", "tiny"] if a.quick else [b.strip() for b in a.backbones.split(",") if b.strip()]
    n_frames = 60 if a.quick else a.frames
    all_threads = os.cpu_count() or 1
    size = a.image_size
    w, h = (int(v) for v in a.frame_size.lower().split("x"))
    crop = CropSpec(a.crop)
    frames = camera_frames(30, (w, h), curtain=crop.active)
    calib = np.concatenate([frame_input(f, size, crop=crop, find_box=object_box) for f in frames[:16]])
    configs: list[Config] = []
    with tempfile.TemporaryDirectory() as tmp:
        for b in backbones:
            t = time.perf_counter()
            configs += build(b, size, Path(tmp), all_threads, calib)
            print(f"exported {b} (float + int8) in {time.perf_counter() - t:.0f} s", file=sys.stderr)
        for c in configs:  # warm-up: first calls allocate, pick kernels
            measure(c, frames, size, 5, 0, crop)
            c.lat_ms.clear()
            c.model_ms.clear()
            c.cpu_ms.clear()
        per_round = max(1, n_frames // a.rounds)
        for r in range(a.rounds):
            for c in configs:
                measure(c, frames, size, per_round, r * per_round, crop)
    interval = 1000.0 / a.fps
    base = {c.backbone: float(np.percentile(c.lat_ms, 50)) for c in configs if c.runtime == "torch" and c.threads == 1}
    rows = []
    for c in configs:
        p50, p99 = float(np.percentile(c.lat_ms, 50)), float(np.percentile(c.lat_ms, 99))
        rows.append({"backbone": c.backbone, "runtime": c.runtime, "threads": c.threads, "p50_ms": p50,
                     "p99_ms": p99, "model_p50_ms": float(np.percentile(c.model_ms, 50)),
                     "cpu_ms": float(np.mean(c.cpu_ms)), "frames_per_s": 1000.0 / float(np.mean(c.lat_ms)), "x_base": base[c.backbone] / p50,
                     "fits": p99 < interval, "frames": len(c.lat_ms)})
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"frame -> probabilities, {size} px input, {w}x{h} JPEG frames"
          f"{', the object found and cut to its box' if crop.active else ''}, {rows[0]['frames']} frames per row, "
          f"{all_threads} CPU threads, load average {load:.1f}; camera {a.fps:g} fps = {interval:.1f} ms")
    print(f"{'backbone':<19} {'runtime':<10} {'thr':>3} {'p50 ms':>8} {'p99 ms':>8} {'model p50':>9} "
          f"{'CPU ms':>7} {'frames/s':>8} {'x base':>7} {'fits':>5}")
    for r in rows:
        print(f"{r['backbone']:<19} {r['runtime']:<10} {r['threads']:>3} {r['p50_ms']:>8.2f} {r['p99_ms']:>8.2f} "
              f"{r['model_p50_ms']:>9.2f} {r['cpu_ms']:>7.2f} {r['frames_per_s']:>8.1f} {r['x_base']:>7.2f} "
              f"{'yes' if r['fits'] else 'NO':>5}")
    print("p50/p99: wall time JPEG -> probabilities; model: the model alone; CPU: process CPU per frame (all "
          "threads; on a core of its own the latency approaches it); x base: torch eager on 1 thread (same "
          "backbone) p50 / this row's p50; fits: p99 under the frame interval")
    goal = [r for r in rows if r["backbone"] == GOAL_BACKBONE and r["threads"] == 1]
    if goal:
        met = [f"{r['runtime']} ({r['p99_ms']:.1f} ms)" for r in goal if r["p99_ms"] < GOAL_MS]
        missed = [f"{r['runtime']} ({r['p99_ms']:.1f} ms)" for r in goal if r["p99_ms"] >= GOAL_MS]
        print(f"goal: {GOAL_BACKBONE} under {GOAL_MS:g} ms p99 per frame on one core: "
              + (f"met by {', '.join(met)}" if met else "NOT met") + (f"; not by {', '.join(missed)}" if missed else ""))
    if a.json:
        Path(a.json).write_text(json.dumps({"image_size": size, "load": load, "rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

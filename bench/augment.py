"""Benchmark: the paper's augmentation at 224x224 from 1600x1200 photos.

Prints images/s per core for graspkit's pipeline and for an albumentations pipeline
doing the same steps (fit the object into the frame, random rotation/flip/position,
object blur, Gaussian-noise background with random mean and sd, soft-edged composite)
in the same run, their ratio (goal >= 1.0), the background-noise generators alone, and
the speed-up from 1 to 2 worker processes (goal >= 1.7x).

    .venv/bin/python bench/augment.py            # ~1 minute
    .venv/bin/python bench/augment.py --quick    # ~20 s

Both pipelines start from the same segmented photos; segmentation is timed in
bench/segment.py. OpenCV runs single-threaded so "per core" means one core.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

cv2.setNumThreads(1)
os.environ.setdefault("OMP_NUM_THREADS", "1")

from acquisition.sim.world import make_world, render_view  # noqa: E402
from augment.pipeline import AugmentConfig, AugmentItem, augment_batch  # noqa: E402
from augment.segment import segment  # noqa: E402
from augment.transforms import GaussianNoiseBackground, bbox_from_mask, prepare_source  # noqa: E402

CFG = AugmentConfig(rotation_deg=15, flip=True, scale_range=(0.8, 1.2))  # every step on


def sources(n: int) -> list[tuple[str, np.ndarray, np.ndarray]]:
    out = []
    world = make_world(max(n, 1), seed=0)
    for i in range(n):
        obj = world[i % len(world)]
        ori = obj.orientations[i % len(obj.orientations)]
        img, _ = render_view(obj, ori, "hand", seed=i)
        out.append((f"{obj.object_id}--{ori}", img, segment(img).mask))
    return out


# ---------------------------------------------------------------- albumentations pipeline


def albu_pipeline(cfg: AugmentConfig):
    import albumentations as A

    w, h = cfg.wh
    geom = A.Compose(
        [
            A.Rotate(limit=cfg.rotation_deg, border_mode=cv2.BORDER_CONSTANT, fill=0,
                     fill_mask=0, crop_border=False, p=1.0),
            A.HorizontalFlip(p=0.5),
        ]
    )
    blur = A.GaussianBlur(blur_limit=(3, cfg.blur_max_kernel), sigma_limit=(0.8, 2.0),
                           p=cfg.blur_prob)
    noise = A.GaussNoise(std_range=(cfg.noise_std_range[0] / 255, cfg.noise_std_range[1] / 255),
                         mean_range=(0.0, 0.0), per_channel=True, p=1.0)

    def run(img, mask8, rng, photo_hw, scale0) -> np.ndarray:
        """``img``: the object's crop, already shrunk by ``scale0`` from the photo."""
        # 1. scale as in the photo (shorter side -> output side) times a random factor
        s = rng.uniform(*cfg.scale_range) * max(w / photo_hw[1], h / photo_hw[0])
        target = max(int(round(s * max(img.shape[:2]) / scale0)), 8)
        sized = A.LongestMaxSize(max_size=target, interpolation=cv2.INTER_AREA, p=1.0)(
            image=img, mask=mask8)
        # 2. rotate / flip, then trim to the object and pad to the frame at a random spot
        g = geom(image=sized["image"], mask=sized["mask"])
        bb = bbox_from_mask(g["mask"] > 127)
        x0, y0, x1, y1 = bb
        oi, om = g["image"][y0:y1, x0:x1], g["mask"][y0:y1, x0:x1]
        if oi.shape[0] > h - 4 or oi.shape[1] > w - 4:
            s = min((h - 4) / oi.shape[0], (w - 4) / oi.shape[1])
            size = (max(int(oi.shape[1] * s), 1), max(int(oi.shape[0] * s), 1))
            oi, om = cv2.resize(oi, size), cv2.resize(om, size)
        placed = A.PadIfNeeded(min_height=h, min_width=w, position="random",
                               border_mode=cv2.BORDER_CONSTANT, fill=0, fill_mask=0, p=1.0)(
            image=oi, mask=om)
        obj_img, m = placed["image"], placed["mask"]
        # 3. blur the object, 4. noise background, 5. soft-edged composite
        obj_img = blur(image=obj_img)["image"]
        mean = rng.uniform(*cfg.noise_mean_range)
        bg = noise(image=np.full((h, w, 3), mean, np.uint8))["image"]
        a = cv2.GaussianBlur(m, (0, 0), cfg.soft_edge_px).astype(np.float32)[..., None] / 255
        return (obj_img * a + bg * (1 - a)).astype(np.uint8)

    return run


def run_albu(srcs, copies: int, shared_crop: bool) -> tuple[int, float, float]:
    run = albu_pipeline(CFG)
    rng = np.random.default_rng(0)
    n = 0
    t0, c0 = time.perf_counter(), time.process_time()
    for _, img, mask in srcs:
        if shared_crop:  # crop + pre-shrink once per photo, as graspkit does
            p = prepare_source(img, mask, max(CFG.wh[0] / img.shape[1], CFG.wh[1] / img.shape[0]))
            crop, m8, scale0 = p.image, p.mask, p.base_scale
        for _ in range(copies):
            if not shared_crop:
                x0, y0, x1, y1 = bbox_from_mask(mask)
                crop = img[y0:y1, x0:x1]
                m8 = mask[y0:y1, x0:x1].astype(np.uint8) * 255
                scale0 = 1.0
            run(crop, m8, rng, img.shape[:2], scale0)
            n += 1
    return n, time.perf_counter() - t0, time.process_time() - c0


def run_ours(srcs, copies: int) -> tuple[int, float, float]:
    items = [AugmentItem(i, img, m, copies=copies) for i, img, m in srcs]
    t0, c0 = time.perf_counter(), time.process_time()
    out = augment_batch(items, CFG, seed=0)
    return len(out), time.perf_counter() - t0, time.process_time() - c0


# ---------------------------------------------------------------- noise generators


def noise_rates(n: int = 2000) -> list[tuple[str, float]]:
    import albumentations as A

    w, h = CFG.wh
    rng = np.random.default_rng(0)
    gen = GaussianNoiseBackground(CFG.noise_mean_range, CFG.noise_std_range)
    gen(w, h, rng)
    rows = []
    t0 = time.perf_counter()
    for _ in range(n):
        gen(w, h, rng)
    rows.append(("graspkit noise tile", n / (time.perf_counter() - t0)))
    t0 = time.perf_counter()
    for _ in range(n):
        mean, std = rng.uniform(30, 220), rng.uniform(5, 60)
        np.clip(rng.normal(mean, std, (h, w, 3)), 0, 255).astype(np.uint8)
    rows.append(("numpy rng.normal", n / (time.perf_counter() - t0)))
    noise = A.GaussNoise(std_range=(5 / 255, 60 / 255), mean_range=(0, 0), p=1.0)
    base = np.full((h, w, 3), 128, np.uint8)
    t0 = time.perf_counter()
    for _ in range(n):
        noise(image=base)
    rows.append(("albumentations GaussNoise", n / (time.perf_counter() - t0)))
    return rows


# ---------------------------------------------------------------- worker scaling

_SRCS = None


def _init(n_src: int) -> None:
    global _SRCS
    cv2.setNumThreads(1)
    _SRCS = sources(n_src)


def _work(args: tuple[int, int, int]) -> tuple[int, float]:
    start, stop, copies = args
    c0 = time.process_time()
    items = [AugmentItem(i, img, m, copies=copies) for i, img, m in _SRCS[start:stop]]
    n = len(augment_batch(items, CFG, seed=start))
    return n, time.process_time() - c0


def scaling(n_src: int, copies: int, workers: int, rounds: int) -> tuple[float, float]:
    """(images/s wall, CPU-seconds per image) with ``workers`` processes.

    Sources are rendered in each worker (untimed), as a build's workers read their own
    photos; each job is one photo's copies.
    """
    ctx = mp.get_context("fork" if sys.platform != "win32" else "spawn")
    jobs = [(s, s + 1, copies) for s in range(n_src)] * rounds
    with ctx.Pool(workers, initializer=_init, initargs=(n_src,)) as pool:
        pool.map(_work, [(0, 1, 1)] * workers)  # warm-up: every worker has started
        t0 = time.perf_counter()
        done = pool.map(_work, jobs, chunksize=1)
        wall = time.perf_counter() - t0
    n = sum(d[0] for d in done)
    return n / wall, sum(d[1] for d in done) / n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer photos (~20 s)")
    ap.add_argument("--sources", type=int, default=None)
    args = ap.parse_args()
    n_src = args.sources or (6 if args.quick else 12)
    print(f"rendering and segmenting {n_src} 1600x1200 photos ...", file=sys.stderr)
    srcs = sources(n_src)
    run_ours(srcs[:1], 2)
    run_albu(srcs[:1], 2, True)

    reps = 2 if args.quick else 3
    print(f"\nAugmentation, 224x224 from 1600x1200, {n_src} photos, one process, cv2 threads = 1;")
    print(f"best of {reps} interleaved runs; img/s per CPU-second (per core) and per wall second")
    print(f"{'pipeline':44s} {'copies':>6s} {'images':>7s} {'img/s/core':>10s} {'img/s wall':>10s}")
    pipelines = (
        ("graspkit augment_batch", lambda c: run_ours(srcs, c)),
        ("albumentations, same steps, shared crop", lambda c: run_albu(srcs, c, True)),
        ("albumentations, same steps, crop per copy", lambda c: run_albu(srcs, c, False)),
    )
    results = {}
    for copies in (1, 10):
        best: dict[str, tuple[int, float, float]] = {}
        for _ in range(reps):
            for name, fn in pipelines:
                n, wall, cpu = fn(copies)
                if name not in best or cpu < best[name][2]:
                    best[name] = (n, wall, cpu)
        for name, _ in pipelines:
            n, wall, cpu = best[name]
            results[(name, copies)] = n / cpu
            print(f"{name:44s} {copies:6d} {n:7d} {n / cpu:10.0f} {n / wall:10.0f}")
    print(f"\n{'ratio graspkit / albumentations (per core)':44s} {'copies':>6s} {'ratio':>8s}"
          "  goal >= 1.0")
    for copies in (1, 10):
        for base in ("albumentations, same steps, shared crop",
                     "albumentations, same steps, crop per copy"):
            r = results[("graspkit augment_batch", copies)] / results[(base, copies)]
            print(f"{'  vs ' + base[28:]:44s} {copies:6d} {r:8.2f}")

    print("\nBackground noise alone, 224x224x3")
    for name, rate in noise_rates(800 if args.quick else 2000):
        print(f"{name:44s} {rate:8.0f} img/s")

    # each timed run must last seconds, not ~0.5 s: short runs measure pool start-up and
    # the last straggling job, not throughput (4 rounds read 1.1-1.5x, 12 rounds 1.9x)
    copies, rounds = 10, (4 if args.quick else 12)
    r1, c1 = scaling(n_src, copies, 1, rounds)
    r2, c2 = scaling(n_src, copies, 2, rounds)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"\nWorkers (processes), {n_src} photos x {copies} copies x {rounds} rounds; "
          f"{os.cpu_count()} CPUs, load average {load:.1f}")
    print(f"{'workers':>8s} {'img/s wall':>10s} {'CPU ms/img':>10s}")
    print(f"{1:8d} {r1:10.0f} {1000 * c1:10.2f}")
    print(f"{2:8d} {r2:10.0f} {1000 * c2:10.2f}")
    print(f"speed-up 1 -> 2 workers, wall clock: {r2 / r1:.2f}x (goal >= 1.7x)")
    print(f"CPU time per image, 2 workers / 1 worker: {c2 / c1:.2f} (1.00 = the pool adds no "
          "per-image cost; the wall-clock speed-up needs 2 otherwise idle cores)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

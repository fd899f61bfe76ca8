"""Peak memory of a dataset build: it must stream (sources in, shards out).

Goal (issue 6): peak RSS for 100 and 2,000 source photos the same within 20 %, and under
1.5 GB, with 2 workers. Each size is a fresh ``graspkit dataset build`` process on a folder
+ manifest of 1600x1200 JPEG photos (rendered objects; a pool of distinct renders is
reused under different capture ids so making the inputs stays quick). RSS is sampled
every 20 ms over the whole process tree (main + workers) with psutil; the largest single
process (``ru_maxrss`` of the children) is reported too.

    .venv/bin/python bench/build_memory.py                  # 100 vs 2000 photos, 2 copies
    .venv/bin/python bench/build_memory.py --sources 50,500 --copies 1   # quicker
"""

from __future__ import annotations

import argparse
import csv
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import psutil

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from acquisition.sim.world import make_world, render_view  # noqa: E402
from dataset.ids import CaptureKey  # noqa: E402

POOL = 24  # distinct renders


def make_inputs(root: Path, n: int, pool: list[bytes]) -> tuple[Path, Path]:
    photos = root / f"photos_{n}"
    (photos / "img").mkdir(parents=True)
    rows = []
    rng = np.random.default_rng(0)
    with open(photos / "manifest.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["image", "session_id", "object_id", "orientation", "trial"])
        for i in range(n):
            key = CaptureKey("S1", f"obj_{i % 100:03d}", "h000_v000", i // 100)
            rel = f"img/{key.file_stem}.jpg"
            (photos / rel).write_bytes(pool[i % len(pool)])
            w.writerow([rel, key.session_id, key.object_id, key.orientation, key.trial])
            for lab in range(3):
                rows.append({"image_id": key.image_id("eye"), "capture_id": key.capture_id,
                             "labeller_id": f"L{lab}", "ranking": " ".join(map(str, rng.permutation(5)))})
    rankings = root / f"rankings_{n}.csv"
    pd.DataFrame(rows).to_csv(rankings, index=False)
    return photos, rankings


def measure(cmd: list[str]) -> tuple[float, float, float]:
    """(seconds, peak tree RSS MB, peak single-process RSS MB)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    ps = psutil.Process(proc.pid)
    peak = 0
    while proc.poll() is None:
        try:
            procs = [ps, *ps.children(recursive=True)]
            total = 0
            for p in procs:
                try:
                    total += p.memory_info().rss
                except psutil.Error:
                    pass
            peak = max(peak, total)
        except psutil.Error:
            pass
        time.sleep(0.02)
    secs = time.perf_counter() - t0
    err = proc.stderr.read().decode()
    if proc.returncode != 0:
        raise SystemExit(f"build failed ({proc.returncode}):\n{err[-2000:]}")
    single = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return secs, peak / 1e6, max(single, before) / 1e3


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sources", default="100,2000", help="comma-separated photo counts")
    ap.add_argument("--copies", type=int, default=2)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--shard-rows", type=int, default=1000)
    args = ap.parse_args(argv)
    sizes = [int(x) for x in args.sources.split(",")]

    world = make_world(POOL, seed=11)
    pool = []
    for k, obj in enumerate(world):
        img, _ = render_view(obj, ("h000_v000", "h090_v000")[k % 2], "hand", size=(1600, 1200), seed=k)
        pool.append(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 92])[1].tobytes())

    results = []
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        for n in sizes:
            photos, rankings = make_inputs(d, n, pool)
            cmd = [sys.executable, "-m", "graspkit", "dataset", "build", "--sessions", str(photos),
                   "--rankings", str(rankings), "--out", str(d / f"out_{n}"), "--copies", str(args.copies),
                   "--workers", str(args.workers), "--shard-rows", str(args.shard_rows), "--no-progress"]
            secs, tree, single = measure(cmd)
            results.append((n, secs, tree, single))
    base = results[0][2]
    print(f"dataset build peak memory, {args.workers} workers, {args.copies} copies/photo, 1600x1200 sources")
    print(f"{'photos':>7}{'rows':>8}{'s':>8}{'photos/s':>10}{'tree RSS MB':>13}{'max proc MB':>13}{'vs first':>10}")
    for n, secs, tree, single in results:
        print(f"{n:>7}{n * args.copies:>8}{secs:>8.1f}{n / secs:>10.1f}{tree:>13.0f}{single:>13.0f}{tree / base:>10.2f}")
    worst = max(r[2] for r in results)
    flat = all(abs(r[2] / base - 1) <= 0.2 for r in results)
    print(f"goal: within 20 % of each other -> {'met' if flat else 'NOT met'}; "
          f"under 1500 MB -> {'met' if worst < 1500 else 'NOT met'} (peak {worst:.0f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Shard-writing speed: graspkit's shard writer vs bare ``pyarrow.parquet.write_table``.

Goal (issue 6): MB/s of graspkit's shard writers >= 0.8x bare pyarrow writing the same
table: ``write_table_atomic`` (whole table, the Ray path) and ``AtomicShardWriter`` fed
100-row groups (what a process-pool worker does), each against bare pyarrow with the same
fsync (the build fsyncs a shard before publishing it; bare pyarrow does not by default).
All write a realistic shard (distinct 224x224 JPEGs + labels); the runs rotate order and
the best of N is reported, with median/best to show the noise of a shared machine.
"rows -> table" is the cost of turning a worker's row dicts into the table (information).

    .venv/bin/python bench/shards.py [--rows 1000] [--repeats 11]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import pyarrow.parquet as pq

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dataset.samples import rows_to_table  # noqa: E402
from dataset.shards import AtomicShardWriter, write_table_atomic  # noqa: E402


def make_rows(n: int, seed: int = 0) -> list[dict]:
    rng = np.random.default_rng(seed)
    jpegs = []  # distinct images: JPEGs never repeat in a real shard (no dictionary wins)
    for _ in range(n):
        img = np.clip(rng.normal(rng.uniform(60, 190), rng.uniform(5, 40), (224, 224, 3)), 0, 255).astype(np.uint8)
        cv2.circle(img, (int(rng.integers(60, 160)), 112), 50, (40, 120, 220), -1)
        img = cv2.GaussianBlur(img, (3, 3), 0)
        jpegs.append(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes())
    rows = []
    for i in range(n):
        sid = f"S1--obj_{i % 100:02d}--h000_v000--t000--hand--c{i % 10:03d}"
        rows.append({
            "sample_id": f"{sid}{i}", "source_image_id": sid[:-6], "session_id": "S1",
            "object_id": f"obj_{i % 100:02d}", "orientation": "h000_v000", "split": "train",
            "copy_index": i % 10, "image": {"bytes": jpegs[i], "path": f"{sid}.jpg"},
            "width": 224, "height": 224, "bbox_x_min": 10, "bbox_y_min": 20, "bbox_x_max": 150,
            "bbox_y_max": 160,
            "rankings": [list(rng.permutation(5)) for _ in range(11)],
            "labeller_ids": [f"L{j:02d}" for j in range(11)], "aug_seed": int(rng.integers(2**62)),
            "aug_params": json.dumps({"blur": 3, "x": 10, "y": 20, "noise_mean": 120.5, "noise_sd": 20.1}),
        })
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=11)
    args = ap.parse_args(argv)

    rows = make_rows(args.rows)
    t_pylist = float("inf")
    for _ in range(3):  # the first call pays pyarrow's warm-up
        t = time.perf_counter()
        table = rows_to_table(rows)
        t_pylist = min(t_pylist, time.perf_counter() - t)
    mb = table.nbytes / 1e6
    kinds = ["bare", "atomic", "stream"]
    times: dict[tuple[str, bool], list[float]] = {(k, f): [] for f in (False, True) for k in kinds}
    sizes: dict[tuple[str, bool], int] = {}
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        names = list(times)
        for r in range(args.repeats):
            for kind, fsync in names[r % len(names):] + names[: r % len(names)]:  # rotate the order
                p = d / f"{kind}-{fsync}-{r}.parquet"
                t = time.perf_counter()
                if kind == "bare":
                    with open(p, "wb") as f:
                        pq.write_table(table, f)
                        if fsync:
                            f.flush()
                            os.fsync(f.fileno())
                elif kind == "stream":  # what a process-pool worker does: row groups as they come
                    w = AtomicShardWriter(p, fsync=fsync)
                    for off in range(0, table.num_rows, 100):
                        w.write_table(table.slice(off, 100))
                    w.commit()
                else:  # the Ray path: the driver writes the whole table
                    write_table_atomic(table, p, fsync=fsync)
                times[(kind, fsync)].append(time.perf_counter() - t)
                sizes[(kind, fsync)] = p.stat().st_size
                p.unlink()
    # best of N: on a shared machine the minimum is the run least disturbed by others
    best = {k: min(v) for k, v in times.items()}
    spread = {k: statistics.median(v) / min(v) for k, v in times.items()}
    labels = {
        "bare": "pyarrow write_table (defaults)",
        "atomic": "write_table_atomic (Ray path)",
        "stream": "AtomicShardWriter (worker path)",
    }
    print(f"shard of {args.rows} rows, {mb:.1f} MB in memory; best of {args.repeats} runs")
    print(f"{'writer':<34}{'fsync':>6}{'s':>8}{'MB/s':>9}{'file MB':>9}{'vs bare':>9}{'med/best':>10}")
    ratios = []
    for fsync in (False, True):
        for kind in kinds:
            k = (kind, fsync)
            ratio = best[("bare", fsync)] / best[k]
            if kind != "bare":
                ratios.append(ratio)
            print(f"{labels[kind]:<34}{'yes' if fsync else 'no':>6}{best[k]:>8.3f}{mb / best[k]:>9.0f}"
                  f"{sizes[k] / 1e6:>9.1f}{ratio:>9.2f}{spread[k]:>10.2f}")
    print(f"{'(rows -> table, from_pylist)':<34}{'':>6}{t_pylist:>8.3f}{mb / t_pylist:>9.0f}")
    worst = min(ratios)
    print(f"goal: every graspkit writer >= 0.80 x bare pyarrow with the same fsync -> "
          f"{'met' if worst >= 0.8 else 'NOT met'} (worst {worst:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())

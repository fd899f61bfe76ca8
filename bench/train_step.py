"""Benchmark: what the Plackett-Luce loss and the Parquet loader cost a training step.

Prints three tables:

1. images/s of a training step (forward, loss, backward, optimiser step) with the PL
   loss over all of an image's rankings, against the same backbone with cross-entropy
   on the first labeller's top choice. Goal: ratio >= 0.95 (the loss costs nothing).
2. images/s of the data loader (Parquet row groups -> JPEG decode -> resize ->
   normalise, in DataLoader workers) as a multiple of the training step's consumption.
   Goal: >= 3x (the GPU/CPU never waits for data).
3. the loader's memory on a dataset 1x and 4x as large: rows buffered (high-water mark)
   and resident-memory growth. Goal: bounded by the row-group buffer, not the data size.

Usage: .venv/bin/python bench/train_step.py [--quick] [--backbone resnet18] [--size 224]
"""

from __future__ import annotations

import argparse
import gc
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import torch
import torch.nn.functional as F

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dataset import plackett_luce as pl  # noqa: E402
from dataset.schema import SAMPLE_SCHEMA, SCHEMA_VERSION  # noqa: E402
from dataset.taxonomy import DEFAULT_TAXONOMY  # noqa: E402
from dataset.trainer.models import build_model  # noqa: E402
from dataset.trainer.torch_data import ShardRankingDataset, make_loader  # noqa: E402


def write_shards(root: Path, rows: int, src: int, row_group: int, labellers: int = 11) -> Path:
    """A dataset of ``rows`` JPEGs (src x src px) with 11 rankings each, like the paper's."""
    import json

    rng = np.random.default_rng(0)
    (root / "meta").mkdir(parents=True)
    (root / "data").mkdir()
    base = rng.integers(0, 255, size=(src, src, 3), dtype=np.uint8)
    base = cv2.GaussianBlur(base, (0, 0), 3)
    recs = []
    for i in range(rows):
        img = np.roll(base, i * 7, axis=1)
        cv2.circle(img, (src // 2, src // 2), src // 4 + i % 20, (i % 255, 80, 200), -1)
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
        ranks = pl.sample(np.zeros(5), rng=rng, size=labellers)
        recs.append({
            "sample_id": f"s{i:06d}", "source_image_id": f"s{i // 4:06d}", "session_id": "S1",
            "object_id": f"o{i // 8}", "orientation": "h000_v000", "split": "train",
            "copy_index": i % 4, "image": {"bytes": buf.tobytes(), "path": f"s{i}.jpg"},
            "width": src, "height": src, "bbox_x_min": 0, "bbox_y_min": 0, "bbox_x_max": src,
            "bbox_y_max": src, "rankings": ranks.tolist(), "labeller_ids": [f"L{j}" for j in range(labellers)],
            "aug_seed": i, "aug_params": "{}",
        })
    pq.write_table(pa.Table.from_pylist(recs, schema=SAMPLE_SCHEMA),
                   root / "data" / "train-00000-of-00001.parquet", row_group_size=row_group)
    (root / "meta" / "info.json").write_text(json.dumps({
        "schema_version": SCHEMA_VERSION, "taxonomy": DEFAULT_TAXONOMY.to_dict(),
        "splits": {"train": {"rows": rows}}}))
    return root


def step_rates(backbone: str, size: int, batch: int, steps: int, rounds: int) -> tuple[float, float]:
    """images/s of one optimiser step with the PL loss and with cross-entropy (interleaved)."""
    torch.manual_seed(0)
    model = build_model(backbone, 5)
    model.train()
    opt = torch.optim.SGD(model.parameters(), lr=1e-4, momentum=0.9)
    x = torch.randn(batch, 3, size, size)
    r = torch.stack([torch.randperm(5) for _ in range(batch * 11)]).reshape(batch, 11, 5)
    mask = torch.ones(batch, 11, dtype=torch.bool)
    top = r[:, 0, 0]

    def pl_step():
        loss = pl.nll_loss(model(x), r, mask)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    def ce_step():
        loss = F.cross_entropy(model(x), top)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    pl_step(), ce_step()  # warm-up
    t_pl = t_ce = 0.0
    for _ in range(rounds):  # interleave so machine load hits both alike
        t = time.perf_counter()
        for _ in range(steps):
            pl_step()
        t_pl += time.perf_counter() - t
        t = time.perf_counter()
        for _ in range(steps):
            ce_step()
        t_ce += time.perf_counter() - t
    n = batch * steps * rounds
    return n / t_pl, n / t_ce


def loader_rate(data: Path, size: int, batch: int, workers: int, max_images: int) -> float:
    ds = ShardRankingDataset(data, "train", batch_size=batch, image_size=size, shuffle=True,
                             train_transforms=True)
    seen = 0
    it = iter(make_loader(ds, workers=workers))
    next(it)  # worker start-up is not throughput
    t = time.perf_counter()
    for b in it:
        seen += len(b["sample_id"])
        if seen >= max_images:
            break
    return seen / (time.perf_counter() - t)


def loader_memory(data: Path, size: int, batch: int) -> tuple[int, float, float, float]:
    """(rows buffered, MiB of image bytes buffered, RSS growth MiB, shard MiB) for one epoch."""
    import psutil

    gc.collect()
    proc = psutil.Process()
    ds = ShardRankingDataset(data, "train", batch_size=batch, image_size=size, shuffle=True)
    before = proc.memory_info().rss
    peak = before
    for _ in make_loader(ds, workers=0):
        peak = max(peak, proc.memory_info().rss)
    shard_mib = sum(p.stat().st_size for p in (data / "data").glob("*.parquet")) / 2**20
    return ds.max_rows_buffered, ds.max_bytes_buffered / 2**20, (peak - before) / 2**20, shard_mib


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--backbone", default="resnet18")
    ap.add_argument("--size", type=int, default=224)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="fewer steps and rows (about a minute)")
    args = ap.parse_args()
    steps, rounds, rows = (2, 2, 256) if args.quick else (4, 3, 512)
    src = int(args.size * 256 / 224)
    row_group = 64

    print(f"# bench/train_step.py  backbone={args.backbone} size={args.size} batch={args.batch} "
          f"torch={torch.__version__} threads={torch.get_num_threads()}")
    ips_pl, ips_ce = step_rates(args.backbone, args.size, args.batch, steps, rounds)
    print("\n| training step | images/s |\n|---|---|")
    print(f"| PL loss, 11 rankings/image | {ips_pl:.1f} |")
    print(f"| cross-entropy on top choice | {ips_ce:.1f} |")
    print(f"| **ratio PL / CE** (goal >= 0.95) | **{ips_pl / ips_ce:.3f}** |")

    with tempfile.TemporaryDirectory() as tmp:
        small = write_shards(Path(tmp) / "small", rows, src, row_group)
        big = write_shards(Path(tmp) / "big", rows * 4, src, row_group)
        ips_load = loader_rate(small, args.size, args.batch, args.workers, rows - args.batch)
        print(f"\n| data loader ({args.workers} workers, {src}px JPEG -> {args.size}) | images/s |\n|---|---|")
        print(f"| loader | {ips_load:.1f} |")
        print(f"| training step consumption (PL) | {ips_pl:.1f} |")
        print(f"| **loader / step** (goal >= 3x) | **{ips_load / ips_pl:.1f}x** |")
        print(f"\n| dataset rows (row group {row_group}) | shards MiB | rows buffered (max) "
              f"| image MiB buffered (max) | RSS growth MiB |\n|---|---|---|---|---|")
        for name, d, n in (("1x", small, rows), ("4x", big, rows * 4)):
            buffered, buf_mib, rss_mib, shard_mib = loader_memory(d, args.size, args.batch)
            print(f"| {n} ({name}) | {shard_mib:.1f} | {buffered} | {buf_mib:.2f} | {rss_mib:.1f} |")


if __name__ == "__main__":
    main()

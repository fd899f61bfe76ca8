"""PyTorch dataset over the Parquet shards: streams row groups, decodes in workers.

Why an ``IterableDataset`` that yields whole batches:

* Memory is bounded by the row groups a batch touches, not by the dataset: each
  worker reads one row group at a time (image bytes only; rankings were read and
  validated up front by :func:`dataset.shard_reader.scan_split`) and drops it once no
  later batch of that worker needs it.
* The sample order of an epoch is one global stream, fixed by ``(seed, epoch)``: row
  groups in shuffled order, taken ``shuffle_window`` at a time, and the rows of each
  window shuffled together (a shuffle buffer of that many row groups). A window of one
  row group is not enough: the builder writes a photo's augmented copies next to each
  other, so one row group holds only a handful of photos, and batches drawn from it
  alone are so correlated that training learns little beyond the label frequencies. Global batch b holds stream items ``[b*G, (b+1)*G)`` with ``G =
  batch_size * world_size``; DDP rank r decodes its slice of every global batch and
  DataLoader worker w builds the rank's batches ``j % num_workers == w``. So the global
  batches are the same for 1 process with batch G and for any number of ranks/workers
  with batch G/ranks: distributed training computes the same gradients as one process.
* Each batch carries ``global_rankings``, the number of real rankings in its global
  batch, so the loss can be normalised over the global batch exactly (see
  :func:`dataset.trainer.train.batch_loss`).

Augmentation randomness is seeded per sample from ``(seed, epoch, sample index)``,
so it too does not depend on how the work is split.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import torch
from torch.utils.data import DataLoader, IterableDataset, get_worker_info

from ..object_crop import CropSpec, apply_crop
from ..schema import BOX_COLUMNS
from ..shard_reader import SplitIndex, augment, decode_image, preprocess, scan_split
from ..taxonomy import Taxonomy


class ShardRankingDataset(IterableDataset):
    """Batches of ``{"image", "rankings", "mask", "sample_id", "object_id", "index",
    "global_rankings", "global_size"}`` from one split.

    image: (B, 3, S, S) float32 normalised; rankings: (B, R_max, n) int64 padded with -1
    (R_max = most rankings any sample of the split has); mask: (B, R_max) bool.
    Use with ``DataLoader(ds, batch_size=None, ...)`` (see :func:`make_loader`).
    """

    def __init__(
        self,
        data: str | Path,
        split: str,
        *,
        batch_size: int,
        image_size: int = 224,
        shuffle: bool = False,
        train_transforms: bool = False,
        seed: int = 0,
        rank: int = 0,
        world_size: int = 1,
        drop_last: bool = False,
        taxonomy: Taxonomy | None = None,
        index: SplitIndex | None = None,
        shuffle_window: int = 8,
        subset: np.ndarray | None = None,
        crop: CropSpec | None = None,
    ) -> None:
        super().__init__()
        # the model's input cut to each sample's box (dataset.object_crop), before the
        # train-time changes: the crop is what the model sees in use, the changes vary it
        self.crop = crop if crop is not None else CropSpec()
        if shuffle_window < 1:
            raise ValueError(f"shuffle_window must be >= 1 row group, got {shuffle_window}")
        self.shuffle_window = int(shuffle_window)
        if batch_size < 1:
            raise ValueError(f"batch size must be >= 1, got {batch_size}")
        if not 0 <= rank < world_size:
            raise ValueError(f"rank {rank} outside world of {world_size}")
        self.index = index if index is not None else scan_split(data, split, taxonomy)
        # the samples used (sorted indices into the split; None: all), e.g. a learning curve's
        # first k training objects; the order of an epoch is the full order filtered to them
        self.subset = None if subset is None else np.unique(np.asarray(subset, dtype=np.int64))
        self.batch_size = int(batch_size)
        self.image_size = int(image_size)
        self.shuffle = shuffle
        self.train_transforms = train_transforms
        self.seed = int(seed)
        self.rank = rank
        self.world_size = world_size
        self.drop_last = drop_last
        self.epoch = 0
        self.max_rows_buffered = 0  # high-water marks of what this worker holds (bench, tests)
        self.max_bytes_buffered = 0

    # -- bookkeeping --------------------------------------------------------------------
    @property
    def taxonomy(self) -> Taxonomy:
        return self.index.taxonomy

    def set_epoch(self, epoch: int) -> None:
        """Call before each epoch (like DistributedSampler.set_epoch) to reshuffle."""
        self.epoch = int(epoch)

    def stream(self) -> np.ndarray:
        """Global sample order of this epoch (indices into the split)."""
        idx = self.index
        if not self.shuffle:
            order = np.arange(idx.n_samples, dtype=np.int64)
            return order if self.subset is None else order[np.isin(order, self.subset)]
        rng = np.random.default_rng([self.seed, self.epoch])
        units = rng.permutation(len(idx.units))
        parts = []
        for w in range(0, len(units), self.shuffle_window):
            window = [np.arange(idx.unit_start[u], idx.unit_start[u + 1]) for u in units[w : w + self.shuffle_window]]
            parts.append(rng.permutation(np.concatenate(window)))
        order = np.concatenate(parts).astype(np.int64) if parts else np.zeros(0, dtype=np.int64)
        return order if self.subset is None else order[np.isin(order, self.subset)]

    def global_batches(self) -> list[np.ndarray]:
        order = self.stream()
        G = self.batch_size * self.world_size
        out = [order[s : s + G] for s in range(0, order.size, G)]
        if out and out[-1].size < G and (self.drop_last or out[-1].size < self.world_size):
            out.pop()  # a partial batch some rank would get nothing of
        return out

    def local_batches(self) -> list[tuple[np.ndarray, int, int]]:
        """This rank's (sample indices, global ranking count, global size) per batch."""
        counts = self.index.counts
        out = []
        for g in self.global_batches():
            mine = np.array_split(g, self.world_size)[self.rank]
            out.append((mine, int(counts[g].sum()), int(g.size)))
        return out

    def __len__(self) -> int:
        order_size = self.index.n_samples if self.subset is None else int(self.subset.size)
        G = self.batch_size * self.world_size
        full, rest = divmod(order_size, G)
        keep_rest = rest > 0 and not self.drop_last and rest >= self.world_size
        return full + int(keep_rest)

    # -- iteration ----------------------------------------------------------------------
    def __iter__(self):
        info = get_worker_info()
        wid, nw = (info.id, info.num_workers) if info is not None else (0, 1)
        batches = self.local_batches()[wid::nw]
        idx = self.index
        unit_of = lambda i: int(np.searchsorted(idx.unit_start, i, side="right") - 1)  # noqa: E731
        # the last batch (of this worker) that needs each unit: drop the unit after it
        last_use: dict[int, int] = {}
        for j, (b, _, _) in enumerate(batches):
            for u in {unit_of(i) for i in b}:
                last_use[u] = j
        files: dict[int, pq.ParquetFile] = {}
        cache: dict[int, tuple[list, list, list]] = {}
        for j, (b, total_r, gsize) in enumerate(batches):
            images = []
            for i in b:
                u = unit_of(i)
                if u not in cache:
                    cache[u] = self._read_unit(u, files)
                    self.max_rows_buffered = max(
                        self.max_rows_buffered, sum(len(c[0]) for c in cache.values())
                    )
                    self.max_bytes_buffered = max(
                        self.max_bytes_buffered,
                        sum(len(x) for c in cache.values() for x in c[0] if x),
                    )
                blobs, paths, _, boxes = cache[u]
                row = int(i - idx.unit_start[u])
                rgb = decode_image(blobs[row], what=f"sample {idx.sample_ids[i]!r} ({paths})")
                if boxes is not None:
                    rgb = apply_crop(rgb, self.crop, boxes[row])
                if self.train_transforms:
                    rgb = augment(rgb, np.random.default_rng([self.seed, self.epoch, int(i)]))
                images.append(preprocess(rgb, self.image_size))
            rankings, mask = idx.padded_rankings(b)
            objects = [cache[unit_of(i)][2][int(i - idx.unit_start[unit_of(i)])] for i in b]
            for u in [u for u, last in last_use.items() if last == j]:
                cache.pop(u, None)
            x = torch.from_numpy(np.stack(images))
            yield {
                "input": x,  # what the training loop reads (a signal run's windows have it too)
                "image": x,
                "rankings": torch.from_numpy(rankings),
                "mask": torch.from_numpy(mask),
                "sample_id": [idx.sample_ids[i] for i in b],
                "object_id": objects,
                "index": torch.from_numpy(b.copy()),
                "global_rankings": total_r,
                "global_size": gsize,
            }

    def _read_unit(self, u: int, files: dict) -> tuple[list, str, list, np.ndarray | None]:
        si, rg, _ = self.index.units[u]
        if si not in files:
            files[si] = pq.ParquetFile(self.index.shards[si])
        cols = ["image", "object_id", *(BOX_COLUMNS if self.crop.active else ())]
        t = files[si].read_row_group(rg, columns=cols)
        blobs = t.column("image").combine_chunks().field("bytes").to_pylist()
        where = f"{self.index.shards[si].name} row group {rg}"
        boxes = np.stack([t.column(c).to_numpy() for c in BOX_COLUMNS], axis=1) if self.crop.active else None
        return blobs, where, t.column("object_id").to_pylist(), boxes


def make_loader(dataset: ShardRankingDataset, workers: int = 0, pin_memory: bool = False) -> DataLoader:
    """A DataLoader over pre-batched items; workers decode JPEGs in parallel."""
    workers = max(0, int(workers))
    return DataLoader(
        dataset,
        batch_size=None,
        num_workers=workers,
        pin_memory=pin_memory,
        persistent_workers=False,
        prefetch_factor=2 if workers else None,
        multiprocessing_context="fork" if workers and _fork_ok() else None,
    )


def _fork_ok() -> bool:
    import multiprocessing as mp

    return "fork" in mp.get_all_start_methods()


def steps_per_epoch(n_samples: int, batch_size: int, world_size: int = 1, drop_last: bool = False) -> int:
    G = batch_size * world_size
    return n_samples // G if drop_last else math.ceil(n_samples / G)

"""Reading a graspkit Parquet dataset for training: metadata, shards, rankings, images.

Torch-free on purpose: the trainer's PyTorch dataset (:mod:`dataset.trainer.torch_data`), the
evaluator and ``graspkit predict`` share these functions, so an image is decoded and
normalised the same way everywhere, and a bad dataset fails with the same message.

A dataset folder (DESIGN.md, "Dataset") holds ``meta/info.json`` and
``data/<split>-0000K-of-0000N.parquet``; :mod:`dataset.folder` opens it. Rankings are small, so :func:`scan_split` reads
the whole ``rankings`` column up front (validating every ranking against the taxonomy);
image bytes are read later, one row group at a time.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from .folder import list_shards, open_info, taxonomy_of
from .ranking import PAD
from .schema import check_columns
from .taxonomy import Taxonomy

#: columns the trainer reads; other columns of SAMPLE_SCHEMA are carried but not needed
TRAIN_COLUMNS = ("sample_id", "object_id", "image", "rankings")

#: ImageNet statistics: torchvision's pretrained backbones expect them, and using them
#: for randomly initialised ones too keeps one preprocessing path.
MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)

# ---------------------------------------------------------------------------------------
# rankings of a split
# ---------------------------------------------------------------------------------------
@dataclass
class SplitIndex:
    """Everything about a split except the image bytes.

    ``units`` are (shard index, row group index, rows) in file order; sample i of the
    split is row ``i - unit_start[u]`` of unit u. ``rankings[ranking_start[i]:
    ranking_start[i + 1]]`` are sample i's rankings, (k, n) int8 padded with -1.
    """

    data: Path
    split: str
    taxonomy: Taxonomy
    shards: list[Path]
    units: list[tuple[int, int, int]]
    unit_start: np.ndarray
    rankings: np.ndarray
    ranking_start: np.ndarray
    sample_ids: list[str] = field(repr=False)

    @property
    def n_samples(self) -> int:
        return int(self.unit_start[-1])

    @property
    def n(self) -> int:
        return self.taxonomy.n

    @property
    def counts(self) -> np.ndarray:
        return np.diff(self.ranking_start)

    @property
    def r_max(self) -> int:
        return int(self.counts.max()) if self.n_samples else 0

    def padded_rankings(self, indices) -> tuple[np.ndarray, np.ndarray]:
        """(len(indices), r_max, n) int64 rankings padded with -1, and the (.., r_max) mask."""
        idx = np.asarray(indices, dtype=np.int64)
        R = self.r_max
        out = np.full((idx.size, R, self.n), PAD, dtype=np.int64)
        mask = np.zeros((idx.size, R), dtype=bool)
        for j, i in enumerate(idx):
            a, b = self.ranking_start[i], self.ranking_start[i + 1]
            out[j, : b - a] = self.rankings[a:b]
            mask[j, : b - a] = True
        return out, mask


def _rankings_to_array(col: pa.ChunkedArray | pa.Array, n: int, where: str, ids) -> tuple[np.ndarray, np.ndarray]:
    """list<list<int>> column -> (num_rankings, n) int8 padded, and per-row counts."""
    if isinstance(col, pa.ChunkedArray):
        col = col.combine_chunks()
    outer = pc.list_value_length(col).fill_null(0).to_numpy(zero_copy_only=False).astype(np.int64)
    inner_lists = pc.list_flatten(col)
    inner = pc.list_value_length(inner_lists).fill_null(0).to_numpy(zero_copy_only=False).astype(np.int64)
    values = pc.list_flatten(inner_lists).to_numpy(zero_copy_only=False).astype(np.int64)
    row_of_ranking = np.repeat(np.arange(outer.size), outer)

    def fail(ranking_no: int, why: str):
        row = int(row_of_ranking[ranking_no])
        raise ValueError(f"{where}: sample {ids[row]!r} has a bad ranking: {why}")

    empty_rows = np.flatnonzero(outer == 0)
    if empty_rows.size:
        raise ValueError(
            f"{where}: sample {ids[int(empty_rows[0])]!r} has no rankings; every training row "
            f"needs at least one labeller's ranking"
        )
    bad_len = np.flatnonzero((inner < 1) | (inner > n))
    if bad_len.size:
        i = int(bad_len[0])
        fail(i, f"it ranks {inner[i]} grasps but the dataset's taxonomy has {n} "
                f"(meta/info.json); the rankings were made with another taxonomy")
    out = np.full((inner.size, n), PAD, dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(inner)[:-1]])
    pos = np.arange(values.size) - np.repeat(starts, inner)
    out[np.repeat(np.arange(inner.size), inner), pos] = values
    bad_val = np.flatnonzero(((out < PAD) | (out >= n)).any(axis=1))
    if bad_val.size:
        i = int(bad_val[0])
        fail(i, f"{out[i][out[i] != PAD].tolist()} holds grasp index outside 0..{n - 1} of the "
                f"taxonomy in meta/info.json ({n} grasps); wrong taxonomy for these labels?")
    srt = np.sort(np.where(out == PAD, np.arange(n) + n, out), axis=1)
    dup = np.flatnonzero((srt[:, 1:] == srt[:, :-1]).any(axis=1))
    if dup.size:
        i = int(dup[0])
        fail(i, f"{out[i][out[i] != PAD].tolist()} repeats a grasp")
    return out.astype(np.int8), outer


def scan_split(data: str | Path, split: str, taxonomy: Taxonomy | None = None) -> SplitIndex:
    """Index a split: check columns, read and validate every ranking, count row groups.

    ``taxonomy`` (from a checkpoint) must equal the dataset's own, or the indices would
    name other grasps.
    """
    data = Path(data)
    info = open_info(data)
    tax = taxonomy_of(info)
    if taxonomy is not None:
        taxonomy.check_same(tax, where=f"dataset {data}")
    shards = list_shards(data, split)
    units: list[tuple[int, int, int]] = []
    ranking_parts, count_parts, ids = [], [], []
    for si, path in enumerate(shards):
        try:
            pf = pq.ParquetFile(path)
        except (pa.ArrowInvalid, OSError) as exc:
            raise ValueError(f"{path} is not a readable Parquet file ({exc})") from None
        check_columns(pf.schema_arrow.names, where=str(path), required=TRAIN_COLUMNS)
        for rg in range(pf.num_row_groups):
            rows = pf.metadata.row_group(rg).num_rows
            if rows == 0:
                continue
            t = pf.read_row_group(rg, columns=["sample_id", "rankings"])
            sid = t.column("sample_id").to_pylist()
            r, c = _rankings_to_array(t.column("rankings"), tax.n, f"{path.name} row group {rg}", sid)
            units.append((si, rg, rows))
            ranking_parts.append(r)
            count_parts.append(c)
            ids.extend(sid)
    if not units:
        raise ValueError(f"split {split!r} of {data} is empty (0 rows in {len(shards)} shard(s))")
    counts = np.concatenate(count_parts)
    return SplitIndex(
        data=data,
        split=split,
        taxonomy=tax,
        shards=shards,
        units=units,
        unit_start=np.concatenate([[0], np.cumsum([u[2] for u in units])]).astype(np.int64),
        rankings=np.concatenate(ranking_parts),
        ranking_start=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        sample_ids=ids,
    )


# ---------------------------------------------------------------------------------------
# images
# ---------------------------------------------------------------------------------------
def decode_image(data: bytes, what: str = "image") -> np.ndarray:
    """JPEG/PNG bytes -> RGB uint8 (H, W, 3); a clear error for bytes that do not decode."""
    if not data:
        raise ValueError(f"{what}: image bytes are empty")
    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError(
            f"{what}: image bytes ({len(data)} bytes) are not a decodable JPEG/PNG; "
            f"the shard is corrupt, rebuild it with `graspkit dataset build`"
        )
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def read_image_file(path: str | Path) -> np.ndarray:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"image {path} not found")
    return decode_image(path.read_bytes(), what=str(path))


def augment(rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Light train-time changes that keep the grasp: crop 80-100 %, mirror, brightness,
    colour channel order (half the time) and greyscale (a fifth of the time).

    Grasp type does not change under a left-right mirror or a small crop, so these only
    teach invariance the labels already have.
    """
    h, w = rgb.shape[:2]
    scale = rng.uniform(0.8, 1.0)
    ch, cw = max(1, int(round(h * scale))), max(1, int(round(w * scale)))
    y0 = int(rng.integers(0, h - ch + 1))
    x0 = int(rng.integers(0, w - cw + 1))
    out = rgb[y0 : y0 + ch, x0 : x0 + cw]
    if rng.random() < 0.5:
        out = out[:, ::-1]
    gain = rng.uniform(0.8, 1.2)
    bias = rng.uniform(-20, 20)
    out = out.astype(np.float32)
    if rng.random() < 0.5:  # colour rarely decides the grasp: do not let the model lean on it
        out = out[:, :, rng.permutation(3)]
    if rng.random() < 0.2:
        out = np.repeat(out.mean(axis=2, keepdims=True), 3, axis=2)
    return np.clip(out * gain + bias, 0, 255).astype(np.uint8)


def preprocess(rgb: np.ndarray, image_size: int) -> np.ndarray:
    """RGB uint8 -> (3, S, S) float32, resized and ImageNet-normalised."""
    h, w = rgb.shape[:2]
    interp = cv2.INTER_AREA if max(h, w) > image_size else cv2.INTER_LINEAR
    img = cv2.resize(np.ascontiguousarray(rgb), (image_size, image_size), interpolation=interp)
    x = (img.astype(np.float32) / 255.0 - MEAN) / STD
    return np.ascontiguousarray(x.transpose(2, 0, 1))


"""``graspkit dataset validate``: check a dataset folder before training on it.

Checks, each producing a plain-language problem rather than an exception: the folder
layout, every shard's schema against ``SAMPLE_SCHEMA``, shard names, bounding boxes inside
the image, JPEG bytes, rankings valid for the taxonomy in ``meta/info.json``, one labeller
id per ranking, unique sample ids, splits disjoint by object, and the counts in info.json.
Reads shards batch by batch, so memory stays flat.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from .folder import open_info, shard_files, taxonomy_of
from .ranking import validate_ranking
from .schema import SAMPLE_SCHEMA
from .shards import parse_shard_name

MAX_PER_CHECK = 20  # problems listed per kind before "... and N more"


def _schema_problems(name: str, schema: pa.Schema) -> list[str]:
    out = []
    have = {f.name: f for f in schema}
    for f in SAMPLE_SCHEMA:
        if f.name not in have:
            out.append(f"{name}: column {f.name!r} is missing")
        elif not have[f.name].type.equals(f.type):
            out.append(f"{name}: column {f.name!r} has type {have[f.name].type}, expected {f.type}")
    extra = [n for n in have if n not in SAMPLE_SCHEMA.names]
    if extra:
        out.append(f"{name}: unexpected column(s) {extra}")
    return out


def validate_dataset(root: str | Path, *, allow_partial: bool | None = None) -> list[str]:
    """Every problem found in the dataset at ``root`` (empty list: valid)."""
    root = Path(root)
    problems: list[str] = []
    by_kind: dict[str, int] = defaultdict(int)

    def add(kind: str, msg: str) -> None:
        by_kind[kind] += 1
        if by_kind[kind] <= MAX_PER_CHECK:
            problems.append(msg)

    try:
        info = open_info(root)
    except (FileNotFoundError, ValueError) as exc:
        return [str(exc)]
    try:
        taxonomy = taxonomy_of(info)
    except (KeyError, ValueError) as exc:
        return [f"meta/info.json: no valid taxonomy ({exc})"]
    n = taxonomy.n
    if allow_partial is None:
        allow_partial = bool(info.get("settings", {}).get("allow_partial", False))
    if not (root / "README.md").is_file():
        add("layout", "README.md (dataset card) is missing")

    files = shard_files(root)
    if not files:
        return problems + [f"{root}/data holds no shards named <split>-00000-of-00001.parquet"]
    objects_by_split: dict[str, set[str]] = defaultdict(set)
    rows_by_split: dict[str, int] = defaultdict(int)
    seen_ids: set[str] = set()
    for split, paths in files.items():
        counts = {parse_shard_name(p.name)[2] for p in paths}
        indices = sorted(parse_shard_name(p.name)[1] for p in paths)
        if len(counts) != 1 or indices != list(range(len(paths))) or counts != {len(paths)}:
            add("names", f"split {split}: shards {[p.name for p in paths]} are not a complete 0..N-1 of N set")
        for p in paths:
            try:
                pf = pq.ParquetFile(p)
            except Exception as exc:
                add("unreadable", f"{p.name}: not a readable Parquet file ({exc})")
                continue
            sp = _schema_problems(p.name, pf.schema_arrow)
            for msg in sp:
                add("schema", msg)
            if sp:
                continue
            try:
                for batch in pf.iter_batches(batch_size=256):
                    _check_batch(p.name, split, batch, n, allow_partial, add, objects_by_split, seen_ids)
                    rows_by_split[split] += batch.num_rows
            except Exception as exc:
                add("unreadable", f"{p.name}: cannot be read to the end ({exc})")

    splits = sorted(objects_by_split)
    for i, a in enumerate(splits):
        for b in splits[i + 1 :]:
            both = sorted(objects_by_split[a] & objects_by_split[b])
            if both:
                add("disjoint", f"object(s) {both[:10]} appear in both {a} and {b}: splits must be disjoint by object")
    declared = info.get("splits", {})
    for split, c in declared.items():
        if rows_by_split.get(split, 0) != c.get("rows"):
            add("counts", f"meta/info.json says {split} has {c.get('rows')} rows, the shards hold {rows_by_split.get(split, 0)}")
    for split in rows_by_split:
        if split not in declared:
            add("counts", f"split {split} is in data/ but not in meta/info.json")
    for kind, k in by_kind.items():
        if k > MAX_PER_CHECK:
            problems.append(f"... and {k - MAX_PER_CHECK} more {kind} problem(s)")
    return problems


_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def jpeg_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a JPEG's frame header without decoding it; None if not found."""
    i = 2
    n = len(data)
    while i + 9 < n:
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            i += 2
            continue
        seg = int.from_bytes(data[i + 2 : i + 4], "big")
        if marker in _SOF:
            h = int.from_bytes(data[i + 5 : i + 7], "big")
            w = int.from_bytes(data[i + 7 : i + 9], "big")
            return w, h
        i += 2 + seg
    return None


def _check_batch(name, split, batch: pa.RecordBatch, n, allow_partial, add, objects_by_split, seen_ids):
    d = batch.to_pydict()
    w = np.asarray(d["width"])
    h = np.asarray(d["height"])
    x0, y0 = np.asarray(d["bbox_x_min"]), np.asarray(d["bbox_y_min"])
    x1, y1 = np.asarray(d["bbox_x_max"]), np.asarray(d["bbox_y_max"])
    bad = np.nonzero((x0 < 0) | (y0 < 0) | (x1 > w) | (y1 > h) | (x1 <= x0) | (y1 <= y0))[0]
    for i in bad:
        add(
            "bbox",
            f"{name}: {d['sample_id'][i]}: bbox ({x0[i]},{y0[i]},{x1[i]},{y1[i]}) is not inside the "
            f"{w[i]}x{h[i]} image (need 0 <= min < max <= size)",
        )
    for i, sid in enumerate(d["sample_id"]):
        if sid in seen_ids:
            add("duplicate", f"{name}: sample_id {sid} appears more than once")
        seen_ids.add(sid)
        if "." in sid:
            add("ids", f"{name}: sample_id {sid} contains a dot (WebDataset keys must not)")
        if d["split"][i] != split:
            add("split", f"{name}: {sid} says split {d['split'][i]!r} but is in a {split} shard")
        objects_by_split[split].add(d["object_id"][i])
        img = d["image"][i] or {}
        data = img.get("bytes") or b""
        if not data.startswith(b"\xff\xd8"):
            add("image", f"{name}: {sid}: image bytes are not a JPEG ({len(data)} bytes)")
        else:
            wh = jpeg_size(data)
            if wh is None:
                add("image", f"{name}: {sid}: JPEG has no readable frame header (truncated?)")
            elif wh != (int(w[i]), int(h[i])):
                add("image", f"{name}: {sid}: width/height say {w[i]}x{h[i]} but the JPEG is {wh[0]}x{wh[1]}")
        rankings = d["rankings"][i] or []
        labellers = d["labeller_ids"][i] or []
        if not rankings:
            add("rankings", f"{name}: {sid}: no rankings")
        if len(rankings) != len(labellers):
            add("rankings", f"{name}: {sid}: {len(rankings)} rankings but {len(labellers)} labeller ids")
        for r in rankings:
            try:
                validate_ranking(r, n, allow_partial=allow_partial)
            except ValueError as exc:
                add("rankings", f"{name}: {sid}: {exc}")

"""The per-image work of a build: one source photo in, its augmented rows out.

:func:`process_batch` is the single function both engines run (the local process pool and
Ray Data): a batch of sources plus a :class:`SampleJob` in, rows against ``SAMPLE_SCHEMA``
and the reasons any source was left out. It holds no state between calls, so a batch gives
the same rows wherever and whenever it runs.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .schema import SAMPLE_SCHEMA
from .sources import SourceReadError, SourceRef, load_source_bytes


@dataclass(frozen=True)
class SampleJob:
    """Everything a worker needs besides the sources; picklable, the same for every batch."""

    copies: int
    seed: int
    jpeg_quality: int
    augment_config: Any = None  # augment.pipeline.AugmentConfig
    segment_config: Any = None  # passed to augment.masks.load_or_segment
    mask_cache: str | None = None
    mask_overrides: str | None = None
    review_dir: str | None = None  # flagged masks are drawn here for a person to fix


@dataclass(frozen=True)
class SourceItem:
    """One source with its labels: the unit of :func:`process_batch`."""

    ref: SourceRef
    split: str
    rankings: tuple[tuple[int, ...], ...]
    labeller_ids: tuple[str, ...]


@dataclass
class BatchResult:
    rows: list[dict] = field(default_factory=list)
    skipped: list[dict] = field(default_factory=list)
    sources_used: int = 0


def sample_id(image_id: str, copy_index: int) -> str:
    return f"{image_id}--c{copy_index:03d}"


def _jsonable(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, (set, frozenset)):
        return sorted(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def _skip(item: SourceItem, kind: str, reason: str) -> dict:
    return {"item": item.ref.image_id, "source": item.ref.path, "kind": kind, "reason": reason, "stage": "augment"}


def decode_image(data: bytes) -> np.ndarray:
    import cv2

    arr = np.frombuffer(data, dtype=np.uint8)
    img = cv2.imdecode(arr, cv2.IMREAD_COLOR) if arr.size else None
    if img is None:
        raise SourceReadError(f"not a decodable image ({len(data)} bytes)")
    return img


def encode_jpeg(image_bgr: np.ndarray, quality: int) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".jpg", image_bgr, [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return buf.tobytes()


def process_source(item: SourceItem, job: SampleJob) -> tuple[list[dict], dict | None]:
    """All copies of one source, or no rows and the reason it was left out.

    Copy ``k`` comes from ``augment.pipeline`` with the build seed, ``k`` and the image id;
    the per-copy seed it derives is stored as ``aug_seed`` so
    ``augment.pipeline.augment_from_seed(photo, mask, aug_seed, config)`` rebuilds the image.
    """
    from augment.masks import export_for_review, load_or_segment
    from augment.pipeline import AugmentItem, augment_batch

    ref = item.ref
    iid = ref.image_id
    try:
        image = decode_image(load_source_bytes(ref))
    except SourceReadError as exc:
        return [], _skip(item, "unreadable_image", f"unreadable image: {exc}")
    except Exception as exc:  # a decoder crash on odd bytes is still one bad photo
        return [], _skip(item, "unreadable_image", f"unreadable image: {type(exc).__name__}: {exc}")
    try:
        seg = load_or_segment(
            image, iid, cache_dir=job.mask_cache, override_dir=job.mask_overrides, config=job.segment_config
        )
    except Exception as exc:  # a bad photo must not stop the build
        return [], _skip(item, "segmentation_failed", f"segmentation failed: {type(exc).__name__}: {exc}")
    report = seg.report
    if getattr(report, "flagged", False):
        reasons = "; ".join(getattr(report, "reasons", []) or ["flagged"])
        where = job.mask_overrides or "a --mask-overrides folder"
        review = ""
        if job.review_dir:
            try:
                mask_p, over_p = export_for_review(image, seg, iid, job.review_dir)
                review = f" (see {over_p.name}, editable mask {mask_p.name} in {job.review_dir})"
            except Exception:  # the review picture is a courtesy; never fail the build on it
                review = ""
        return [], _skip(
            item,
            "flagged_mask",
            f"mask flagged for review ({reasons}){review}; check it and put a hand-made mask "
            f"{iid}.png in {where} to use this photo",
        )
    rankings = [list(r) for r in item.rankings]
    labellers = list(item.labeller_ids)
    rows = []
    try:
        results = augment_batch(
            [AugmentItem(iid, image, seg.mask, job.copies)], job.augment_config, job.seed
        )
        for res in results:
            c = int(res.copy_index)
            h, w = res.image.shape[:2]
            x0, y0, x1, y1 = (int(v) for v in res.bbox)
            sid = sample_id(iid, c)
            rows.append(
                {
                    "sample_id": sid,
                    "source_image_id": iid,
                    "session_id": ref.session_id,
                    "object_id": ref.object_id,
                    "orientation": ref.orientation,
                    "split": item.split,
                    "copy_index": c,
                    "image": {"bytes": encode_jpeg(res.image, job.jpeg_quality), "path": f"{sid}.jpg"},
                    "width": int(w),
                    "height": int(h),
                    "bbox_x_min": x0,
                    "bbox_y_min": y0,
                    "bbox_x_max": x1,
                    "bbox_y_max": y1,
                    "rankings": rankings,
                    "labeller_ids": labellers,
                    "aug_seed": int(res.params.get("seed", 0)),
                    "aug_params": json.dumps(res.params, sort_keys=True, default=_jsonable),
                }
            )
    except Exception as exc:
        return [], _skip(item, "augment_failed", f"augmentation failed: {type(exc).__name__}: {exc}")
    return rows, None


def iter_batch(items: list[SourceItem], job: SampleJob):
    """:func:`process_batch` one source at a time: yields ``(rows, skip_or_None)`` so a
    writer can stream rows out instead of holding a whole shard."""
    for item in items:
        yield process_source(item, job)


def process_batch(items: list[SourceItem], job: SampleJob) -> BatchResult:
    """The per-image work over a batch: its only side effects are reading the sources, the
    mask cache, and drawing flagged masks for review; its rows depend on its arguments only."""
    out = BatchResult()
    for rows, skip in iter_batch(items, job):
        if skip is not None:
            out.skipped.append(skip)
        else:
            out.rows.extend(rows)
            out.sources_used += 1
    return out


def rows_to_table(rows: list[dict]):
    import pyarrow as pa

    return pa.Table.from_pylist(rows, schema=SAMPLE_SCHEMA)

"""Masks on disk: a cache of automatic masks, hand-made overrides, and review files.

Why: segmenting is cheap but not free, and a researcher must be able to look at what
the segmenter did, fix a bad mask by hand once, and have every later build use the fix.

Layout (all PNG, 8-bit grey, 255 = object, 0 = background, same size as the photo):

* ``<cache_dir>/<image_id>--<key>.png`` + ``.json`` (the :class:`SegmentReport`):
  ``key`` hashes the photo's pixels *and* the segmentation settings, so a new photo under
  an old id, or new settings, never reuses a stale mask.
* ``<override_dir>/<image_id>.png``: a hand-made mask. When present it wins over
  everything, is reported with ``source="override"`` and is never flagged.
* :func:`export_for_review` writes ``<image_id>.png`` (the mask, ready to edit and copy
  into the override folder) and ``<image_id>.overlay.png`` (photo with the mask tinted
  and its outline drawn) for every flagged image.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import asdict
from pathlib import Path

import cv2
import numpy as np

from augment.segment import SegmentConfig, SegmentReport, SegmentResult, describe_mask, segment
from dataset.atomic_files import write_atomic

_SAFE = re.compile(r"[^A-Za-z0-9_.\-]")


def safe_name(image_id: str) -> str:
    """A file-name-safe version of an image id (ids from ``dataset.ids`` are unchanged)."""
    if not image_id:
        raise ValueError("image_id must be a non-empty string")
    return _SAFE.sub("_", image_id)


def content_key(image_bgr: np.ndarray, config: SegmentConfig | None = None) -> str:
    """16 hex digits identifying the photo's pixels and the segmentation settings."""
    img = np.ascontiguousarray(image_bgr)
    h = hashlib.blake2b(digest_size=8)
    h.update(repr((img.shape, str(img.dtype))).encode())
    h.update(memoryview(img).cast("B"))
    h.update(json.dumps(asdict(config or SegmentConfig()), sort_keys=True).encode())
    return h.hexdigest()


def write_mask_png(path: Path, mask: np.ndarray) -> None:
    """Write a bool mask as an 8-bit PNG atomically (a crash never leaves half a file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ok, buf = cv2.imencode(".png", np.where(np.asarray(mask, bool), 255, 0).astype(np.uint8))
    if not ok:
        raise OSError(f"could not encode mask for {path}")
    write_atomic(path, buf.tobytes(), fsync=False)


def read_mask_png(path: Path, shape: tuple[int, int] | None = None) -> np.ndarray:
    """Read a mask PNG (any bit depth/colour; > 127 in the first channel or alpha = object)."""
    path = Path(path)
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise ValueError(f"{path} is not a readable image; a mask must be a PNG file")
    if raw.ndim == 3:
        raw = raw[..., 3] if raw.shape[2] == 4 else raw[..., 0]
    if raw.dtype != np.uint8:
        raw = (raw.astype(np.float64) / np.iinfo(raw.dtype).max * 255).astype(np.uint8)
    m = raw > 127
    if shape is not None and m.shape != tuple(shape):
        raise ValueError(
            f"mask {path} is {m.shape[1]}x{m.shape[0]} but the photo is {shape[1]}x{shape[0]}; "
            "draw the mask on the full-size photo"
        )
    return m


def override_path(override_dir: Path, image_id: str) -> Path:
    return Path(override_dir) / f"{safe_name(image_id)}.png"


def load_or_segment(
    image_bgr: np.ndarray,
    image_id: str,
    cache_dir: str | Path | None = None,
    override_dir: str | Path | None = None,
    config: SegmentConfig | None = None,
) -> SegmentResult:
    """The mask for one photo: hand-made override, else cached, else freshly segmented.

    A fresh result is written to ``cache_dir`` (when given) with its report, flagged or
    not, so the report of a cached mask says the same as when it was made. A cache file
    that cannot be read is ignored and rewritten.
    """
    shape = tuple(np.asarray(image_bgr).shape[:2])
    if override_dir is not None:
        p = override_path(Path(override_dir), image_id)
        if p.exists():
            mask = read_mask_png(p, shape)
            report = describe_mask(image_bgr, mask, config)
            report.reasons = [f"hand-made mask {p}"]
            return SegmentResult(mask, report)
    if cache_dir is None:
        return segment(image_bgr, config)
    cache = Path(cache_dir)
    stem = f"{safe_name(image_id)}--{content_key(image_bgr, config)}"
    png, js = cache / f"{stem}.png", cache / f"{stem}.json"
    if png.exists() and js.exists():
        try:
            mask = read_mask_png(png, shape)
            report = SegmentReport.from_dict(json.loads(js.read_text()))
            report.source = "cache"
            return SegmentResult(mask, report)
        except (ValueError, OSError, TypeError, json.JSONDecodeError):
            pass  # unreadable cache entry: segment again and overwrite it
    result = segment(image_bgr, config)
    write_mask_png(png, result.mask)
    cache.mkdir(parents=True, exist_ok=True)
    write_atomic(js, json.dumps(result.report.to_dict(), indent=1).encode(), fsync=False)
    return result


def overlay(image_bgr: np.ndarray, mask: np.ndarray, colour=(0, 200, 255)) -> np.ndarray:
    """The photo with the mask tinted and its outline drawn, for a person to judge."""
    img = np.asarray(image_bgr).copy()
    m = np.asarray(mask, bool)
    tint = np.empty_like(img)
    tint[:] = colour
    img[m] = cv2.addWeighted(img, 0.6, tint, 0.4, 0)[m]
    contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(img, contours, -1, (0, 0, 255), max(1, img.shape[1] // 600), cv2.LINE_AA)
    return img


def review_overlay(image_bgr: np.ndarray, result: SegmentResult, *, scale: float = 0.7,
                   line_px: int = 30, x_px: int = 10, max_chars: int = 110) -> np.ndarray:
    """:func:`overlay` captioned with the report's reasons (or "not flagged")."""
    vis = overlay(image_bgr, result.mask)
    y = line_px
    for line in result.report.reasons or ["not flagged"]:
        cv2.putText(vis, line[:max_chars], (x_px, y), cv2.FONT_HERSHEY_SIMPLEX, scale,
                    (255, 255, 255), 2, cv2.LINE_AA)
        y += line_px
    return vis


def export_for_review(
    image_bgr: np.ndarray, result: SegmentResult, image_id: str, review_dir: str | Path
) -> tuple[Path, Path]:
    """Write ``<id>.png`` (editable mask) and ``<id>.overlay.png`` into ``review_dir``.

    Fix the mask in any paint program (white = object) and copy it into the override
    folder under the same name; the next build uses it.
    """
    d = Path(review_dir)
    d.mkdir(parents=True, exist_ok=True)
    mask_p = d / f"{safe_name(image_id)}.png"
    over_p = d / f"{safe_name(image_id)}.overlay.png"
    write_mask_png(mask_p, result.mask)
    vis = review_overlay(image_bgr, result)
    ok, buf = cv2.imencode(".png", vis)
    if not ok:
        raise OSError(f"could not encode overlay for {image_id}")
    write_atomic(over_p, buf.tobytes(), fsync=False)
    return mask_p, over_p

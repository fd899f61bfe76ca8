"""Contact sheets of augmented images with their boxes, for people to look at.

``python -m augment.preview PHOTO... --out sheet.png`` draws, for each photo, the photo in
its own colours with its mask outline and a row of augmented copies with their boxes.
The example in docs/augment.md comes from the simulated world through
``scripts/augment_examples.py`` (augment does not import the acquisition simulator).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from augment.transforms import BBox


def draw_box(image: np.ndarray, bbox: BBox | None, colour=(0, 255, 0), caption: str = "") -> np.ndarray:
    """A copy of ``image`` with the pascal_voc box drawn (max exclusive -> last pixel inside)."""
    out = np.ascontiguousarray(image).copy()
    if bbox is not None:
        x0, y0, x1, y1 = bbox
        cv2.rectangle(out, (x0, y0), (x1 - 1, y1 - 1), colour, 1)
    if caption:
        cv2.putText(out, caption, (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 2,
                    cv2.LINE_AA)
        cv2.putText(out, caption, (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (255, 255, 255), 1,
                    cv2.LINE_AA)
    return out


def sheet(tiles: Sequence[np.ndarray], cols: int, gap: int = 2) -> np.ndarray:
    """Tiles (all the same size) in a grid, row by row, on a white background."""
    if not tiles:
        raise ValueError("no tiles to draw")
    h, w = tiles[0].shape[:2]
    rows = (len(tiles) + cols - 1) // cols
    out = np.full((rows * (h + gap) - gap, cols * (w + gap) - gap, 3), 255, np.uint8)
    for i, t in enumerate(tiles):
        if t.shape[:2] != (h, w):
            t = cv2.resize(t, (w, h), interpolation=cv2.INTER_AREA)
        r, c = divmod(i, cols)
        out[r * (h + gap) : r * (h + gap) + h, c * (w + gap) : c * (w + gap) + w] = t
    return out


def _letterbox(img: np.ndarray, wh: tuple[int, int]) -> np.ndarray:
    """Fit ``img`` into a (w, h) frame keeping its aspect ratio, padded with grey."""
    w, h = wh
    s = min(w / img.shape[1], h / img.shape[0])
    small = cv2.resize(img, (max(int(img.shape[1] * s), 1), max(int(img.shape[0] * s), 1)),
                       interpolation=cv2.INTER_AREA)
    out = np.full((h, w, 3), 128, np.uint8)
    y0, x0 = (h - small.shape[0]) // 2, (w - small.shape[1]) // 2
    out[y0 : y0 + small.shape[0], x0 : x0 + small.shape[1]] = small
    return out


def outline(image_bgr: np.ndarray, mask: np.ndarray, colour=(0, 0, 255)) -> np.ndarray:
    """A copy of the photo in its own colours with the mask's outline drawn on it."""
    img = np.ascontiguousarray(image_bgr).copy()
    contours, _ = cv2.findContours(np.asarray(mask, np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(img, contours, -1, colour, max(1, img.shape[1] // 400), cv2.LINE_AA)
    return img


def contact_sheet(photos: Sequence[tuple[str, np.ndarray]], copies: int = 5, seed: int = 0,
                  config=None) -> np.ndarray:
    """One row per photo: the photo (true colours, mask outline), then ``copies`` augmented
    copies with their boxes. ``photos`` are ``(name, BGR image)`` pairs; each is segmented
    as a build would segment it."""
    from augment.pipeline import AugmentConfig, AugmentItem, augment_batch
    from augment.segment import segment

    cfg = config or AugmentConfig(rotation_deg=15, flip=True, scale_range=(0.8, 1.25))
    tiles = []
    for name, img in photos:
        res = segment(img)
        tiles.append(draw_box(_letterbox(outline(img, res.mask), cfg.wh), None, caption=f"{name} source"))
        for r in augment_batch([AugmentItem(name, img, res.mask, copies)], cfg, seed):
            b = r.params.get("blur_kernel", 0)
            tiles.append(draw_box(r.image, r.bbox, caption=f"#{r.copy_index} x{r.params['scale_factor']:.2f} blur {b}"))
    return sheet(tiles, copies + 1)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description="draw augmented copies of your own hand-view photos with their boxes "
                    "(the docs' example from the simulated world: scripts/augment_examples.py)")
    ap.add_argument("photos", nargs="+", help="photo files (JPEG/PNG), one row each")
    ap.add_argument("--out", required=True, help="PNG to write")
    ap.add_argument("--copies", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--shrink", type=float, default=1.0,
                    help="scale the sheet by this factor (noise compresses badly: < 1 = smaller file)")
    a = ap.parse_args(argv)
    photos = []
    for f in a.photos:
        img = cv2.imread(f, cv2.IMREAD_COLOR)
        if img is None:
            raise SystemExit(f"{f}: not an image OpenCV can read; pass JPEG or PNG photos")
        photos.append((Path(f).stem, img))
    write_sheet(contact_sheet(photos, a.copies, a.seed), a.out, a.shrink)
    print(a.out)
    return 0


def write_sheet(img: np.ndarray, out: str | Path, shrink: float = 1.0) -> None:
    if shrink != 1.0:
        img = cv2.resize(img, None, fx=shrink, fy=shrink, interpolation=cv2.INTER_AREA)
    if not cv2.imwrite(str(out), img):
        raise SystemExit(f"could not write {out}")


if __name__ == "__main__":
    raise SystemExit(main())

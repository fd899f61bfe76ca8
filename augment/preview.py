"""Contact sheets of augmented images with their boxes, for people to look at.

``python -m augment.preview --out docs/img/augment_examples.png`` draws the example in
docs/augment.md from the simulated world: each source photo, its mask outline, and a row
of augmented copies with their bounding boxes.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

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


def example_sheet(n_objects: int = 6, copies: int = 5, seed: int = 0) -> np.ndarray:
    """Source photo with mask outline, then ``copies`` augmented copies, per object."""
    from acquisition.sim.world import make_world, render_view
    from augment.masks import overlay
    from augment.pipeline import AugmentConfig, AugmentItem, augment_batch
    from augment.segment import segment

    cfg = AugmentConfig(rotation_deg=15, flip=True, scale_range=(0.8, 1.25))
    tiles = []
    for obj in make_world(n_objects, seed=seed):
        img, _ = render_view(obj, "h000_v000", "hand", seed=seed)
        res = segment(img)
        src = _letterbox(overlay(img, res.mask), cfg.wh)
        tiles.append(draw_box(src, None, caption=f"{obj.object_id} source"))
        for r in augment_batch([AugmentItem(obj.object_id, img, res.mask, copies)], cfg, seed):
            b = r.params.get("blur_kernel", 0)
            tiles.append(draw_box(r.image, r.bbox, caption=f"#{r.copy_index} x{r.params['scale_factor']:.2f} blur {b}"))
    return sheet(tiles, copies + 1)


def review_example(seed: int = 0) -> np.ndarray:
    """What ``export_for_review`` writes for a flagged photo: two objects in view."""
    from acquisition.sim.world import make_world, render_view
    from augment.masks import review_overlay
    from augment.segment import segment

    world = make_world(6, seed=seed)
    a, _ = render_view(world[3], "h000_v000", "hand", size=(800, 1200), seed=seed)
    b, _ = render_view(world[5], "h090_v000", "hand", size=(800, 1200), seed=seed + 1)
    img = np.ascontiguousarray(np.hstack([a, b]))
    vis = review_overlay(img, segment(img), scale=1.0, line_px=40, x_px=20, max_chars=90)
    return cv2.resize(vis, (800, 600), interpolation=cv2.INTER_AREA)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="draw example augmentations with their boxes")
    ap.add_argument("--out", default="docs/img/augment_examples.png")
    ap.add_argument("--objects", type=int, default=6)
    ap.add_argument("--copies", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--review-out", default=None, help="also draw a flagged-mask example here")
    ap.add_argument("--shrink", type=float, default=1.0,
                    help="scale the sheet by this factor (noise compresses badly: < 1 = smaller file)")
    a = ap.parse_args(argv)
    img = example_sheet(a.objects, a.copies, a.seed)
    if a.shrink != 1.0:
        img = cv2.resize(img, None, fx=a.shrink, fy=a.shrink, interpolation=cv2.INTER_AREA)
    if not cv2.imwrite(a.out, img):
        raise SystemExit(f"could not write {a.out}")
    print(a.out)
    if a.review_out:
        if not cv2.imwrite(a.review_out, review_example(a.seed)):
            raise SystemExit(f"could not write {a.review_out}")
        print(a.review_out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

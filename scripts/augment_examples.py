"""Draw docs/img/augment_examples.png and docs/img/mask_review.png from the simulated world.

    python scripts/augment_examples.py --out docs/img/augment_examples.png \
        --review-out docs/img/mask_review.png --shrink 0.66

A script, not part of ``augment``: it joins the acquisition simulator (the photos) with the
augmentation contact sheet, and the augment package never imports acquisition.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from acquisition.sim.world import make_world, render_view  # noqa: E402
from augment.masks import review_overlay  # noqa: E402
from augment.preview import contact_sheet, write_sheet  # noqa: E402
from augment.segment import segment  # noqa: E402


def example_photos(n_objects: int = 6, seed: int = 0) -> list[tuple[str, np.ndarray]]:
    """One hand-view photo of each simulated object (BGR, as a camera's JPEG decodes)."""
    return [(obj.object_id, render_view(obj, "h000_v000", "hand", seed=seed)[0])
            for obj in make_world(n_objects, seed=seed)]


def review_example(seed: int = 0) -> np.ndarray:
    """What ``export_for_review`` writes for a flagged photo: two objects in view."""
    world = make_world(6, seed=seed)
    a, _ = render_view(world[3], "h000_v000", "hand", size=(800, 1200), seed=seed)
    b, _ = render_view(world[5], "h090_v000", "hand", size=(800, 1200), seed=seed + 1)
    img = np.ascontiguousarray(np.hstack([a, b]))
    vis = review_overlay(img, segment(img), scale=1.0, line_px=40, x_px=20, max_chars=90)
    return cv2.resize(vis, (800, 600), interpolation=cv2.INTER_AREA)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/img/augment_examples.png")
    ap.add_argument("--objects", type=int, default=6)
    ap.add_argument("--copies", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--review-out", default=None, help="also draw a flagged-mask example here")
    ap.add_argument("--shrink", type=float, default=1.0)
    a = ap.parse_args(argv)
    write_sheet(contact_sheet(example_photos(a.objects, a.seed), a.copies, a.seed), a.out, a.shrink)
    print(a.out)
    if a.review_out:
        write_sheet(review_example(a.seed), a.review_out)
        print(a.review_out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

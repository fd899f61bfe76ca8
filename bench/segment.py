"""Benchmark: segmentation quality and speed on rendered 1600x1200 hand-view photos.

Prints, for graspkit's fast segmenter and for a full-resolution grey Otsu + morphology
baseline run on the same photos in the same run: median / 5th-percentile / minimum IoU
against the renderer's exact masks, median ms per photo (CPU time, one core), and the
speed ratio. Goals: median IoU >= 0.97 at <= 5 ms per photo.

    .venv/bin/python bench/segment.py           # 18 objects x 3 orientations x 2 seeds
    .venv/bin/python bench/segment.py --quick   # 6 objects
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

cv2.setNumThreads(1)

from acquisition.sim.world import make_world, render_view  # noqa: E402
from augment.segment import baseline_otsu, iou, segment  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="6 objects instead of 18")
    ap.add_argument("--reps", type=int, default=3, help="timing repetitions per photo")
    args = ap.parse_args()
    world = make_world(6 if args.quick else 18, seed=0)
    photos, render_ms = [], []
    render_view(world[0], "h000_v000", "hand", seed=99)  # warm the noise tiles
    for obj in world:
        for ori in obj.orientations:
            for seed in (0, 1):
                for view in ("eye", "hand"):
                    c0 = time.process_time()
                    img, mask = render_view(obj, ori, view, size=(1600, 1200), seed=seed)
                    render_ms.append((time.process_time() - c0) * 1000)
                photos.append((obj, ori, img, mask))  # the hand view
    print(f"{len(photos)} photos 1600x1200 ({sum(o.dark for o, *_ in photos)} of dark objects)",
          file=sys.stderr)

    methods = {
        "graspkit segment (1/4 res + edge refine)": lambda im: segment(im).mask,
        "baseline: full-res Otsu + morphology": baseline_otsu,
    }
    stats = {}
    flagged = sum(segment(im).report.flagged for _, _, im, _ in photos)
    for name, fn in methods.items():
        ious, ms = [], []
        for _, _, img, mask in photos:
            fn(img)
            best = np.inf
            for _ in range(args.reps):  # best of reps: least disturbed by other jobs
                c0 = time.process_time()
                pred = fn(img)
                best = min(best, time.process_time() - c0)
            ms.append(best * 1000)
            ious.append(iou(pred, mask))
        stats[name] = (np.array(ious), np.array(ms))
        worst = int(np.argmin(ious))
        stats[name + " worst"] = f"{photos[worst][0].object_id} {photos[worst][1]}"

    print("\nSegmentation of rendered hand views (1600x1200), one core (cv2 threads = 1)")
    print(f"{'method':42s} {'median IoU':>10s} {'p5 IoU':>7s} {'min IoU':>7s} "
          f"{'median ms':>9s} {'p95 ms':>7s}  worst photo")
    for name in methods:
        ious, ms = stats[name]
        print(f"{name:42s} {np.median(ious):10.4f} {np.percentile(ious, 5):7.3f} "
              f"{ious.min():7.3f} {np.median(ms):9.2f} {np.percentile(ms, 95):7.2f}  "
              f"{stats[name + ' worst']}")
    (fi, fm), (bi, bm) = (stats[n] for n in methods)
    print(f"\nspeed-up vs baseline: {np.median(bm) / np.median(fm):.1f}x; "
          f"median IoU difference: {np.median(fi) - np.median(bi):+.4f}")
    print(f"goal: median IoU >= 0.97 -> {'met' if np.median(fi) >= 0.97 else 'NOT met'}; "
          f"<= 5 ms per photo -> {'met' if np.median(fm) <= 5 else 'NOT met'}")
    print(f"photos flagged by the quality report (all are good photos): {flagged}")
    print(f"\nsimulated world: 1600x1200 render (eye and hand views), median "
          f"{np.median(render_ms):.1f} ms, p95 {np.percentile(render_ms, 95):.1f} ms "
          f"(goal well under 50 ms)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

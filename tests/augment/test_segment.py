"""Segmentation on rendered photos with exact ground truth, and the quality flags."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from acquisition.sim.world import make_world, render_view
from augment.segment import SegmentConfig, baseline_otsu, describe_mask, iou, segment


def test_iou_on_the_rendered_set(rendered):
    scores = {}
    for obj, ori, seed, img, mask in rendered:
        res = segment(img)
        scores[(obj.object_id, ori, seed)] = iou(res.mask, mask)
        assert not res.report.flagged, (obj.object_id, ori, res.report.reasons)
    values = np.array(list(scores.values()))
    assert np.median(values) >= 0.97, scores
    worst = min(scores, key=scores.get)
    assert values.min() >= 0.95, (worst, scores[worst])


def test_dark_objects_and_thin_handle(world):
    dark = [o for o in world if o.dark]
    assert {o.shape for o in dark} >= {"mug", "small_part"}
    for obj in dark:
        for ori in obj.orientations:
            img, mask = render_view(obj, ori, "hand", seed=7)
            assert iou(segment(img).mask, mask) >= 0.95, (obj.object_id, ori)
    mug = next(o for o in dark if o.shape == "mug")
    img, mask = render_view(mug, "h000_v000", "hand", seed=7)
    pred = segment(img).mask
    # the thin handle is found ...
    body_rows = np.nonzero(mask.any(axis=1))[0]
    assert pred.any(axis=1).sum() >= 0.97 * len(body_rows)
    # ... and the opening between handle and body stays background (not hole-filled)
    ff = mask.astype(np.uint8)
    cv2.floodFill(ff, np.zeros((mask.shape[0] + 2, mask.shape[1] + 2), np.uint8), (0, 0), 1)
    hole = ff == 0
    assert hole.sum() > 1000
    assert pred[hole].mean() < 0.05


def test_jpeg_compressed_photos(rendered):
    """Stills are stored as JPEG in the recordings: block artefacts must not matter."""
    scores = []
    for _, _, _, img, mask in rendered[::2]:
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 80])
        res = segment(cv2.imdecode(buf, cv2.IMREAD_COLOR))
        assert ok and not res.report.flagged
        scores.append(iou(res.mask, mask))
    assert np.median(scores) >= 0.97 and min(scores) >= 0.95


def test_small_holes_are_filled(photo):
    img, mask = photo
    img = img.copy()
    ys, xs = np.nonzero(mask)
    cy, cx = int(ys.mean()), int(xs.mean())
    img[cy - 6 : cy + 6, cx - 6 : cx + 6] = 5  # a dark speck (logo, dropout) on the object
    res = segment(img)
    assert res.mask[cy, cx]
    assert iou(res.mask, mask) > 0.97


def test_fast_path_matches_or_beats_the_full_resolution_baseline(rendered):
    fast = [iou(segment(img).mask, m) for _, _, _, img, m in rendered[::3]]
    base = [iou(baseline_otsu(img), m) for _, _, _, img, m in rendered[::3]]
    assert np.median(fast) >= np.median(base) - 0.005


def _reasons(img):
    return " | ".join(segment(img).report.reasons)


def test_flags_an_empty_photo():
    black = np.zeros((1200, 1600, 3), np.uint8)
    r = segment(black)
    assert r.report.flagged and "no object" in r.report.reasons[0]
    assert not r.mask.any()
    noise = np.clip(np.random.default_rng(0).normal(12, 3, (600, 800, 3)), 0, 255).astype(np.uint8)
    r = segment(noise)
    assert r.report.flagged
    assert "low contrast" in " ".join(r.report.reasons)


def test_flags_an_object_touching_the_border(photo):
    img, mask = photo
    xs = np.nonzero(mask.any(axis=0))[0]
    cut = np.ascontiguousarray(img[:, xs[len(xs) // 2] :])
    r = segment(cut)
    assert r.report.touches_border and r.report.flagged
    assert "border" in _reasons(cut)


def test_flags_two_objects():
    world = make_world(6)
    a, _ = render_view(world[3], "h000_v000", "hand", size=(800, 1200), seed=1)
    b, _ = render_view(world[4], "h000_v000", "hand", size=(800, 1200), seed=2)
    two = np.ascontiguousarray(np.hstack([a, b]))
    r = segment(two)
    assert r.report.n_large_components == 2 and r.report.flagged
    assert "2 large blobs" in _reasons(two)


def test_flags_a_second_darker_object():
    """A dark mug beside a bright ball falls below the ball's threshold: still flagged."""
    world = make_world(6)
    a, ma = render_view(world[3], "h000_v000", "hand", size=(800, 1200), seed=0)
    b, _ = render_view(world[5], "h090_v000", "hand", size=(800, 1200), seed=1)
    assert world[5].dark and not world[3].dark
    two = np.ascontiguousarray(np.hstack([a, b]))
    r = segment(two)
    assert iou(r.mask[:, :800], ma) > 0.95  # the ball is segmented ...
    assert r.report.flagged and r.report.n_large_components == 2  # ... and the mug noticed


def test_flags_low_contrast(photo):
    img, _ = photo
    rng = np.random.default_rng(3)
    dim = (img.astype(np.float32) - 12) * 0.07 + 12 + rng.normal(0, 3, img.shape)
    dim = np.clip(dim, 0, 255).astype(np.uint8)
    r = segment(dim)
    assert r.report.flagged
    assert r.report.intensity_gap < 20
    assert "low contrast" in " ".join(r.report.reasons)


def test_flags_a_bright_background(photo):
    img, _ = photo
    bright = cv2.add(img, np.full_like(img, 90))
    assert segment(bright).report.flagged


def test_report_values_for_a_good_photo(photo):
    img, mask = photo
    rep = segment(img).report
    assert rep.area_fraction == pytest.approx(mask.mean(), rel=0.05)
    assert not rep.touches_border and rep.n_large_components == 1
    assert rep.contrast > 10 and rep.intensity_gap > 50
    assert rep.to_dict()["flagged"] is False and rep.source == "auto"


def test_config_fixed_threshold_and_no_refine(photo):
    img, mask = photo
    coarse = segment(img, SegmentConfig(refine=False))
    fixed = segment(img, SegmentConfig(threshold=40))
    assert fixed.report.threshold == 40
    assert iou(fixed.mask, mask) > 0.95
    assert iou(segment(img).mask, mask) >= iou(coarse.mask, mask)


def test_describe_mask_is_not_flagged(photo):
    img, mask = photo
    rep = describe_mask(img, mask)
    assert rep.source == "override" and not rep.flagged
    assert rep.area_fraction == pytest.approx(mask.mean())


def test_rejects_non_images():
    with pytest.raises(ValueError, match="uint8"):
        segment(np.zeros((10, 10, 3), np.float32))
    with pytest.raises(ValueError):
        segment(np.zeros((0, 0, 3), np.uint8))


def test_brightest_channel_fast_path_is_exact():
    from augment.segment import _brightest_channel

    rng = np.random.default_rng(0)
    for shape in [(7, 9, 3), (30, 41, 3), (5, 5, 4), (6, 8)]:
        a = rng.integers(0, 256, shape, dtype=np.uint8)
        want = a if a.ndim == 2 else a[..., :3].max(axis=2)
        assert np.array_equal(_brightest_channel(a), want)
        view = a[1:-1, 2:-1]  # rows not contiguous with each other
        assert np.array_equal(_brightest_channel(view), want[1:-1, 2:-1])

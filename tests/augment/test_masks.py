"""Mask cache on disk, hand-made overrides, and the review export."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from augment.masks import (
    export_for_review,
    load_or_segment,
    override_path,
    read_mask_png,
    write_mask_png,
)
from augment.segment import SegmentConfig, iou, segment

IID = "S1--box_04--h000_v000--t000--hand"


def test_no_cache_is_plain_segmentation(photo):
    img, _ = photo
    r = load_or_segment(img, IID)
    assert np.array_equal(r.mask, segment(img).mask) and r.report.source == "auto"


def test_cache_round_trip(tmp_path, photo):
    img, mask = photo
    first = load_or_segment(img, IID, cache_dir=tmp_path)
    pngs = sorted(tmp_path.glob("*.png"))
    jsons = sorted(tmp_path.glob("*.json"))
    assert len(pngs) == 1 and len(jsons) == 1
    assert pngs[0].name.startswith(IID + "--")
    assert json.loads(jsons[0].read_text())["flagged"] is False
    second = load_or_segment(img, IID, cache_dir=tmp_path)
    assert second.report.source == "cache"
    assert np.array_equal(first.mask, second.mask)
    assert second.report.area_fraction == pytest.approx(first.report.area_fraction)
    assert iou(second.mask, mask) > 0.97


def test_cache_key_follows_content_and_settings(tmp_path, photo):
    img, _ = photo
    load_or_segment(img, IID, cache_dir=tmp_path)
    changed = img.copy()
    changed[0, 0] = 255 - changed[0, 0]  # same id, different pixels: never the old mask
    assert load_or_segment(changed, IID, cache_dir=tmp_path).report.source == "auto"
    assert load_or_segment(img, IID, tmp_path, config=SegmentConfig(morph_px=5)).report.source == "auto"
    assert len(list(tmp_path.glob("*.png"))) == 3


def test_flagged_report_survives_the_cache(tmp_path):
    black = np.zeros((300, 400, 3), np.uint8)
    load_or_segment(black, "empty", cache_dir=tmp_path)
    again = load_or_segment(black, "empty", cache_dir=tmp_path)
    assert again.report.source == "cache" and again.report.flagged
    assert "no object" in again.report.reasons[0]


def test_corrupt_cache_entry_is_rebuilt(tmp_path, photo):
    img, _ = photo
    load_or_segment(img, IID, cache_dir=tmp_path)
    png = next(tmp_path.glob("*.png"))
    png.write_bytes(b"not a png")
    r = load_or_segment(img, IID, cache_dir=tmp_path)
    assert r.report.source == "auto"
    assert read_mask_png(png).shape == img.shape[:2]  # rewritten


def test_hand_made_override_wins(tmp_path, photo):
    img, mask = photo
    hand = np.zeros_like(mask)
    hand[100:300, 200:600] = True
    write_mask_png(override_path(tmp_path / "over", IID), hand)
    r = load_or_segment(img, IID, cache_dir=tmp_path / "cache", override_dir=tmp_path / "over")
    assert np.array_equal(r.mask, hand)
    assert r.report.source == "override" and not r.report.flagged
    assert "hand-made" in r.report.reasons[0]
    assert not (tmp_path / "cache").exists()  # nothing segmented, nothing cached
    other = load_or_segment(img, "another-id", override_dir=tmp_path / "over")
    assert other.report.source == "auto"


def test_override_of_the_wrong_size_is_refused(tmp_path, photo):
    img, _ = photo
    write_mask_png(override_path(tmp_path, IID), np.ones((10, 10), bool))
    with pytest.raises(ValueError, match="full-size photo"):
        load_or_segment(img, IID, override_dir=tmp_path)


def test_override_may_be_an_rgba_png(tmp_path, photo):
    img, _ = photo
    rgba = np.zeros(img.shape[:2] + (4,), np.uint8)
    rgba[50:80, 60:90, 3] = 255
    cv2.imwrite(str(override_path(tmp_path, IID)), rgba)
    r = load_or_segment(img, IID, override_dir=tmp_path)
    assert r.mask.sum() == 30 * 30


def test_review_export_then_override(tmp_path, photo):
    img, mask = photo
    res = segment(img)
    mask_p, over_p = export_for_review(img, res, IID, tmp_path / "review")
    assert np.array_equal(read_mask_png(mask_p), res.mask)
    vis = cv2.imread(str(over_p))
    assert vis.shape == img.shape and not np.array_equal(vis, img)
    # the reviewer "fixes" it (here: accepts it) by copying into the override folder
    (tmp_path / "over").mkdir()
    (tmp_path / "over" / mask_p.name).write_bytes(mask_p.read_bytes())
    r = load_or_segment(img, IID, override_dir=tmp_path / "over")
    assert r.report.source == "override" and np.array_equal(r.mask, res.mask)


def test_unsafe_ids_are_sanitised(tmp_path, photo):
    img, _ = photo
    load_or_segment(img, "a/b c", cache_dir=tmp_path)
    assert next(tmp_path.glob("*.png")).name.startswith("a_b_c--")
    with pytest.raises(ValueError):
        load_or_segment(img, "", cache_dir=tmp_path)

"""Contact sheets: boxes drawn on the right pixels, grids of the right size."""

from __future__ import annotations

import numpy as np
import pytest

from augment.preview import _letterbox, contact_sheet, draw_box, main, sheet


def test_draw_box_uses_exclusive_max():
    img = np.zeros((20, 30, 3), np.uint8)
    out = draw_box(img, (5, 4, 15, 10))
    assert out[4, 5].any() and out[9, 14].any()  # last pixel inside the box is drawn
    assert not out[10, 15].any() and not out[4, 15].any()  # x_max / y_max are outside
    assert not img.any()  # the input is not modified


def test_sheet_layout():
    tiles = [np.full((10, 12, 3), i, np.uint8) for i in range(5)]
    s = sheet(tiles, cols=3, gap=2)
    assert s.shape == (2 * 10 + 2, 3 * 12 + 4, 3)
    assert (s[0:10, 14:26] == 1).all() and (s[12:22, 14:26] == 4).all()
    with pytest.raises(ValueError):
        sheet([], 3)


def test_source_tiles_keep_the_photos_own_colours(photo):
    """The contact sheet's first tile is the photo as it is (only the outline drawn on it):
    a tint over the object made the docs' sources look red/blue-swapped."""
    import cv2

    img, mask = photo
    tile = contact_sheet([("box", img)], copies=1)[:224, :224]
    small = _letterbox(img, (224, 224))
    m3 = np.repeat(mask[..., None].astype(np.uint8) * 255, 3, axis=2)
    inner = cv2.erode(_letterbox(m3, (224, 224))[..., 0], np.ones((9, 9), np.uint8)) > 0
    inner[:16] = False  # the caption
    assert inner.sum() > 200
    diff = np.abs(tile[inner].astype(int) - small[inner].astype(int)).max(axis=1)
    assert np.median(diff) == 0 and (diff > 8).mean() < 0.02
    # the copies are composited from the same colours: the box's mean hue is kept
    assert np.argmax(tile[inner].mean(axis=0)) == np.argmax(img[mask].mean(axis=0))


def test_contact_sheet_and_cli(tmp_path, photo):
    import cv2

    img, _ = photo
    sheet_img = contact_sheet([("a", img), ("b", img)], copies=2)
    assert sheet_img.shape == (2 * 224 + 2, 3 * 224 + 4, 3)
    f = tmp_path / "p.jpg"
    cv2.imwrite(str(f), img)
    out = tmp_path / "ex.png"
    assert main([str(f), "--out", str(out), "--copies", "1", "--shrink", "0.5"]) == 0
    assert out.stat().st_size > 1000
    (tmp_path / "bad.jpg").write_bytes(b"not a jpeg")
    with pytest.raises(SystemExit, match="bad.jpg: not an image"):
        main([str(tmp_path / "bad.jpg"), "--out", str(out)])


def test_the_docs_example_script_draws_from_the_simulated_world(tmp_path):
    import runpy
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "scripts" / "augment_examples.py"
    argv = sys.argv
    sys.argv = [str(script), "--out", str(tmp_path / "ex.png"), "--objects", "1", "--copies", "1",
                "--review-out", str(tmp_path / "rev.png")]
    try:
        with pytest.raises(SystemExit) as exc:
            runpy.run_path(str(script), run_name="__main__")
    finally:
        sys.argv = argv
    assert exc.value.code == 0
    assert (tmp_path / "ex.png").stat().st_size > 1000 and (tmp_path / "rev.png").stat().st_size > 1000

"""Contact sheets: boxes drawn on the right pixels, grids of the right size."""

from __future__ import annotations

import numpy as np
import pytest

from augment.preview import draw_box, example_sheet, main, sheet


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


def test_example_sheet_and_cli(tmp_path):
    img = example_sheet(n_objects=2, copies=2)
    assert img.shape == (2 * 224 + 2, 3 * 224 + 4, 3)
    out = tmp_path / "ex.png"
    assert main(["--out", str(out), "--objects", "1", "--copies", "1", "--shrink", "0.5"]) == 0
    assert out.stat().st_size > 1000

"""The simulated world: determinism, geometry of the views, and the true preferences."""

from __future__ import annotations

import numpy as np
import pytest

from acquisition.sim.world import (
    SHAPES,
    SimObject,
    make_world,
    parse_orientation,
    render_view,
    true_log_worths,
)
from dataset.taxonomy import DEFAULT_TAXONOMY, Taxonomy


def test_make_world_is_deterministic_and_cycles_shapes():
    a, b = make_world(12, seed=5), make_world(12, seed=5)
    assert a == b
    assert make_world(12, seed=6) != a
    assert [o.shape for o in a[:6]] == list(SHAPES)
    assert len({o.object_id for o in a}) == 12
    assert any(o.dark for o in a) and not all(o.dark for o in a)
    assert all(o.orientations == ("h000_v000", "h090_v000", "h000_v090") for o in a)
    assert isinstance(a[0], SimObject)


def test_six_objects_cover_every_grasp_as_a_first_choice(world):
    firsts = {
        DEFAULT_TAXONOMY.ids[int(np.argmax(true_log_worths(o, ori)))]
        for o in world
        for ori in o.orientations
    }
    assert firsts == set(DEFAULT_TAXONOMY.ids)


@pytest.mark.parametrize(
    ("shape", "orientation", "best"),
    [
        ("cylinder", "h000_v000", "medium_wrap"),
        ("cylinder", "h090_v000", "medium_wrap"),
        ("plate", "h000_v000", "parallel_extension"),
        ("plate", "h000_v090", "open_palm"),
        ("small_part", "h090_v000", "palmar_pinch"),
        ("sphere", "h000_v000", "power_sphere"),
        ("box", "h000_v000", "open_palm"),
    ],
)
def test_true_preference_follows_the_shape(world, shape, orientation, best):
    obj = next(o for o in world if o.shape == shape)
    s = true_log_worths(obj, orientation)
    assert s.shape == (5,)
    assert abs(s.mean()) < 1e-9
    assert DEFAULT_TAXONOMY.ids[int(np.argmax(s))] == best


def test_log_worths_for_a_custom_taxonomy(world):
    tax = Taxonomy.from_ids(["power_sphere", "lateral_pinch", "medium_wrap"])
    s = true_log_worths(world[0], "h000_v000", tax)
    assert s.shape == (3,)
    assert int(np.argmin(s)) == 1  # the grasp the world does not know is least preferred
    assert s[2] > s[0]  # a long cylinder from the side: wrap before sphere


def test_orientation_parsing():
    assert parse_orientation("h090_v045") == (90.0, 45.0)
    with pytest.raises(ValueError, match="hHHH_vVVV"):
        parse_orientation("rotated")


def test_render_is_deterministic_and_seeded(world):
    a, ma = render_view(world[0], "h000_v000", "hand", size=(320, 240), seed=1)
    b, mb = render_view(world[0], "h000_v000", "hand", size=(320, 240), seed=1)
    c, _ = render_view(world[0], "h000_v000", "hand", size=(320, 240), seed=2)
    assert a.shape == (240, 320, 3) and a.dtype == np.uint8
    assert ma.shape == (240, 320) and ma.dtype == bool
    assert np.array_equal(a, b) and np.array_equal(ma, mb)
    assert not np.array_equal(a, c)


def test_views_differ_hand_is_close_eye_is_far(world):
    for obj in world:
        _, hand = render_view(obj, "h000_v000", "hand", size=(400, 300))
        eye_img, eye = render_view(obj, "h000_v000", "eye", size=(400, 300))
        assert hand.sum() > 2.5 * eye.sum() > 0
        # the eye view shows the table: its lower part is brighter than the curtain above
        assert eye_img[-40:].mean() > eye_img[:40].mean() + 10


def test_object_inside_frame_and_brighter_than_curtain(rendered):
    for obj, ori, _, img, mask in rendered:
        assert mask.any(), (obj.object_id, ori)
        assert not (mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any())
        bright, m = img[::3, ::3].max(axis=2), mask[::3, ::3]
        inside, outside = bright[m].mean(), bright[~m].mean()
        assert outside < 30  # a black curtain
        assert inside > outside + (20 if obj.dark else 60), (obj.object_id, ori)


def test_mug_handle_leaves_a_hole(world):
    import cv2

    mug = next(o for o in world if o.shape == "mug")
    _, mask = render_view(mug, "h000_v000", "hand")
    filled = mask.astype(np.uint8)
    ff = filled.copy()
    cv2.floodFill(ff, np.zeros((mask.shape[0] + 2, mask.shape[1] + 2), np.uint8), (0, 0), 1)
    hole = ff == 0
    assert hole.sum() > 0.03 * mask.sum()


def test_bad_arguments(world):
    with pytest.raises(ValueError, match="view"):
        render_view(world[0], "h000_v000", "side")
    with pytest.raises(ValueError, match="16x16"):
        render_view(world[0], "h000_v000", "hand", size=(8, 8))
    with pytest.raises(ValueError):
        make_world(-1)

"""Fixtures shared by more than one package's tests."""

from __future__ import annotations

import pytest

from acquisition.sim.world import make_world, render_view


@pytest.fixture(scope="session")
def world():
    """Six simulated objects, one of each shape (augment's photos, acquisition.sim's tests)."""
    return make_world(6, seed=0)


@pytest.fixture(scope="session")
def rendered(world):
    """Hand views (1600x1200) of every shape and orientation, two lighting seeds each.

    Includes dark objects (the small part and the mug with its thin handle) on an
    unevenly lit, noisy black curtain.
    """
    out = []
    for obj in world:
        for ori in obj.orientations:
            for seed in (0, 1):
                img, mask = render_view(obj, ori, "hand", seed=seed)
                out.append((obj, ori, seed, img, mask))
    return out

"""Fixtures: photos of the simulated world with their exact ground-truth masks."""

from __future__ import annotations

import numpy as np
import pytest

from acquisition.sim.world import make_world, render_view


@pytest.fixture(scope="session")
def world():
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


@pytest.fixture(scope="session")
def photo(world):
    """One hand-view photo of a box and its true mask."""
    return render_view(world[4], "h000_v000", "hand", seed=3)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)

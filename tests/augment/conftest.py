"""Fixtures: photos of the simulated world (``world`` and ``rendered`` are in tests/conftest.py) with their exact
ground-truth masks."""

from __future__ import annotations

import numpy as np
import pytest

from acquisition.sim.world import render_view


@pytest.fixture(scope="session")
def photo(world):
    """One hand-view photo of a box and its true mask."""
    return render_view(world[4], "h000_v000", "hand", seed=3)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)

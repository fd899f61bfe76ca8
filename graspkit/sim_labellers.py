"""Simulated labellers for the demo: people who look at a photo and rank grasps.

Each labeller has a personal bias (some favour power grasps, some pinches), a noise level
(how carefully they look) and draws their ranking from a Plackett-Luce model around the
object's true log-worths: ``PL(sharpness * (truth + bias))``. So the demo's labels carry
the disagreement real labellers show, and the right answer is known.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dataset.plackett_luce import sample


@dataclass(frozen=True)
class SimLabeller:
    name: str
    bias: np.ndarray  # (n,) added to the true log-worths
    sharpness: float  # > 1: more consistent, < 1: noisier

    def rank(self, true_log_worths: np.ndarray, rng: np.random.Generator) -> list[int]:
        scores = self.sharpness * (np.asarray(true_log_worths, dtype=float) + self.bias)
        return sample(scores, rng=rng).tolist()


def make_labellers(count: int, n_grasps: int, seed: int = 0) -> list[SimLabeller]:
    rng = np.random.default_rng([seed, 1117])
    out = []
    for i in range(count):
        bias = rng.normal(scale=0.35, size=n_grasps)
        sharpness = float(rng.uniform(0.8, 1.6))
        out.append(SimLabeller(f"labeller_{i + 1:02d}", bias - bias.mean(), sharpness))
    return out

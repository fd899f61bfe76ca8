"""Agreement between labellers: first choices, consensus rankings, Kendall's W, and how
well each labeller agrees with the others (the ceiling a model's accuracy is measured
against).

Apart from :mod:`dataset.ranking` because the Plackett-Luce consensus needs
:mod:`dataset.plackett_luce`, which itself builds on the ranking basics; kept together
they formed an import cycle.
"""

from __future__ import annotations

import math

import numpy as np

from .plackett_luce import fit
from .ranking import average_overlap, kendall_tau, positions, ranking_from_scores, validate_rankings


def first_choice_counts(rankings, n: int) -> np.ndarray:
    r = np.asarray(rankings, dtype=np.int64).reshape(-1, n)
    return np.bincount(r[:, 0], minlength=n)


def plurality_top1(rankings, n: int) -> int:
    """The grasp most labellers put first (ties: the one with the best mean position)."""
    r = np.asarray(rankings, dtype=np.int64).reshape(-1, n)
    counts = first_choice_counts(r, n)
    mean_pos = positions(r).mean(axis=0)
    order = sorted(range(n), key=lambda g: (-counts[g], mean_pos[g], g))
    return order[0]


def consensus_ranking(rankings, n: int | None = None, method: str = "borda") -> np.ndarray:
    """One ranking summarising several labellers' rankings of the same image.

    ``borda`` orders by mean position (a Kemeny approximation, exact in expectation for
    PL data); ties go to the grasp chosen first more often, then lower index.
    ``pl`` orders by the maximum-likelihood Plackett-Luce worths (:func:`dataset.plackett_luce.fit`).
    """
    r = np.atleast_2d(np.asarray(rankings, dtype=np.int64))
    if r.size == 0:
        raise ValueError("consensus of zero rankings is undefined; give at least one ranking")
    n = int(n or r.shape[-1])
    validate_rankings(r, n, allow_partial=True)
    if method == "borda":
        mean_pos = positions(r).mean(axis=0)
        counts = first_choice_counts(r, n)
        return np.array(sorted(range(n), key=lambda g: (mean_pos[g], -counts[g], g)), dtype=np.int64)
    if method == "pl":
        return ranking_from_scores(fit(r, n))
    raise ValueError(f"unknown consensus method {method!r}; use 'borda' or 'pl'")


def kendalls_w(rankings) -> float:
    """Kendall's coefficient of concordance W for m raters ranking the same n items (no ties).

    1 = all labellers agree exactly, 0 = no agreement beyond chance. Undefined (nan) for
    fewer than two raters.
    """
    r = np.atleast_2d(np.asarray(rankings, dtype=np.int64))
    m, n = r.shape
    if m < 2 or n < 2:
        return math.nan
    ranks = positions(r) + 1  # 1..n
    R = ranks.sum(axis=0)
    S = float(np.sum((R - R.mean()) ** 2))
    return 12.0 * S / (m**2 * (n**3 - n))


def leave_one_out_tau(rankings) -> np.ndarray:
    """Kendall tau of each labeller against the Borda consensus of the others."""
    r = np.atleast_2d(np.asarray(rankings, dtype=np.int64))
    m, n = r.shape
    out = np.full(m, np.nan)
    if m < 2:
        return out
    for i in range(m):
        others = np.delete(r, i, axis=0)
        out[i] = kendall_tau(r[i], consensus_ranking(others, n))
    return out


def labeller_ceiling_ao(rankings) -> float:
    """Mean AO of each labeller against the consensus of the others: the labellers' ceiling."""
    r = np.atleast_2d(np.asarray(rankings, dtype=np.int64))
    m, n = r.shape
    if m < 2:
        return math.nan
    vals = [average_overlap(r[i], consensus_ranking(np.delete(r, i, axis=0), n)) for i in range(m)]
    return float(np.mean(vals))

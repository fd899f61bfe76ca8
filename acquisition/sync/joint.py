"""A stream's hidden runs placed by a second stream of the same device (the EMG's by its IMU).

Inside a delivery (receipts closer than ``clump_s``: a stall's backlog) the EMG's receipt
times say nothing about which packet is which, and its characteristic fixes each gap's lost
count only modulo four: where a hidden run of four (eight, twelve) sits is not in the EMG's
own receipts (:func:`acquisition.sync.numbering.centre_hidden_runs` puts it in the middle).
The IMU is sampled on the same crystal and queued in the same FIFO, so its packets arrive in
sampling order among the EMG's: IMU packet ``k`` after EMG ``2k - 1`` and before ``2k``
(``ratio`` 2, :func:`acquisition.sync.order.order_fit`). An EMG numbering with the run in the
wrong gap puts every IMU packet between the two gaps two IMU periods away from where its
neighbours say, which no IMU numbering can follow without claiming losses it did not have.

So for every delivery hiding some quanta, each spread of them over its gaps is a hypothesis,
scored by its own loss costs (the numbering's, so a hidden four beside a single loss may still
be a run of five) plus the cheapest numbering of the IMU packets received inside the delivery
under the order bounds that spread implies, between the IMU indices of the packets just
before and after (which arrived in time, outside the delivery). The cheapest hypothesis wins;
on a tie the path's own spread stays. Stalls seed 0: one 0.5 s backlog where the EMG's run was
in the wrong gap (6 EMG packets off) and 13 IMU packets followed it one slot off.

Pure arithmetic on arrays.
"""

from __future__ import annotations

from itertools import combinations_with_replacement
from math import comb

import numpy as np

from .numbering import DEFAULT_COSTS, NumberingCosts, loss_cost
from .order import order_fit, ref_brackets


def clumps(t_ns, clump_ns: float) -> list[tuple[int, int]]:
    """``(first, last)`` positions (inclusive) of every run of receipts closer than ``clump_ns``."""
    t = np.asarray(t_ns, dtype=np.int64)
    if t.size < 2:
        return []
    close = np.diff(t) < clump_ns
    out, k = [], 0
    while k < close.size:
        if not close[k]:
            k += 1
            continue
        e = k
        while e < close.size and close[e]:
            e += 1
        out.append((k, e))
        k = e
    return out


def partner_cost(lo: np.ndarray, hi: np.ndarray, k_before: int, k_after: int,
                 costs: NumberingCosts = DEFAULT_COSTS) -> float:
    """The cheapest increasing numbering of ``len(lo)`` packets strictly between indices
    ``k_before`` and ``k_after``: order cost (``order_weight`` per period outside each packet's
    ``[lo, hi]``) plus the loss costs of its gaps (a small Viterbi over how many were lost
    before each packet)."""
    n = lo.size
    lost = k_after - k_before - 1 - n
    if n == 0:
        return float(loss_cost(np.array([lost]), costs)[0]) if lost >= 0 else np.inf
    if lost < 0:
        return np.inf
    o = np.arange(lost + 1)
    step = loss_cost(o[None, :] - o[:, None], costs)  # step[i, j]: from offset i to j (inf if j < i)

    def outside(j: int) -> np.ndarray:
        k = (k_before + 1 + j + o).astype(np.float64)
        return costs.order_weight * (np.maximum(lo[j] - k, 0.0) + np.maximum(k - hi[j], 0.0))

    cost = loss_cost(o, costs) + outside(0)
    for j in range(1, n):
        cost = np.min(cost[:, None] + step, axis=0) + outside(j)
    return float(np.min(cost + loss_cost(lost - o, costs)))


def spread_by_partner(idx, t_ns, seg, partner_t_ns, partner_idx, ratio: int = 2, modulus: int = 4,
                      costs: NumberingCosts = DEFAULT_COSTS, max_hidden: int = 3,
                      max_spreads: int = 6000) -> np.ndarray:
    """``idx`` (a numbering of a phase stream, arrival order) with the hidden quanta of each
    delivery spread as its partner stream's arrival order says best (module doc).

    ``partner_t_ns``/``partner_idx``: the partner's receipts and a numbering of them (its own,
    from its receipt times: only the indices of the packets just outside each delivery are
    trusted). Deliveries hiding more than ``max_hidden`` quanta, or with more than
    ``max_spreads`` ways to spread them, keep their indices."""
    out = np.asarray(idx, dtype=np.int64).copy()
    t = np.asarray(t_ns, dtype=np.int64)
    seg = np.asarray(seg)
    pt = np.asarray(partner_t_ns, dtype=np.int64)
    pk = np.asarray(partner_idx, dtype=np.int64)
    if out.size < 3 or pt.size < 8:
        return out
    before, after = ref_brackets(pt, t, out)
    c, slack = order_fit(pk, before, after, ratio)
    if not np.isfinite(slack):
        return out
    for a, b in clumps(t, costs.clump_s * 1e9):
        if seg[a] != seg[b]:
            continue
        d = np.diff(out[a:b + 1]) - 1
        hidden = int((d // modulus).sum())
        gaps = d.size
        if hidden == 0 or hidden > max_hidden or comb(gaps + hidden - 1, hidden) > max_spreads:
            continue
        inside = np.flatnonzero((pt > t[a]) & (pt < t[b]))
        if inside.size == 0 or inside[0] == 0 or inside[-1] + 1 >= pt.size:
            continue
        k_before, k_after = int(pk[inside[0] - 1]), int(pk[inside[-1] + 1])
        # each partner packet's EMG neighbours, as positions in this delivery (strictly before / after)
        pos_b = np.searchsorted(t, pt[inside], side="left") - 1 - a
        pos_a = np.searchsorted(t, pt[inside], side="right") - a
        if pos_b.min() < 0 or pos_a.max() > gaps:
            continue
        rho = d % modulus
        best, best_cost, current = None, np.inf, None
        for spread in combinations_with_replacement(range(gaps), hidden):
            m = np.bincount(np.asarray(spread, dtype=np.int64), minlength=gaps)
            nd = rho + modulus * m
            e = out[a] + np.concatenate([[0], np.cumsum(nd + 1)])
            lo = (e[pos_b] + 1 - slack - c) / ratio
            hi = (e[pos_a] + slack - c) / ratio
            cost = float(loss_cost(nd, costs).sum()) + partner_cost(lo, hi, k_before, k_after, costs)
            if np.array_equal(nd, d):
                current = cost
            if cost < best_cost - 1e-9:
                best, best_cost = e, cost
        if best is not None and current is not None and best_cost < current - 1e-9:
            out[a:b + 1] = best
    return out

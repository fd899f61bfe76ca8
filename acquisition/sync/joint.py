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

import numpy as np

from .numbering import DEFAULT_COSTS, NumberingCosts, deliveries, loss_cost
from .order import order_fit, ref_brackets


def _best_spread(rho: np.ndarray, hidden: int, base_b: np.ndarray, at_gap: list[list[int]], lo_off: float,
                 hi_off: float, k_before: int, k_after: int, n_in: int, ratio: int, modulus: int,
                 costs: NumberingCosts, fixed: np.ndarray | None = None) -> tuple[float, np.ndarray | None]:
    """The cheapest spread of ``hidden`` quanta over the delivery's gaps, with the partner's
    numbering, as one Viterbi over the gaps in order. State: (quanta placed so far ``q``,
    partner packets lost so far ``o``). At gap ``g`` the spread adds ``m`` quanta (its loss
    cost), then the partner packets that arrived in that gap are numbered: their EMG
    neighbours' indices are ``base_b[g] + modulus * q`` and that plus ``1 + rho[g] + modulus * m``.
    ``fixed``: the cost of that one spread. Returns (cost, quanta per gap)."""
    L = k_after - k_before - 1 - n_in
    if L < 0:
        return np.inf, None
    H, G = hidden, rho.size
    o = np.arange(L + 1)
    step = loss_cost(o[None, :] - o[:, None], costs)  # o -> o' (inf when o' < o)
    V = np.full((H + 1, L + 1), np.inf)
    V[0, 0] = 0.0
    back = []
    j_seen = 0
    for g in range(G):
        W = np.full((H + 1, L + 1), np.inf)
        bq = np.zeros((H + 1, L + 1), dtype=np.int64)  # the (q, o) each state came from
        bo = np.zeros((H + 1, L + 1), dtype=np.int64)
        for q in range(H + 1):
            if not np.isfinite(V[q]).any():
                continue
            for m in range(H - q + 1):
                if fixed is not None and m != fixed[g]:
                    continue
                ce = float(loss_cost(np.array([rho[g] + modulus * m]), costs)[0])
                cur = V[q] + ce
                orig = o.copy()
                e_b = base_b[g] + modulus * q
                e_a = e_b + 1 + rho[g] + modulus * m
                lo, hi = (e_b + lo_off) / ratio, (e_a + hi_off) / ratio
                for j in at_gap[g]:
                    k = (k_before + 1 + j + o).astype(np.float64)
                    out = costs.order_weight * (np.maximum(lo - k, 0.0) + np.maximum(k - hi, 0.0))
                    tot = cur[:, None] + step
                    arg = np.argmin(tot, axis=0)
                    cur = tot[arg, o] + out
                    orig = orig[arg]
                better = cur < W[q + m]
                W[q + m] = np.where(better, cur, W[q + m])
                bq[q + m] = np.where(better, q, bq[q + m])
                bo[q + m] = np.where(better, orig, bo[q + m])
        j_seen += len(at_gap[g])
        V = W
        back.append((bq, bo))
    if j_seen != n_in:
        return np.inf, None
    end = V[H] + loss_cost(L - o, costs)
    ob = int(np.argmin(end))
    if not np.isfinite(end[ob]):
        return np.inf, None
    m = np.zeros(G, dtype=np.int64)
    q, ov = H, ob
    for g in range(G - 1, -1, -1):
        bq, bo = back[g]
        qp, ov = int(bq[q, ov]), int(bo[q, ov])
        m[g] = q - qp
        q = qp
    return float(end[ob]), m


def spread_by_partner(idx, t_ns, seg, partner_t_ns, partner_idx, ratio: int = 2, modulus: int = 4,
                      costs: NumberingCosts = DEFAULT_COSTS, max_hidden: int = 6) -> np.ndarray:
    """``idx`` (a numbering of a phase stream, arrival order) with the hidden quanta of each
    delivery spread as its partner stream's arrival order says best (module doc).

    ``partner_t_ns``/``partner_idx``: the partner's receipts and a numbering of them (its own,
    from its receipt times: only the indices of the packets just outside each delivery are
    trusted). Deliveries hiding more than ``max_hidden`` quanta keep their indices."""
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
    for a, b in deliveries(t, costs.clump_s * 1e9):
        if seg[a] != seg[b]:
            continue
        d = np.diff(out[a:b + 1]) - 1
        hidden = int((d // modulus).sum())
        gaps = d.size
        if hidden == 0 or hidden > max_hidden:
            continue
        inside = np.flatnonzero((pt > t[a]) & (pt < t[b]))
        if inside.size == 0 or inside[0] == 0 or inside[-1] + 1 >= pt.size:
            continue
        k_before, k_after = int(pk[inside[0] - 1]), int(pk[inside[-1] + 1])
        # the gap each partner packet arrived in: after EMG packet a + g, before a + g + 1
        at = np.searchsorted(t, pt[inside], side="left") - 1 - a
        if at.min() < 0 or at.max() >= gaps or (np.searchsorted(t, pt[inside], side="right") - a - 1 != at).any():
            continue  # a partner receipt tied with one of this stream's: no order there
        at_gap: list[list[int]] = [[] for _ in range(gaps)]
        for j, g in enumerate(at.tolist()):
            at_gap[g].append(j)
        rho = d % modulus
        base_b = out[a] + np.arange(gaps) + np.concatenate([[0], np.cumsum(rho)[:-1]])
        args = (rho, hidden, base_b, at_gap, 1 - slack - c, slack - c, k_before, k_after, inside.size,
                ratio, modulus, costs)
        now, _ = _best_spread(*args, fixed=d // modulus)
        best, m = _best_spread(*args)
        if m is not None and best < now - 1e-9:
            out[a + 1:b + 1] = out[a] + np.cumsum(rho + modulus * m + 1)
    return out

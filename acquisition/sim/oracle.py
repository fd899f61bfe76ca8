"""What any numbering of a counter-less stream could get right: an upper bound from the truth.

A MYO stream's packets carry no index. Inside a *delivery* -- packets received less than
``clump_ns`` apart, i.e. released together: the backlog of a host stall (20 us apart) or
one connection event -- the receipt times say nothing about which packet is which (they
are the release time plus a spacing that does not depend on the packets), so where a lost
run sits among a delivery's packets cannot be seen in time. For EMG the characteristic
still fixes every run whose length is not a multiple of four (moving it would change the
phase of the packets it passes); a run of 4, 8 or 12 can sit in any gap of the delivery.
For the IMU any run can.

:func:`oracle_on_index` is the expected fraction of packets on their true index reached
by the best possible numbering, given *more* than the host observes (so it is a true upper
bound on what the host's observations allow, in expectation):

* the true index of the first and of the last packet of every delivery (so the number of
  packets lost inside it, and everything outside deliveries, is known exactly);
* the lengths, in order, of the lost runs inside every delivery, and which of them are
  pinned by phase (EMG runs of a length not divisible by 4).

Unknown is only which gaps of the delivery the movable runs sit in. Under the simulator's
loss model (independent losses, Markov runs, bursts starting uniformly) every order-keeping
placement of those runs into distinct free gaps (not a pinned run's gap: that would be a
different pattern of run lengths) has the same prior probability, and, the release being
one, gives the same receipt times: the posterior is uniform over the placements. Indices of
packets ahead of a run only ever go *down* when it moves later and stay at or below the
delivery's last index when it moves earlier, so every placement is causal (no packet is
numbered as ready after it was released). With ``A`` free gaps before packet ``j`` and
``B`` from it on, ``R`` movable runs, the probability that ``q`` of them lie before ``j``
(which fixes ``j``'s index) is ``C(A, q) C(B, R - q) / C(A + B, R)``; no numbering can be
right on ``j`` more often than ``max_q`` of that. The bound is the sum of these maxima
(1 for every packet not inside a delivery with a movable run) over the number of packets.

It is an expectation: on a short trace a numbering may beat it by luck. It counts only
ambiguity inside deliveries: the quantised connection events' jitter, heavy-tailed
latency, and misplaced lines are all taken as resolvable, so the bound may be loose
there. It is for a numbering from the stream's own receipts: for the IMU the arrival order
interleaved with the EMG's (whose indices the phase mostly fixes) carries more.

:func:`imu_swap_bound` is a second upper bound for the IMU, one that holds for a numbering
from *both* streams' receipts and needs no model of what is ambiguous: the *swap test*.
For every isolated single lost IMU packet ``L`` (packets ``L-2``, ``L-1``, ``L+1``, ``L+2``
received, ``L`` at least 3 from either end) the same run is simulated again with the loss
moved one slot either way (``simulate_myo(..., imu_lost=)``: every random draw the same).
If the host receives exactly the same thing -- the same EMG receipt times (so the same
characteristics: the EMG losses are unchanged) and the same IMU receipt times -- no method
can tell the worlds apart: packet contents are taken to say nothing about the index (on
the device they are motion; the simulator's test waves are not used by any numbering).
The worlds are equally likely: moving an isolated loss keeps the loss chain's transitions
(one 0 -> 1, one 1 -> 0), so the two masks are as probable (with ``loss_burst`` runs at
least two long, as by default, an isolated loss is the chain's), and the draws after the
mask do not depend on it. With ``k`` such worlds (the true one and the ``k - 1`` moves that
look the same), the received packets next to the loss have other indices in each, and the
best numbering gets ``(k - 1) / k`` packets wrong in expectation (``k = 2``: 1/2; ``k = 3``:
2/3, guessing the middle). The bound is ``1 - sum((k - 1) / k) /
n_received``. Like :func:`oracle_on_index` it is an expectation, estimated from the one
simulated world (its ties, not averaged over the worlds that look the same), and it counts
only these ties: every other ambiguity (runs, losses near others, moves by more than one
slot) is taken as resolvable, so it is loose wherever those matter. It costs two
simulations per isolated IMU loss.
"""

from __future__ import annotations

from math import comb

import numpy as np

from acquisition.sim.myo import MyoSimParams, MyoTrace, simulate_myo
from acquisition.sync.numbering import deliveries as _deliveries

CLUMP_NS = 250_000  # the numbering's ``clump_s``: receipts closer than this were one release


def deliveries(r_ns, clump_ns: float = CLUMP_NS) -> list[tuple[int, int]]:
    """``(first, last)`` positions (inclusive, arrival order) of every delivery of two or
    more packets (the numbering's own :func:`acquisition.sync.numbering.deliveries`)."""
    return _deliveries(r_ns, clump_ns)


def unidentifiable(want, r_ns, modulus: int | None = None, clump_ns: float = CLUMP_NS) -> float:
    """Expected number of packets the best numbering gets wrong (see module doc):
    ``want`` is the true index of each received packet in arrival order."""
    w = np.asarray(want, dtype=np.int64)
    lost_wrong = 0.0
    for a, b in deliveries(r_ns, clump_ns):
        d = np.diff(w[a:b + 1]) - 1  # lost after packet a + g, g = 0 .. b - a - 1
        movable = (d > 0) if not modulus else (d > 0) & (d % modulus == 0)
        pinned = (d > 0) & ~movable
        n_mov = int(movable.sum())
        if n_mov == 0:
            continue
        free = ~pinned
        n_free = int(free.sum())
        total = comb(n_free, n_mov)
        before = 0  # free gaps before packet a + j
        for j in range(b - a + 1):
            if j:
                before += int(free[j - 1])
            after = n_free - before
            best = max(comb(before, q) * comb(after, n_mov - q) for q in range(n_mov + 1))
            lost_wrong += 1.0 - best / total
    return lost_wrong


def loss_prior(params: MyoSimParams, n_max: int = 40) -> np.ndarray:
    """Prior weight of exactly ``n`` packets lost in a row right after a received one
    (``n = 0 .. n_max``), under the simulator's loss model: an independent loss that goes on
    as a Markov run (``loss``, ``loss_run``), or a burst (``loss_burst``, ``loss_burst_len``);
    overlaps of the two are left out (second order)."""
    q = np.zeros(n_max + 1)
    q[0] = 1.0
    n = np.arange(1, n_max + 1)
    q[1:] += params.loss * params.loss_run ** (n - 1) * (1 - params.loss_run)
    if params.loss_burst > 0:
        lo, hi = params.loss_burst_len
        q[lo:hi + 1] += params.loss_burst / (hi - lo + 1)
    return q


def unidentifiable_by_phase(want, r_ns, prior: np.ndarray, modulus: int = 4,
                            clump_ns: float = CLUMP_NS, max_hidden: int = 3) -> float:
    """Expected number of EMG packets the best numbering gets wrong, knowing only what the
    host can: inside each delivery the number of packets lost in every gap modulo
    ``modulus`` (the characteristics) and in all (the delivery's first and last index), not
    how the hidden multiples of ``modulus`` are spread over the gaps.

    :func:`unidentifiable` is handed the run lengths too, so a hidden run of 4 beside a
    pinned single loss is a 4 and a 1 to it; the host cannot tell that from a run of 5
    (all combined seed 1: the numbering chose the 5, the more probable under the loss
    model, and the old oracle counted the packets between as avoidable). Here every spread
    of the hidden ``H`` quanta over the gaps is a hypothesis, weighted by the loss model
    (``prior``: :func:`loss_prior`), and packet ``j`` is right at best with the posterior
    probability of the most likely number of quanta before it. Deliveries hiding more than
    ``max_hidden`` quanta are counted as identifiable (the bound stays an upper bound)."""
    from itertools import combinations_with_replacement

    w = np.asarray(want, dtype=np.int64)
    q = np.asarray(prior, dtype=np.float64)
    wrong = 0.0
    for a, b in deliveries(r_ns, clump_ns):
        d = np.diff(w[a:b + 1]) - 1
        rho = d % modulus
        hidden = int((d // modulus).sum())
        if hidden == 0 or hidden > max_hidden:
            continue
        gaps = d.size
        base = q[np.minimum(rho, q.size - 1)]
        ways, before = [], []
        for spread in combinations_with_replacement(range(gaps), hidden):
            m = np.bincount(spread, minlength=gaps)
            n = np.minimum(rho + modulus * m, q.size - 1)
            ways.append(float(np.prod(q[n][m > 0] / base[m > 0])))
            before.append(np.concatenate([[0], np.cumsum(m)]))  # quanta before packet j
        ways_a = np.asarray(ways)
        if ways_a.sum() <= 0:
            continue
        post = ways_a / ways_a.sum()
        before_a = np.asarray(before)  # (hypotheses, packets)
        for j in range(gaps + 1):
            wrong += 1.0 - max(float(post[before_a[:, j] == v].sum()) for v in range(hidden + 1))
    return wrong


def oracle_on_index(want, r_ns, modulus: int | None = None, clump_ns: float = CLUMP_NS) -> float:
    """Upper bound on the expected fraction of packets on their true index (module doc)."""
    n = len(want)
    return 1.0 - unidentifiable(want, r_ns, modulus, clump_ns) / max(n, 1)


def imu_swap_ties(duration_s: float, params: MyoSimParams | None = None, seed: int = 0,
                  t0_ns: int = 0, trace: MyoTrace | None = None) -> dict[int, int]:
    """The swap test (module doc) on ``simulate_myo(duration_s, params, seed, t0_ns)``
    (``trace``: that trace, if already simulated): ``{L: k}`` for every isolated single lost
    IMU packet ``L`` that ``k - 1 >= 1`` one-slot moves cannot be told apart from."""
    a = trace if trace is not None else simulate_myo(duration_s, params, seed=seed, t0_ns=t0_ns)
    lost = a.imu_lost
    ri = a.received("imu")[0]
    ties = {}
    for L in np.flatnonzero(lost).tolist():
        if L < 3 or L > lost.size - 4 or lost[L - 2:L].any() or lost[L + 1:L + 3].any():
            continue
        k = 1
        for dst in (L - 1, L + 1):
            m = lost.copy()
            m[L], m[dst] = False, True
            b = simulate_myo(duration_s, a.params, seed=seed, t0_ns=t0_ns, imu_lost=m)
            if np.array_equal(a.emg_receipt_ns, b.emg_receipt_ns) and np.array_equal(ri, b.received("imu")[0]):
                k += 1
        if k > 1:
            ties[L] = k
    return ties


def swap_unidentifiable(ties: dict[int, int]) -> float:
    """Expected number of IMU packets the best numbering gets wrong on the swap test's ties."""
    return sum((k - 1) / k for k in ties.values())


def imu_swap_bound(duration_s: float, params: MyoSimParams | None = None, seed: int = 0,
                   t0_ns: int = 0) -> float:
    """Upper bound on the expected fraction of IMU packets on their true index, for any
    numbering from both streams' receipts, by the swap test (module doc)."""
    a = simulate_myo(duration_s, params, seed=seed, t0_ns=t0_ns)
    n = int((a.imu_receipt_ns >= 0).sum())
    ties = imu_swap_ties(duration_s, params, seed, t0_ns, trace=a)
    return 1.0 - swap_unidentifiable(ties) / max(n, 1)

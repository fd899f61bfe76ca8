"""Numbering of counter-less streams (MYO EMG and IMU) from receipt times: pure arithmetic.

The armband numbers nothing. What the host knows about a packet is its receipt time and,
for EMG, which of the four characteristics it came on (round-robin: the index mod 4).
Given the stream's schedule (a line ``u = (t - a) / b + x0`` on the *lower envelope* of the
receipt times: no packet arrives before its place on it), packet ``k`` at line position
``u_k`` is late by ``d = u_k - index`` periods. The numbering is the cheapest increasing
sequence of indices (a Viterbi path) under two costs:

* **lateness** of each *delivery*: packets received within ``clump_s`` of each other came
  together (one BLE connection event, or the whole backlog of a host stall), and only
  the last of them, the least late, says how late the delivery was. The cost grows with
  its ``d`` and is *capped* (``late_cap`` periods, below the cost of a lost run): a
  delivery a little late is common, one very late says nothing more. So however long a
  stall's backlog, claiming a lost run to make it look on time never pays. A packet
  *early* for its index is all but impossible (causality) and costs a lot, every one.
* **loss** between two consecutive packets: nothing for none, ``loss_one`` for one,
  ``loss_run`` (+ ``loss_per`` each) for a run.

So a backlog is numbered by phase continuing the schedule (claiming a lost run does not
make any of it less late once lateness is capped), while a real lost run is claimed as
soon as the packets after it arrive on time (without the claim each of them would be
``4`` periods later than needed). Where the lost packets of a backlog were cannot be
seen in time; the loss costs put a hidden round of four on a gap whose phase already
shows a loss (6 is as likely as 2 lost) rather than on one that shows none.

:class:`FixedLagNumbering` runs the path causally: every index is final once ``hold``
later packets have arrived (what the recorder writes). While the newest delivery is still
arriving (a stall's backlog can be longer than ``hold``) its lateness is not charged in
that decision: only its last packet will say how late it was, and charging the newest one
(capped, below a loss run but above the step from one lost to five) made a backlog right
after a single loss the phase shows look like a run of five, final before the packets
after the backlog could take it back. :func:`viterbi_numbering` is the
offline path of a whole segment.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class NumberingCosts:
    late_weight: float = 2.0  # per period of lateness of a delivery (a clump's last packet)
    late_cap: float = 3.0  # periods: later costs no more (late_weight * late_cap < loss_run)
    clump_s: float = 0.00025  # packets received closer together than this came in one delivery
    early_free: float = 0.3  # periods a receipt may lie before the line (fit noise)
    early_weight: float = 50.0  # per period earlier than that
    loss_one: float = 4.6  # about -log(1 %)
    loss_run: float = 7.0  # a run of two or more
    loss_per: float = 0.05  # per packet of a run
    max_late_s: float = 2.2  # the latest a packet is looked for (a stall and then some)
    # per period outside a packet's *order bounds* (the index range its arrival among the
    # other stream's packets allows: :func:`acquisition.sync.order.order_bounds`), every packet
    order_weight: float = 10.0
    beam: float = 60.0  # paths costlier than the best by this are dropped (above OnlineClock.margin)
    max_states: int = 64


DEFAULT_COSTS = NumberingCosts()


def late_cost(d: np.ndarray, c: NumberingCosts = DEFAULT_COSTS) -> np.ndarray:
    """Cost of a delivery ``d`` periods late (charged once per clump, on its last packet)."""
    return c.late_weight * np.minimum(np.maximum(np.asarray(d, dtype=np.float64), 0.0), c.late_cap)


def early_cost(d: np.ndarray, c: NumberingCosts = DEFAULT_COSTS) -> np.ndarray:
    """Cost of a packet received before its place on the line (charged on every packet)."""
    return c.early_weight * np.maximum(-np.asarray(d, dtype=np.float64) - c.early_free, 0.0)


def order_cost(idx: np.ndarray, bounds, c: NumberingCosts = DEFAULT_COSTS) -> np.ndarray | float:
    """Cost of indices ``idx`` outside ``bounds = (lo, hi)`` (NaN: no bound on that side)."""
    if bounds is None:
        return 0.0
    lo, hi = bounds
    x = np.asarray(idx, dtype=np.float64)
    out = np.zeros_like(x)
    if lo == lo:
        out += np.maximum(lo - x, 0.0)
    if hi == hi:
        out += np.maximum(x - hi, 0.0)
    return c.order_weight * out


def loss_cost(m: np.ndarray, c: NumberingCosts = DEFAULT_COSTS) -> np.ndarray:
    m = np.asarray(m)
    out = np.where(m == 1, c.loss_one, c.loss_run + c.loss_per * (m - 2))
    out = np.where(m <= 0, 0.0, out)
    return np.where(m < 0, np.inf, out)


def candidates(u: float, lowest: int, phase: int | None, modulus: int | None, max_late: float) -> np.ndarray:
    """Indices a packet at line position ``u`` may have: above ``lowest``, not more than a
    period early, at most ``max_late`` periods late, with the right phase."""
    hi = int(np.floor(u + 1.0))
    lo = max(lowest, int(np.ceil(u - max_late)))
    if modulus and phase is not None:
        lo = lo + ((phase - lo) % modulus)
        step = modulus
    else:
        step = 1
    if lo > hi:  # later than max_late (or the line is off): the earliest allowed index
        return np.array([lo], dtype=np.int64)
    return np.arange(lo, hi + 1, step, dtype=np.int64)


def step_layer(prev_idx: np.ndarray, prev_cost: np.ndarray, u: float, phase: int | None,
               modulus: int | None, max_late: float, c: NumberingCosts = DEFAULT_COSTS,
               close_u: float | None = None, bounds=None):
    """One Viterbi step: (indices, costs, parent positions in the previous layer).
    ``close_u``: the previous packet ended its delivery (it was at ``close_u``): charge its
    lateness now. ``bounds``: this packet's order bounds (:func:`order_cost`)."""
    if close_u is not None:
        prev_cost = prev_cost + late_cost(close_u - prev_idx, c)
    cand = candidates(u, int(prev_idx.min()) + 1, phase, modulus, max_late)
    m = cand[:, None] - prev_idx[None, :] - 1
    tot = prev_cost[None, :] + loss_cost(m, c)
    par = np.argmin(tot, axis=1)
    cost = tot[np.arange(cand.size), par] + early_cost(u - cand, c) + order_cost(cand, bounds, c)
    keep = np.isfinite(cost) & (cost <= cost.min() + c.beam)
    if keep.sum() > c.max_states:
        keep &= cost <= np.sort(cost[keep])[c.max_states - 1]
    return cand[keep], cost[keep], par[keep]


def viterbi_numbering(u: np.ndarray, first_index: int, phase=None, modulus: int | None = None,
                      max_late: float = 220.0, c: NumberingCosts = DEFAULT_COSTS,
                      t_ns=None, free_start: bool = False, bounds=None, with_cost: bool = False):
    """Cheapest index path of one segment (first packet at ``first_index``), given every
    packet's line position ``u`` (and phase, relative to the first packet's) and receipt
    time ``t_ns`` (for the deliveries; without it every packet is one).

    ``free_start``: the first packet's place on the line is chosen like any other's (it
    may itself have been late: fixing it on the line's origin would make every packet after
    it look early, or claim a phantom loss right after it); the path is then shifted so the
    first packet is at ``first_index`` (by a multiple of ``modulus``, so phases hold).

    ``bounds``: ``(lo, hi)`` arrays of every packet's order bounds (NaN: none), in the
    indices of ``u``; with ``free_start`` they place the path, which is then not shifted.
    ``with_cost``: return ``(path, its cost)``."""
    n = len(u)
    out = np.empty(n, dtype=np.int64)
    if n == 0:
        return out
    closes = np.ones(n, dtype=bool)
    if t_ns is not None:
        closes[:-1] = np.diff(np.asarray(t_ns, dtype=np.float64)) >= c.clump_s * 1e9
    if free_start:
        u0 = float(u[0])
        phased = bool(modulus) and phase is not None
        idx = candidates(u0, int(np.floor(u0 - max_late)) - 1, first_index % modulus if phased else None,
                         modulus if phased else None, max_late)
        cost = early_cost(u0 - idx, c) + order_cost(idx, None if bounds is None else
                                                    (float(bounds[0][0]), float(bounds[1][0])), c)
    else:
        idx, cost = np.array([first_index], dtype=np.int64), np.zeros(1)
    layers = [(idx, np.zeros(idx.size, dtype=np.int64))]
    for k in range(1, n):
        idx, cost, par = step_layer(idx, cost, float(u[k]), None if phase is None else int(phase[k]),
                                    modulus, max_late, c, float(u[k - 1]) if closes[k - 1] else None,
                                    None if bounds is None else (float(bounds[0][k]), float(bounds[1][k])))
        layers.append((idx, par))
    total = cost + late_cost(float(u[-1]) - idx, c)
    s = int(np.argmin(total))
    best = float(total[s])
    for k in range(n - 1, -1, -1):
        li, lp = layers[k]
        out[k] = li[s]
        s = int(lp[s])
    out = out if bounds is not None and free_start else out - (out[0] - first_index)
    return (out, best) if with_cost else out


class FixedLagNumbering:
    """The Viterbi path run causally over one segment: ``push`` a packet, read the current
    best indices of the newest ``hold`` (``provisional``); older ones are ``final``."""

    def __init__(self, first_index: int, hold: int, modulus: int | None, max_late: float,
                 c: NumberingCosts = DEFAULT_COSTS, max_hold: int | None = None, margin: float = 0.0):
        self.hold = hold
        # ``margin`` > 0: the oldest index is made final only once every path within
        # ``margin`` of the best agrees on it, or ``max_hold`` packets are held
        self.max_hold = hold if max_hold is None else max(hold, max_hold)
        self.margin = margin
        self.modulus = modulus
        self.max_late = max_late
        self.c = c
        self._idx = np.array([first_index], dtype=np.int64)
        self._cost = np.zeros(1)
        self._u: float | None = None  # line position of the newest packet (None: the first)
        self._t: float | None = None
        self.layers: deque = deque([(self._idx, np.zeros(1, dtype=np.int64))])
        self.n_final = 0  # packets of this segment whose index is final
        self._open = False

    def push(self, u: float, phase: int | None, t_ns: float, bounds=None) -> list[int]:
        """Add one packet (line position, phase, receipt time, order bounds); returns the
        indices that became final (oldest first)."""
        close = self._u if self._t is None or t_ns - self._t >= self.c.clump_s * 1e9 else None
        if self._u is None:
            close = None
        self._idx, self._cost, par = step_layer(self._idx, self._cost, u, phase, self.modulus,
                                                self.max_late, self.c, close, bounds)
        # the newest delivery is still open (this packet came with the one before it): its
        # lateness is that of its last packet, not known yet
        self._open = close is None and self._u is not None
        self._u, self._t = u, t_ns
        self.layers.append((self._idx, par))
        out = []
        while len(self.layers) > self.hold:
            v = self._fix_oldest(force=len(self.layers) > self.max_hold)
            if v is None:
                break
            out.append(v)
        return out

    def _best(self, eager: float = 1.0) -> int:
        pending = 0.0 if self._u is None else eager * late_cost(self._u - self._idx, self.c)
        return int(np.argmin(self._cost + pending))

    def path(self) -> list[int]:
        """Best indices of the packets not yet final, oldest first. The newest packet's
        lateness counts thrice here, as if the next deliveries confirmed it: the best guess
        for a packet written before more evidence comes (the end of a trial). What becomes
        final is decided with the evidence itself."""
        s = self._best(eager=3.0)
        out = []
        for li, lp in reversed(self.layers):
            out.append(int(li[s]))
            s = int(lp[s])
        return out[::-1]

    def _fix_oldest(self, force: bool = True) -> int | None:
        layers = list(self.layers)
        # ancestor, in the oldest layer, of every state of the newest
        anc = np.arange(self._idx.size)
        for _li, lp in reversed(layers[1:]):
            anc = lp[anc]
        eager = 0.0 if self._open else 1.0
        s = self._best(eager)
        best = int(anc[s])
        if not force and self.margin > 0:
            tot = self._cost + (0.0 if self._u is None else eager * late_cost(self._u - self._idx, self.c))
            if np.any((tot <= tot[s] + self.margin) & (anc != best)):
                return None  # a close rival path numbers it otherwise: wait for evidence
        keep = anc == best
        if not keep.all():
            self._idx, self._cost = self._idx[keep], self._cost[keep]
            li, lp = self.layers[-1]
            self.layers[-1] = (li[keep], lp[keep])
        fixed = int(layers[0][0][best])
        self.layers.popleft()
        li, lp = self.layers[0]
        self.layers[0] = (li, np.zeros_like(lp))  # their parent is now the fixed state
        self.n_final += 1
        return fixed

    def finish(self) -> list[int]:
        """Make every remaining index final (end of segment); returns them."""
        out = self.path()
        self.layers.clear()
        self.n_final += len(out)
        return out


def deliveries(t_ns, clump_ns: float) -> list[tuple[int, int]]:
    """``(first, last)`` positions (inclusive, arrival order) of every run of two or more
    receipts closer than ``clump_ns`` to the one before: one delivery (a connection event's
    notifications, a stall's backlog)."""
    t = np.asarray(t_ns, dtype=np.float64)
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


def centre_hidden_runs(idx: np.ndarray, t_ns: np.ndarray, modulus: int | None = None,
                       clump_s: float = DEFAULT_COSTS.clump_s) -> np.ndarray:
    """Move every lost run whose place inside a delivery cannot be seen to the middle of it.

    Inside a delivery (receipts less than ``clump_s`` apart: a stall's backlog) receipt
    times say nothing about which packet is which, so a lost run the phase does not pin
    (any run without a phase; a run of 4, 8, 12 with ``modulus`` 4) is equally likely in
    every gap without another run (:mod:`acquisition.sim.oracle`). The path puts it where
    its costs happen to tip; the middle is where the fewest packets are expected on the
    wrong index (the median of the placements). ``R`` such runs go, in order, to the free
    gaps at ``(r + 1/2) F / R``. Indices outside deliveries and every run's length stay."""
    out = np.asarray(idx, dtype=np.int64).copy()
    if out.size < 3:
        return out
    for a, b in deliveries(t_ns, clump_s * 1e9):
        d = np.diff(out[a:b + 1]) - 1
        movable = (d > 0) if not modulus else (d > 0) & (d % modulus == 0)
        if not movable.any():
            continue
        free = np.flatnonzero(~((d > 0) & ~movable))  # gaps a movable run may sit in
        runs = d[movable]
        new_d = np.where(movable, 0, d)
        slots = free[np.clip(((np.arange(runs.size) + 0.5) * free.size / runs.size).astype(int),
                             0, free.size - 1)]
        if np.unique(slots).size < runs.size:
            continue  # more runs than room: leave the path's choice
        new_d[slots] = runs
        out[a + 1:b + 1] = out[a] + np.cumsum(new_d + 1)
    return out

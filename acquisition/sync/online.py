"""The causal clock used while recording: indices and corrected times as items arrive."""

from __future__ import annotations

from bisect import bisect_left, bisect_right
from collections import deque

import numpy as np

from dataset.clock_model import ClockModel, Gap

from .joint import spread_by_partner
from .lines import (
    DEFAULT_MAX_GAP_S,
    DRIFT_PRIOR_PPM,
    blended_slope,
    fit_segments,
    lattice_slope,
    lower_envelope_intercept,
    shared_crystal_periods,
)
from .model import gaps_from_indices, model_from_fit
from .numbering import DEFAULT_COSTS, FixedLagNumbering, NumberingCosts, candidates
from .order import order_bounds, order_fit
from .renumber import renumber, renumber_points


class OnlineClock:
    """Assigns indices and corrected times as items arrive (causal :func:`fit_stream`).

    With a device counter (``seq``, cameras) the index is the counter. Without one (the
    MYO's EMG with its round-robin phase, its IMU with nothing) the index is the causal
    Viterbi path of :mod:`acquisition.sync.numbering`: final once ``hold`` later items have
    arrived and no numbering within ``margin`` of the best disagrees on it (at the latest
    once ``max_hold`` have), provisional until then; the recorder writes an item once it is
    final (:attr:`n_final`). A congested link (every packet 5-10 periods late for a second)
    looks locally like a lost run of four; the on-time packets after it decide.
    The line is refitted every ``refit_every`` items over the current segment, so writing
    never waits for the end of the trial. :meth:`final_model` renumbers the whole trial
    offline; both use the same method. With a ``ref`` clock (the IMU's: its armband's EMG)
    the other stream's arrival order bounds the indices, online and offline
    (:func:`order_fit`); online an item then joins the path once the ref's item received
    after it is final (:meth:`settle` at the end of a trial).
    """

    def __init__(self, stream: str, rate_hz: float, modulus: int | None = None,
                 latency_ns: float = 0.0, max_gap_ns: float = DEFAULT_MAX_GAP_S * 1e9,
                 refit_every: int = 16, hold: int = 40, costs: NumberingCosts = DEFAULT_COSTS,
                 max_hold: int = 160, margin: float = 40.0):
        self.stream = stream
        self.rate_hz = rate_hz
        self.period = 1e9 / rate_hz
        self.modulus = modulus
        self.latency_ns = latency_ns
        self.max_gap_ns = max_gap_ns
        self.refit_every = refit_every
        self.costs = costs
        self._max_late = costs.max_late_s * rate_hz
        self._t: list[int] = []
        self._idx: list[int] = []
        self._phase: list[int | None] = []
        self._seg_start = 0  # position in the lists where the current segment starts
        self._seg_starts: set[int] = {0}
        self._a = 0.0
        self._b = self.period
        self._d = 0.0  # median index lag of receipt behind the line (burst buffering)
        self._since_fit = 0
        self._seq0: int | None = None
        self._phase0: int | None = None
        self._num: FixedLagNumbering | None = None
        self._win0 = 0  # position of the oldest item whose index is not final yet
        self._fixed_gaps: list[Gap] = []
        self.hold = hold
        # an index is final once ``hold`` later items arrived and every numbering within
        # ``margin`` of the best agrees on it, or once ``max_hold`` later items arrived
        self.max_hold = max_hold
        self.margin = margin
        self.revisions = 0  # provisional indices changed as later items arrived
        self.seq_free = True  # indices come from time (and phases), so claims can be wrong
        self.n_received = 0
        # another clock of the same device sampled on the same crystal (the IMU's EMG: one
        # IMU packet per ``ref_ratio`` EMG packets): its arrival order bounds this stream's
        # indices in the offline refit (:func:`renumber`'s ``ref``)
        self._followers: list[OnlineClock] = []  # the clocks whose ``ref`` this one is
        self.ref: OnlineClock | None = None
        self.ref_ratio = 2
        self._final: tuple[int, tuple[ClockModel, np.ndarray]] | None = None
        # the online line's intercept is the lower envelope of the newest this many seconds:
        # on a connection-event grid the envelope sits 0 .. (grid / ready-time beat) above
        # the true line and that bias drifts with the crystal; a whole-segment minimum keeps
        # an old bias, a window follows the current one (7.5 ms EMG online p99 on seeds 2-7:
        # mean 2.10 -> 1.74 ms)
        self.envelope_s = 15.0
        self.envelope_window = int(self.envelope_s * rate_hz)
        # the written times' line follows the numbering's, but once its segment is
        # ``time_warmup_s`` old it moves against the line it had at most as fast as a crystal
        # can drift (``time_rate_ppm``). On a connection-event grid the envelope follows the
        # grid and jumps by a lattice step at each corner of its staircase, which the true
        # line never does; a written time that jumped with it put every later sample of the
        # trial off by the step (30 ms seeds 0-8 online EMG p99 10.31 -> 2.90 ms, 15 ms 3.97 ->
        # 1.71 ms; the numbering is unchanged)
        self.time_rate_ppm = DRIFT_PRIOR_PPM
        self.time_warmup_s = 3.0
        self._tline: tuple[int, float, float, int] | None = None  # (segment start, a, b, at receipt)
        # once a connection-event staircase shows a corner, its corners give the crystal's
        # slope (:func:`lattice_slope`, what the stored model uses): the written line turns
        # to that slope where it stands instead of creeping toward the envelope at
        # ``time_rate_ppm`` (30 ms held-out seed 6: a corner 36 s in left the capped line
        # 4.3 ms off). Looked for once per ``lattice_every_s`` of items; with a ``ref`` the
        # ref's slope (one crystal)
        self.lattice_every_s = 1.0
        self._lat: tuple[int, float] | None = None  # (segment start, period)
        self._lat_next = (0, 0)  # (segment start, segment items at the next look)
        self.ref_wait_ns = 0.6e9  # the longest an item waits for the ref (below the hold: 0.8 s)
        self.ref_fit_n = 39  # items of a segment numbered before the order bounds' fit (< hold)
        self._defer: deque = deque()  # (position, u, phase, t) not yet in the path
        self._brk: list[tuple[int, float, float]] = []  # (position, ref before, ref after)
        self._order: tuple[int, float] | None = None  # (c, slack) of the current segment
        self._pushed_in_seg = 1

    @property
    def ref(self) -> OnlineClock | None:
        return self._ref

    @ref.setter
    def ref(self, clock: OnlineClock | None) -> None:
        # the ref learns who follows it: the follower's arrival order places the ref's hidden
        # runs in its offline refit (:func:`spread_by_partner`), as the ref's bounds the follower's
        old = getattr(self, "_ref", None)
        if old is not None and self in old._followers:
            old._followers.remove(self)
        self._ref = clock
        if clock is not None and self not in clock._followers:
            clock._followers.append(self)

    def _numbering(self, first_index: int) -> FixedLagNumbering:
        return FixedLagNumbering(first_index, self.hold, self.modulus, self._max_late, self.costs,
                                 self.max_hold, self.margin)

    @property
    def n_final(self) -> int:
        """How many items (in arrival order) have their final index: what may be written."""
        return self._win0

    # -- gaps ----------------------------------------------------------------------------
    def _provisional_gaps(self) -> list[Gap]:
        gaps = []
        for p in range(max(self._win0, 1), len(self._idx)):
            m = self._idx[p] - self._idx[p - 1] - 1
            if m > 0 and p not in self._seg_starts:
                gaps.append(Gap(self.stream, self._idx[p - 1], m, self._t[p], "lost"))
        return gaps

    @property
    def gaps(self) -> list[Gap]:
        """Every gap so far (those among the newest ``hold`` items may still change)."""
        return self._fixed_gaps + self._provisional_gaps()

    def _finalise(self, values: list[int]) -> None:
        for v in values:
            p = self._win0
            self._idx[p] = v
            m = v - self._idx[p - 1] - 1 if p else 0
            if m > 0 and p not in self._seg_starts:
                self._fixed_gaps.append(Gap(self.stream, self._idx[p - 1], m, self._t[p], "lost"))
            self._win0 += 1

    # -- fitting -------------------------------------------------------------------------
    def _refit(self) -> None:
        end = len(self._t)
        if self._num is not None and self._win0 - self._seg_start >= 32:
            # only final indices: a provisional claim must not drag the envelope along,
            # or the items after it would look on time for it and confirm it
            end = self._win0
        if self._defer:  # not in the path yet: their indices are guesses
            end = min(end, self._defer[0][0])
        if end - self._seg_start < 2:
            self._since_fit = 0
            return
        x = np.asarray(self._idx[self._seg_start:end], dtype=np.float64)
        y = np.asarray(self._t[self._seg_start:end], dtype=np.float64)
        self._b = blended_slope(x, y, self.period)
        w = self.envelope_window
        self._a = lower_envelope_intercept(x[-w:], y[-w:], self._b, int(x[0]))
        u = (y[-256:] - self._a) / self._b + x[0]
        self._d = float(np.median(u - x[-256:]))
        self._since_fit = 0
        self._look_for_lattice(x, y)
        self._move_time_line()

    def _look_for_lattice(self, x: np.ndarray, y: np.ndarray) -> None:
        seg = self._seg_start
        if self._lat_next[0] != seg:
            self._lat_next = (seg, 0)
        if x.size < self._lat_next[1]:
            return
        self._lat_next = (seg, x.size + int(self.lattice_every_s * self.rate_hz))
        ref = self.ref
        if ref is not None and ref._lat is not None and ref._lat[0] == ref._seg_start:
            self._lat = (seg, self.ref_ratio * ref._lat[1])  # the armband's EMG: one crystal
        else:
            b = lattice_slope(x, y, self.period)
            if b is not None:
                self._lat = (seg, b)

    def _move_time_line(self) -> None:
        """The written times' line toward the numbering's, rate-limited (``time_rate_ppm``)."""
        seg = self._seg_start
        x0 = self._idx[seg]
        i_now, t_now = self._idx[-1], self._t[-1]
        target = self._a + self._b * (i_now - x0)
        tl = self._tline
        lat = self._lat
        if lat is not None and lat[0] == seg and tl is not None and tl[0] == seg:
            # the staircase's corners give the crystal's slope: the written line turns to it
            # where it is now (times stay continuous; the offset before the corner was the
            # envelope's, and one constant offset is the latency's business)
            was = tl[1] + tl[2] * (i_now - x0)
            self._tline = (seg, was - lat[1] * (i_now - x0), lat[1], t_now)
            return
        if tl is None or tl[0] != seg or t_now - self._t[seg] < self.time_warmup_s * 1e9:
            value = target
        else:
            was = tl[1] + tl[2] * (i_now - x0)
            step = self.time_rate_ppm * 1e-6 * max(0, t_now - tl[3])
            value = was + float(np.clip(target - was, -step, step))
        self._tline = (seg, value - self._b * (i_now - x0), self._b, t_now)

    def add(self, t_ns: int, phase: int | None = None, seq: int | None = None) -> tuple[int, int]:
        """Register one received item; returns ``(index, missing_before_it)`` (without a
        counter both may still change for ``hold`` items: see :meth:`index_at`)."""
        self.n_received += 1
        if phase is not None and self.modulus:
            if self._phase0 is None:
                self._phase0 = phase
            phase = (phase - self._phase0) % self.modulus
        else:
            phase = None
        if not self._t:
            if seq is not None:
                self._seq0 = seq
            else:
                self._num = self._numbering(0)
            self._t.append(t_ns)
            self._idx.append(0)
            self._phase.append(phase)
            self._a = float(t_ns)
            return 0, 0
        if seq is not None and self._seq0 is not None:
            return self._add_seq(t_ns, seq)
        return self._add_free(t_ns, phase)

    def _add_seq(self, t_ns: int, seq: int) -> tuple[int, int]:
        prev_i, prev_t = self._idx[-1], self._t[-1]
        new_segment = t_ns - prev_t > self.max_gap_ns
        idx = seq - self._seq0
        if idx <= prev_i:  # counter restarted (device reopened)
            new_segment = True
            self._seq0 = seq - prev_i - 1 - int(round((t_ns - prev_t) / self.period - 1))
            idx = seq - self._seq0
        missing = idx - prev_i - 1
        self._append(t_ns, idx, None, new_segment, missing, "dropped")
        self._win0 = len(self._t)
        return idx, missing

    def _append(self, t_ns: int, idx: int, phase, new_segment: bool, missing: int, kind: str) -> None:
        pos = len(self._t)
        if new_segment:
            self._seg_start = pos
            self._seg_starts.add(pos)
            self._fixed_gaps.append(Gap(self.stream, self._idx[-1], missing, t_ns, "segment_break"))
        elif missing > 0 and kind == "dropped":
            self._fixed_gaps.append(Gap(self.stream, self._idx[-1], missing, t_ns, kind))
        self._t.append(t_ns)
        self._idx.append(idx)
        self._phase.append(phase)
        self._since_fit += 1
        if new_segment:
            self._a, self._b, self._d = float(t_ns), self.period, 0.0
        elif self._since_fit >= self.refit_every or len(self._t) - self._seg_start < 64:
            self._refit()

    def _add_free(self, t_ns: int, phase: int | None) -> tuple[int, int]:
        prev_t = self._t[-1]
        if t_ns - prev_t > self.max_gap_ns:
            # a long silence (a disconnect, not a stall: those end in a burst well within it):
            # the segment so far is final, the new one continues by time and phase
            self._drain(force=True)
            self._finalise(self._num.finish())
            prev_i = self._idx[-1]
            u = prev_i + (t_ns - prev_t) / self.period
            idx = max(prev_i + 1, int(round(u)))
            if self.modulus and phase is not None:  # the largest with its phase not above u + 0.5
                idx = int(candidates(u - 0.5, prev_i + 1, phase, self.modulus, self.modulus)[-1])
            self._append(t_ns, idx, phase, True, idx - prev_i - 1, "lost")
            self._num = self._numbering(idx)
            self._order, self._brk = None, []
            self._pushed_in_seg = 1
            return idx, idx - prev_i - 1
        u = (t_ns - self._a) / self._b + self._idx[self._seg_start]
        self._t.append(t_ns)
        self._idx.append(self._idx[-1] + 1)  # a guess until it is pushed into the path
        self._phase.append(phase)
        self._defer.append((len(self._t) - 1, u, phase, t_ns))
        self._drain(force=self.ref is None)
        self._since_fit += 1
        if self._since_fit >= self.refit_every or len(self._t) - self._seg_start < 64:
            self._refit()
        return self._idx[-1], self._idx[-1] - self._idx[-2] - 1

    # -- the other stream's arrival order (``ref``) --------------------------------------
    def _ref_bracket(self, t_ns: int) -> tuple[float, float]:
        rt = self.ref._t
        lo, hi = bisect_left(rt, t_ns), bisect_right(rt, t_ns)
        return (float(self.ref._idx[lo - 1]) if lo > 0 else np.nan,
                float(self.ref._idx[hi]) if hi < len(rt) else np.nan)

    def _drain(self, force: bool = False) -> None:
        """Push deferred items into the path: with a ``ref`` clock an item waits until the
        ref has received something after it (its order bound from above), or
        ``ref_wait_ns`` of this stream's receipts have passed."""
        while self._defer:
            pos, u, phase, t = self._defer[0]
            bounds = None
            if self.ref is not None:
                # the ref's item after this one must be final: its provisional indices
                # (a backlog first taken for a lost run) would carry their mistakes over
                done = self.ref._win0 > bisect_right(self.ref._t, t) or self.ref._num is None
                if not (force or done or self._t[-1] - t > self.ref_wait_ns):
                    return
                before, after = self._ref_bracket(t)
                if self._order is None:
                    self._brk.append((pos, before, after))
                if self._order is None and self._pushed_in_seg >= self.ref_fit_n:
                    self._fit_order()
                if self._order is not None:
                    c, slack = self._order
                    lo, hi = order_bounds(np.array([before]), np.array([after]), c, slack, self.ref_ratio)
                    bounds = (float(lo[0]), float(hi[0]))
            self._defer.popleft()
            self._push(pos, u, phase, t, bounds)

    def _fit_order(self) -> None:
        """Origin and slack of the order bounds from the segment's first items, numbered
        afresh with them all as look-ahead (:func:`renumber`; pure, once per segment)."""
        s0 = self._seg_start
        rows = [(p, b, a) for p, b, a in self._brk if p >= s0]
        if len(rows) < 8:
            return
        pos = np.array([r[0] for r in rows])
        t = np.asarray(self._t[s0:pos[-1] + 1], dtype=np.int64)
        idx = renumber(t, np.asarray(self._idx[s0:pos[-1] + 1], dtype=np.int64), np.zeros(t.size, dtype=np.int64),
                       self.rate_hz, costs=self.costs)
        c, slack = order_fit(idx[pos - s0], np.array([r[1] for r in rows]), np.array([r[2] for r in rows]),
                             self.ref_ratio)
        if not np.isfinite(slack):
            return
        # the path's indices are relative to the segment's first item, like renumber's
        self._order = (c - self.ref_ratio * (int(idx[0]) - self._idx[s0]), slack)
        if self._num.n_final == 0:
            # nothing is final yet: number the segment's items again, now with their bounds
            # (those pushed before the fit would otherwise keep their unbounded mistakes)
            self._num = self._numbering(self._idx[s0])
            x0 = self._idx[s0]
            for p, b, a in rows[:-1]:
                lo, hi = order_bounds(np.array([b]), np.array([a]), *self._order, self.ref_ratio)
                self._num.push((self._t[p] - self._a) / self._b + x0, self._phase[p], float(self._t[p]),
                               (float(lo[0]), float(hi[0])))

    def _push(self, pos: int, u: float, phase: int | None, t_ns: int, bounds) -> None:
        final = self._num.push(u, phase, float(t_ns), bounds)
        self._pushed_in_seg += 1
        self._finalise(final)
        path = self._num.path()
        w = self._win0
        for k, v in enumerate(path):
            if w + k < pos and self._idx[w + k] != v:
                self.revisions += 1
            self._idx[w + k] = v
        for k in range(pos + 1, len(self._idx)):  # still deferred: guessed after it
            self._idx[k] = self._idx[k - 1] + 1

    def settle(self) -> None:
        """Put every item still waiting for the ``ref`` into the path (end of a trial)."""
        if self._num is not None:
            self._drain(force=True)

    def index_at(self, position: int) -> int:
        """Index of the item that arrived ``position``-th (may change for ``hold`` items)."""
        return self._idx[position]

    def time_of(self, index: int) -> float:
        """Corrected host time of ``index`` under the current model (ns): the written
        times' line (continuous across a staircase's corners), else the numbering's."""
        x0 = self._idx[self._seg_start]
        tl = self._tline
        if tl is not None and tl[0] == self._seg_start:
            return tl[1] + tl[2] * (index - x0) - self.latency_ns
        return self._a + self._b * (index - x0) - self.latency_ns

    @property
    def offset_ns(self) -> float:
        """Current lateness of receipts behind corrected time (for the status line)."""
        return self._d * self._b + self.latency_ns

    @property
    def n_lost(self) -> int:
        return sum(g.missing for g in self.gaps if g.kind != "segment_break")

    @property
    def n_provisional(self) -> int:
        """Items received whose index is not final yet (held back, not written): while there
        are any, the newest indices and lost counts may still change."""
        return self.n_received - self.n_final

    def segments(self) -> np.ndarray:
        """Segment number of every item so far."""
        seg = np.zeros(len(self._t), dtype=np.int64)
        for s in sorted(self._seg_starts)[1:]:
            seg[s:] += 1
        return seg

    def final_model(self) -> tuple[ClockModel, np.ndarray]:
        """Offline refit of everything seen: (model, index of every item).

        Without a counter the whole trial is renumbered (:func:`renumber`), so the indices
        may differ from those written online; the model's ``renumbered`` lists where.
        With a ``ref`` clock its offline numbering bounds this one's (arrival order)."""
        key = (self.n_received, *(f.n_received for f in self._followers))
        if self._final is not None and self._final[0] == key:
            return self._final[1]
        self.settle()
        t = np.asarray(self._t, dtype=np.int64)
        online = np.asarray(self._idx, dtype=np.int64)
        seg = self.segments()
        if self.seq_free and len(t):
            phase = None if self.modulus is None or self._phase0 is None else \
                np.array([0 if p is None else p for p in self._phase])
            ref = None
            if self.ref is not None and self.ref.n_received >= 2:
                ref = (np.asarray(self.ref._t, dtype=np.int64), self.ref.final_model()[1], self.ref_ratio)
            idx = renumber(t, online, seg, self.rate_hz, phase, self.modulus, self.costs, ref=ref)
            if self.modulus:
                for f in self._followers:  # the IMU's order places the EMG's hidden runs
                    if f.n_received >= 8:
                        f.settle()
                        idx = spread_by_partner(idx, t, seg, np.asarray(f._t, dtype=np.int64),
                                                np.asarray(f._idx, dtype=np.int64), f.ref_ratio,
                                                self.modulus, self.costs)
        else:
            idx = online
        gaps = gaps_from_indices(self.stream, idx, t, seg, "lost" if self.seq_free else "dropped")
        periods = None
        if self.ref is not None and self.ref.n_received >= 2:  # one crystal: the ref's slope
            periods = shared_crystal_periods(t, seg, self.ref._t, self.ref.segments(),
                                             self.ref.final_model()[0].segments, self.ref_ratio)
        segments = fit_segments(idx, t, seg, self.period, periods) if len(idx) else []
        model = model_from_fit(self.stream, self.rate_hz, idx, t, seg, segments, self.latency_ns, gaps)
        model.renumbered = renumber_points(online, idx)
        self._final = (key, (model, idx))
        return model, idx


def online_indices(t_ns, rate_hz: float, phase=None, modulus: int | None = None,
                   max_gap_ns: float = DEFAULT_MAX_GAP_S * 1e9,
                   costs: NumberingCosts = DEFAULT_COSTS) -> tuple[np.ndarray, np.ndarray]:
    """Indices (as finally written) and segment numbers exactly as the recorder assigns
    them (:class:`OnlineClock`)."""
    oc = OnlineClock("x", rate_hz, modulus=modulus, max_gap_ns=max_gap_ns, costs=costs)
    t = np.asarray(t_ns, dtype=np.int64)
    for i in range(t.size):
        oc.add(int(t[i]), phase=None if phase is None else int(phase[i]))
    return np.asarray(oc._idx, dtype=np.int64), oc.segments()

"""Clock correction and gap detection: pure arithmetic on arrays, no I/O, no threads.

Why this exists: a MYO notifies EMG over BLE in bursts (several packets per connection
event, then nothing), so the host receipt time of a 200 Hz sample can be 10 ms late and
jumps around. Like pyxdf's dejitter of LabRecorder streams, we fit the *sample index*
against receipt time per unbroken segment; the line gives every sample a smooth time.
Receipt can never be earlier than the sample plus the transport latency (causality), so
the line is placed on the *lower envelope* of the receipt times, then the calibrated
latency is subtracted. The slope is fitted through the earliest receipt of each short
window (blended with the nominal rate while the segment is short), which absorbs drift.

Sample indices are not given by the MYO: it sends EMG round-robin over four BLE
characteristics, so the characteristic tells how many packets (mod 4) were lost between
two received ones, and the fitted time line resolves the multiple of four. A frame
counter (``seq``) is used as the index where a camera gives one; otherwise the index
comes from time alone.

:class:`OnlineClock` does this causally while recording, keeping the newest ``hold``
indices provisional: a host stall followed by a burst first looks like a lost run, and is
taken back when the next packets arrive "too early" for it. :func:`fit_stream` refits a
whole stream offline with the same numbering; its :class:`ClockModel` is what the trial
file stores as metadata.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

import numpy as np

DEFAULT_MAX_GAP_S = 1.0  # a receipt gap longer than this starts a new segment
DRIFT_PRIOR_PPM = 100.0  # crystal tolerance: how far the slope may plausibly be from nominal


@dataclass
class Segment:
    """One unbroken stretch: ``host_ns(index) = intercept_ns + period_ns * (index - start_index)``."""

    start_index: int
    end_index: int
    intercept_ns: float
    period_ns: float
    n: int


@dataclass
class Gap:
    """Items missing between two received ones (``missing`` of them after ``after_index``)."""

    stream: str
    after_index: int
    missing: int
    time_ns: int  # receipt time of the first item after the gap
    kind: str = "lost"  # lost | dropped_frame | segment_break | disconnect


@dataclass
class ClockModel:
    """The fitted mapping of one stream's sample indices onto the host clock.

    ``offset_ns`` is the median of (raw receipt - corrected time): how late the stream
    arrives on average (transport latency plus burst buffering). ``drift_ppm`` is how much
    faster than nominal the device's sample clock runs as seen from the host.
    """

    stream: str
    nominal_rate_hz: float
    latency_ns: float = 0.0
    segments: list[Segment] = field(default_factory=list)
    offset_ns: float = 0.0
    drift_ppm: float = 0.0
    residual_median_ns: float = 0.0
    residual_p99_ns: float = 0.0
    residual_max_ns: float = 0.0
    n_received: int = 0
    n_lost: int = 0
    n_gaps: int = 0
    method: str = "index-vs-receipt lower-envelope fit"

    def time_of(self, index) -> np.ndarray:
        """Corrected host time (ns) of item ``index`` (array or scalar)."""
        idx = np.asarray(index, dtype=np.float64)
        out = np.empty_like(idx)
        if not self.segments:
            raise ValueError(f"clock model of {self.stream} has no segments")
        starts = np.array([s.start_index for s in self.segments])
        which = np.clip(np.searchsorted(starts, idx, side="right") - 1, 0, len(starts) - 1)
        for k, s in enumerate(self.segments):
            m = which == k
            out[m] = s.intercept_ns + s.period_ns * (idx[m] - s.start_index) - self.latency_ns
        return out

    def to_metadata(self) -> dict[str, str]:
        """Flat string map for an MCAP metadata record (MCAP metadata values are strings)."""
        d = asdict(self)
        segs = d.pop("segments")
        out = {k: (f"{v:.6g}" if isinstance(v, float) else str(v)) for k, v in d.items()}
        out["segments"] = json.dumps(segs)
        return out

    @classmethod
    def from_metadata(cls, md: dict[str, str]) -> ClockModel:
        segs = [Segment(**s) for s in json.loads(md.get("segments", "[]"))]
        kw = {}
        for f in cls.__dataclass_fields__.values():
            if f.name in ("segments",) or f.name not in md:
                continue
            typ = f.type if isinstance(f.type, str) else f.type.__name__
            kw[f.name] = int(md[f.name]) if typ == "int" else float(md[f.name]) if typ == "float" else md[f.name]
        return cls(segments=segs, **kw)


# -- pure fitting pieces -----------------------------------------------------------------
def blended_slope(index: np.ndarray, t_ns: np.ndarray, nominal_period_ns: float,
                  noise_ns: float = 0.5e6, prior_ppm: float = DRIFT_PRIOR_PPM,
                  window: int = 16) -> float:
    """Slope of the lower envelope of ``t`` against ``index``, shrunk towards nominal.

    The earliest receipt in each window of ``window`` items lies close to the true line
    (burst delays only ever add), so fitting those minima is far less noisy than fitting
    every receipt. A short segment's slope is combined with the nominal period by
    inverse-variance weighting (the crystal is within ``prior_ppm``).
    """
    x = np.asarray(index, dtype=np.float64)
    y = np.asarray(t_ns, dtype=np.float64)
    if x.size < 2 * window or np.ptp(x) == 0:
        return float(nominal_period_ns)
    n_win = x.size // window
    xs = x[: n_win * window].reshape(n_win, window)
    r = (y[: n_win * window] - nominal_period_ns * x[: n_win * window]).reshape(n_win, window)
    k = np.argmin(r, axis=1)
    xm = xs[np.arange(n_win), k]
    rm = r[np.arange(n_win), k]
    xc = xm - xm.mean()
    sxx = float(xc @ xc)
    if sxx == 0:
        return float(nominal_period_ns)
    db = float(xc @ (rm - rm.mean())) / sxx
    var_ls = noise_ns**2 / sxx
    var_prior = (nominal_period_ns * prior_ppm * 1e-6) ** 2
    w = var_prior / (var_prior + var_ls)
    return float(nominal_period_ns + w * db)


def lower_envelope_intercept(index: np.ndarray, t_ns: np.ndarray, period_ns: float,
                             start_index: int) -> float:
    """Intercept putting the line on the earliest receipts (receipt >= sample + latency).

    The k-th smallest residual rather than the smallest (k = n/1000, at most 3), so a few
    misnumbered items cannot pull the line; the lower tail is sharp, so this costs nothing.
    """
    r = np.asarray(t_ns, dtype=np.float64) - period_ns * (np.asarray(index, dtype=np.float64) - start_index)
    k = min(r.size // 1000, 3)
    return float(np.partition(r, k)[k]) if k else float(r.min())


def _candidate(prev_index: int, phase: int | None, modulus: int | None, u: float,
               lag: float = 0.0) -> int:
    """Index of the item after ``prev_index``, given its position ``u`` on the lower-envelope line.

    Receipt is never earlier than the line (causality) but can be several items later
    (bursts), so the true index lies in about ``[u - 3.5, u + 0.5]``. With phases
    (``modulus`` 4 for the MYO) the candidates are 4 apart and the largest one not above
    ``u + 0.5`` is taken: exact while bursts stay under 3.5 items. Without phases only
    time speaks: the index nearest ``u - lag`` (``lag`` = the median burst delay).
    """
    if modulus is None or phase is None:
        return max(prev_index + 1, int(round(u - lag)))
    first = prev_index + 1 + ((phase - (prev_index + 1)) % modulus)
    k = max(0, int(np.floor((u + 0.5 - first) / modulus)))
    return int(first + modulus * k)


def online_indices(t_ns, rate_hz: float, phase=None, modulus: int | None = None,
                   max_gap_ns: float = DEFAULT_MAX_GAP_S * 1e9) -> tuple[np.ndarray, np.ndarray]:
    """Indices and segment numbers exactly as the recorder assigns them (:class:`OnlineClock`,
    with its take-back of late bursts), for an offline refit of a whole stream."""
    oc = OnlineClock("x", rate_hz, modulus=modulus, max_gap_ns=max_gap_ns)
    t = np.asarray(t_ns, dtype=np.int64)
    for i in range(t.size):
        oc.add(int(t[i]), phase=None if phase is None else int(phase[i]))
    idx = np.asarray(oc._idx, dtype=np.int64)
    seg = np.zeros(t.size, dtype=np.int64)
    for g, pos in zip(oc.gaps, oc._gap_pos, strict=True):
        if g.kind == "segment_break":
            seg[pos:] += 1
    return idx, seg


def fit_segments(index: np.ndarray, t_ns: np.ndarray, seg: np.ndarray,
                 period_ns: float) -> list[Segment]:
    out = []
    for s in np.unique(seg):
        m = seg == s
        x, y = np.asarray(index)[m], np.asarray(t_ns, dtype=np.float64)[m]
        b = blended_slope(x, y, period_ns)
        a = lower_envelope_intercept(x, y, b, int(x[0]))
        out.append(Segment(int(x[0]), int(x[-1]), a, b, int(m.sum())))
    return out


def gaps_from_indices(stream: str, index: np.ndarray, t_ns: np.ndarray, seg: np.ndarray,
                      kind: str = "lost") -> list[Gap]:
    """Every place the index jumps by more than one (and every segment break)."""
    index = np.asarray(index)
    out: list[Gap] = []
    d = np.diff(index)
    for i in np.flatnonzero(d > 1):
        k = "segment_break" if seg[i + 1] != seg[i] else kind
        out.append(Gap(stream, int(index[i]), int(d[i] - 1), int(t_ns[i + 1]), k))
    return out


def model_from_fit(stream: str, rate_hz: float, index: np.ndarray, t_ns: np.ndarray,
                   seg: np.ndarray, segments: list[Segment], latency_ns: float,
                   gaps: list[Gap]) -> ClockModel:
    model = ClockModel(stream, rate_hz, latency_ns, segments)
    if len(index) == 0:
        return model
    corrected = model.time_of(index)
    resid = np.asarray(t_ns, dtype=np.float64) - corrected
    nominal = 1e9 / rate_hz
    w = np.array([s.n for s in segments], dtype=np.float64)
    period = float(np.average([s.period_ns for s in segments], weights=w))
    model.offset_ns = float(np.median(resid))
    model.drift_ppm = float((nominal / period - 1.0) * 1e6)
    dev = np.abs(resid - latency_ns - np.median(resid - latency_ns))
    model.residual_median_ns = float(np.median(dev))
    model.residual_p99_ns = float(np.percentile(dev, 99))
    model.residual_max_ns = float(dev.max())
    model.n_received = int(len(index))
    model.n_lost = int(sum(g.missing for g in gaps if g.kind != "segment_break"))
    model.n_gaps = len(gaps)
    return model


def fit_stream(stream: str, t_ns, rate_hz: float, phase=None, modulus: int | None = None,
               seq=None, latency_ns: float = 0.0,
               max_gap_ns: float = DEFAULT_MAX_GAP_S * 1e9) -> tuple[ClockModel, np.ndarray, list[Gap]]:
    """Offline fit of a whole stream: (model, index of every item, gaps).

    ``seq`` (a device counter) is used as the index where given; otherwise ``phase`` /
    ``modulus`` (MYO characteristics) and time decide it.
    """
    t = np.asarray(t_ns, dtype=np.int64)
    period = 1e9 / rate_hz
    if seq is not None:
        idx = np.asarray(seq, dtype=np.int64) - int(seq[0])
        seg = np.zeros(len(idx), dtype=np.int64)
        if len(idx) > 1:
            seg[1:] = np.cumsum((np.diff(t) > max_gap_ns) | (np.diff(idx) <= 0))
    else:
        idx, seg = online_indices(t, rate_hz, phase, modulus, max_gap_ns)
    segments = fit_segments(idx, t, seg, period) if len(idx) else []
    gaps = gaps_from_indices(stream, idx, t, seg, "lost" if modulus else "dropped")
    return model_from_fit(stream, rate_hz, idx, t, seg, segments, latency_ns, gaps), idx, gaps


def frame_drops(t_ns, rate_hz: float, seq=None, stream: str = "camera") -> list[Gap]:
    """Dropped camera frames: from the frame counter where there is one, else from time
    (an interval of about k periods means k-1 frames missing)."""
    t = np.asarray(t_ns, dtype=np.int64)
    if t.size < 2:
        return []
    if seq is not None:
        s = np.asarray(seq, dtype=np.int64)
        return [Gap(stream, int(s[i]), int(s[i + 1] - s[i] - 1), int(t[i + 1]), "dropped_frame")
                for i in np.flatnonzero(np.diff(s) > 1)]
    period = 1e9 / rate_hz
    k = np.rint(np.diff(t) / period).astype(np.int64)
    return [Gap(stream, int(i), int(k[i] - 1), int(t[i + 1]), "dropped_frame")
            for i in np.flatnonzero(k > 1)]


def flash_offset_ns(frame_times_ns, brightness, event_ns: float, window_ns: float = 1e9) -> float | None:
    """Residual offset of a camera from a sync flash: time of the first frame whose
    brightness jumps (mid-way between the baseline and the peak) minus the flash event's
    time. None when no jump is seen within ``window_ns`` after the event."""
    t = np.asarray(frame_times_ns, dtype=np.float64)
    b = np.asarray(brightness, dtype=np.float64)
    before = b[(t < event_ns) & (t > event_ns - window_ns)]
    after_m = (t >= event_ns - 0.2 * window_ns) & (t <= event_ns + window_ns)
    if before.size == 0 or not after_m.any():
        return None
    base, peak = float(np.median(before)), float(b[after_m].max())
    if peak - base < 20:
        return None
    cand = np.flatnonzero(after_m & (b > (base + peak) / 2))
    return float(t[cand[0]] - event_ns)


# -- causal version used while recording -------------------------------------------------
class OnlineClock:
    """Assigns indices and corrected times as items arrive (causal :func:`fit_stream`).

    The line is refitted every ``refit_every`` items over the current segment, so writing
    never waits for the end of the trial. The offline fit of the whole trial, stored in
    the file's metadata, is slightly better; both use the same method.
    """

    def __init__(self, stream: str, rate_hz: float, modulus: int | None = None,
                 latency_ns: float = 0.0, max_gap_ns: float = DEFAULT_MAX_GAP_S * 1e9,
                 refit_every: int = 16, hold: int = 40):
        self.stream = stream
        self.rate_hz = rate_hz
        self.period = 1e9 / rate_hz
        self.modulus = modulus
        self.latency_ns = latency_ns
        self.max_gap_ns = max_gap_ns
        self.refit_every = refit_every
        self._t: list[int] = []
        self._idx: list[int] = []
        self._seg_start = 0  # position in the lists where the current segment starts
        self._a = 0.0
        self._b = self.period
        self._d = 0.0  # median index lag of receipt behind the line (burst buffering)
        self._since_fit = 0
        self._seq0: int | None = None
        self._phase0: int | None = None
        self._gap_pos: list[int] = []  # position (in arrival order) of the item after each gap
        self.hold = hold
        self.revisions = 0
        self.seq_free = True  # indices come from time (and phases), so claims can be wrong
        self.gaps: list[Gap] = []
        self.n_received = 0

    def _refit(self) -> None:
        end = len(self._t)
        if self.seq_free:
            # a "lost run" still open to revision must not drag the envelope along, or it
            # could never be taken back: fit only on the items before the oldest such claim
            for g, pos in zip(self.gaps, self._gap_pos, strict=True):
                if g.kind == "lost" and g.missing >= (self.modulus or 1) and pos >= end - self.hold:
                    end = pos
                    break
        if end - self._seg_start < 2:
            self._since_fit = 0
            return
        x = np.asarray(self._idx[self._seg_start:end], dtype=np.float64)
        y = np.asarray(self._t[self._seg_start:end], dtype=np.float64)
        self._b = blended_slope(x, y, self.period)
        self._a = lower_envelope_intercept(x, y, self._b, int(x[0]))
        u = (y - self._a) / self._b + x[0]
        self._d = float(np.median(u[-256:] - x[-256:]))
        self._since_fit = 0

    def add(self, t_ns: int, phase: int | None = None, seq: int | None = None) -> tuple[int, int]:
        """Register one received item; returns ``(index, missing_before_it)``."""
        self.n_received += 1
        if phase is not None and self.modulus:
            if self._phase0 is None:
                self._phase0 = phase
            phase = (phase - self._phase0) % self.modulus
        if not self._t:
            if seq is not None:
                self._seq0 = seq
            self._t.append(t_ns)
            self._idx.append(0)
            self._a = float(t_ns)
            return 0, 0
        prev_i, prev_t = self._idx[-1], self._t[-1]
        new_segment = t_ns - prev_t > self.max_gap_ns
        if seq is not None and self._seq0 is not None:
            idx = seq - self._seq0
            if idx <= prev_i:  # counter restarted (device reopened)
                new_segment = True
                self._seq0 = seq - prev_i - 1 - int(round((t_ns - prev_t) / self.period - 1))
                idx = seq - self._seq0
        else:
            seg_x0 = self._idx[self._seg_start]
            u = (t_ns - self._a) / self._b + seg_x0
            lag = self._d
            if new_segment:
                u, lag = prev_i + (t_ns - prev_t) / self.period, 0.0
            idx = _candidate(prev_i, phase, self.modulus, u, lag)
            # arrived well before its index allows: a recent "lost run" was really a late
            # burst (host hiccup). Take the run back while it is still held.
            while not new_segment and self._too_early(u, lag, idx) and self._revise():
                prev_i = self._idx[-1]
                idx = _candidate(prev_i, phase, self.modulus, u, lag)
        missing = idx - prev_i - 1
        if new_segment:
            self._seg_start = len(self._t)
            self.gaps.append(Gap(self.stream, prev_i, missing, t_ns, "segment_break"))
            self._gap_pos.append(len(self._t))
        elif missing > 0:
            self.gaps.append(Gap(self.stream, prev_i, missing, t_ns,
                                 "lost" if self.modulus or seq is None else "dropped"))
            self._gap_pos.append(len(self._t))
        self._t.append(t_ns)
        self._idx.append(idx)
        self._since_fit += 1
        self.seq_free = seq is None
        if new_segment:
            self._a, self._d = float(t_ns), 0.0
        elif self._since_fit >= self.refit_every or len(self._t) - self._seg_start < 64:
            self._refit()
        return idx, missing

    def _too_early(self, u: float, lag: float, idx: int) -> bool:
        if self.modulus:
            return u + 0.5 < idx - 1.5
        return u - lag < idx - 1.0

    def _revise(self) -> bool:
        """Undo (one unit of) the most recent lost run if it is still within ``hold``."""
        unit = self.modulus or 1
        for k in range(len(self.gaps) - 1, -1, -1):
            g, pos = self.gaps[k], self._gap_pos[k]
            if pos < len(self._t) - self.hold:
                return False
            if g.kind == "lost" and g.missing >= unit:
                for i in range(pos, len(self._idx)):
                    self._idx[i] -= unit
                g.missing -= unit
                if g.missing == 0:
                    del self.gaps[k], self._gap_pos[k]
                self.revisions += 1
                self._refit()
                return True
        return False

    def index_at(self, position: int) -> int:
        """Index of the item that arrived ``position``-th (may change for ``hold`` items)."""
        return self._idx[position]

    def time_of(self, index: int) -> float:
        """Corrected host time of ``index`` under the current model (ns)."""
        x0 = self._idx[self._seg_start]
        return self._a + self._b * (index - x0) - self.latency_ns

    @property
    def offset_ns(self) -> float:
        """Current lateness of receipts behind corrected time (for the status line)."""
        return self._d * self._b + self.latency_ns

    @property
    def n_lost(self) -> int:
        return sum(g.missing for g in self.gaps if g.kind != "segment_break")

    def final_model(self) -> tuple[ClockModel, np.ndarray]:
        """Offline refit of everything seen (indices kept as assigned online)."""
        idx = np.asarray(self._idx, dtype=np.int64)
        t = np.asarray(self._t, dtype=np.int64)
        seg = np.zeros(len(idx), dtype=np.int64)
        starts = sorted({0} | {self._index_pos(g) for g in self.gaps if g.kind == "segment_break"})
        for s in starts[1:]:
            seg[s:] += 1
        segments = fit_segments(idx, t, seg, self.period) if len(idx) else []
        return model_from_fit(self.stream, self.rate_hz, idx, t, seg, segments,
                              self.latency_ns, self.gaps), idx

    def _index_pos(self, g: Gap) -> int:
        return self._gap_pos[self.gaps.index(g)]

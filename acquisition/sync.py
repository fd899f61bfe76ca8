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
whole stream offline with the same numbering; its :class:`~dataset.clock_model.ClockModel`
(a shared format, defined in ``dataset``) is what the trial file stores as metadata.
"""

from __future__ import annotations

from bisect import bisect_left, bisect_right
from collections import deque

import numpy as np

from acquisition.devices.numbering import lost_between
from acquisition.sync_numbering import (
    DEFAULT_COSTS,
    FixedLagNumbering,
    NumberingCosts,
    candidates,
    centre_hidden_runs,
    viterbi_numbering,
)
from dataset.clock_model import ClockModel, Gap, Segment

# a receipt gap longer than this starts a new segment: longer than any host stall (up to
# ~1 s, ending in a burst of the backlog), shorter than a reconnect
DEFAULT_MAX_GAP_S = 2.0
DRIFT_PRIOR_PPM = 100.0  # crystal tolerance: how far the slope may plausibly be from nominal
# no crystal is further off than this: a slope beyond it is a misnumbering dragging the line
# (a phantom lost run makes the items after it look early, the refit follows them, and the
# next on-time items look late: the numbering runs away), never drift
DRIFT_LIMIT_PPM = 3 * DRIFT_PRIOR_PPM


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
    # start from the nominal slope (the crystal is within ``prior_ppm``): the first trim
    # must not be tilted by the outliers it is there to find
    med0 = float(np.median(rm))
    keep = rm <= med0 + max(4 * 1.4826 * float(np.median(np.abs(rm - med0))), noise_ns)
    if keep.sum() < 2:
        keep = np.ones(n_win, dtype=bool)
    db = 0.0
    for _ in range(3):
        # windows inside a stall's backlog have no on-time item: their minimum is far above
        # the line and would tilt it; fit, drop them, fit again
        xk, rk = xm[keep], rm[keep]
        xc = xk - xk.mean()
        sxx = float(xc @ xc)
        if sxx == 0:
            return float(nominal_period_ns)
        db = float(xc @ (rk - rk.mean())) / sxx
        e = rm - db * xm
        med = float(np.median(e[keep]))
        mad = float(np.median(np.abs(e[keep] - med)))
        new = e <= med + max(4 * 1.4826 * mad, noise_ns)
        if new.sum() < 2 or np.array_equal(new, keep):
            break
        keep = new
    var_ls = noise_ns**2 / sxx
    var_prior = (nominal_period_ns * prior_ppm * 1e-6) ** 2
    w = var_prior / (var_prior + var_ls)
    lim = nominal_period_ns * DRIFT_LIMIT_PPM * 1e-6
    return float(nominal_period_ns + np.clip(w * db, -lim, lim))


def lattice_slope(index: np.ndarray, t_ns: np.ndarray, nominal_period_ns: float, window_s: float = 1.0,
                  step_ns: float = 1.5e6, prior_ppm: float = DRIFT_PRIOR_PPM) -> float | None:
    """Slope from the steps of a connection-event grid's staircase, or None (no steps).

    On a BLE connection-event grid a packet waits for the next event, and the sample times
    fall on a lattice of the grid (EMG every 10 ms on 15 ms events: waits in steps of
    5 ms), so the earliest receipts follow the *grid* (the host's clock: flat against the
    nominal period, whatever the crystal's drift) and step by a lattice step whenever the
    drift carries a sample past an event. Between steps the receipts carry nothing about
    the drift; at a step the earliest wait is zero: the samples' own line touches the
    staircase there, on its lower side (before a step up, after a step down). Two or more
    such corners give the line; one gives a point of it and bounds its slope (the line
    stays within one step below the staircase everywhere): the middle of those bounds.

    The staircase is each ``window_s`` window's 4th-earliest residual against the nominal
    period, as a running median of five windows (a stall's backlog or a latency tail moves
    one or two windows, never five); a step is a change of more than ``step_ns`` that
    holds for three windows on either side, all steps the same way."""
    x = np.asarray(index, dtype=np.float64)
    y = np.asarray(t_ns, dtype=np.float64)
    window = max(int(window_s * 1e9 / nominal_period_ns), 8)
    n_win = x.size // window
    if n_win < 10:
        return None
    r = y - nominal_period_ns * x
    rr = r[: n_win * window].reshape(n_win, window)
    kk = min(3, window // 8)
    j = np.argpartition(rr, kk, axis=1)[:, kk]
    px, pr = x[: n_win * window].reshape(n_win, window)[np.arange(n_win), j], rr[np.arange(n_win), j]
    # the running median where all five windows exist (an edge window alone is no step)
    level = np.median(np.lib.stride_tricks.sliding_window_view(pr, 5), axis=1)
    lx = px[2:-2]
    d = np.diff(level)
    big = np.flatnonzero(np.abs(d) > step_ns)
    if big.size == 0:
        return None
    # one step may spread over two neighbouring windows: keep the first of each run
    big = big[np.concatenate([[True], np.diff(big) > 1])]
    up = d[big] > 0
    if not (up.all() or (~up).all()):
        return None  # steps both ways: not a drifting lattice
    # a step holds: three windows on either side still differ by most of it
    for i, u in zip(big, up, strict=True):
        before, after = level[max(i - 2, 0):i + 1], level[i + 1:i + 4]
        held = (after.min() - before.max()) if u else (before.min() - after.max())
        if after.size < 2 or held < 0.5 * step_ns:
            return None
    corners = big if up[0] else big + 1  # the step's lower side
    cx, cr = lx[corners], level[corners]
    lim = nominal_period_ns * prior_ppm * 1e-6
    if corners.size >= 2:
        db = float(np.polyfit(cx, cr, 1)[0])
    else:
        step = float(abs(d[big[0]]))
        span = min(cx[0] - px[0], px[-1] - cx[0])
        if span <= 0:
            return None
        db = (1.0 if up[0] else -1.0) * min(step / span, lim) / 2
    return float(nominal_period_ns + np.clip(db, -3 * lim, 3 * lim))


def lower_envelope_intercept(index: np.ndarray, t_ns: np.ndarray, period_ns: float,
                             start_index: int) -> float:
    """Intercept putting the line on the earliest receipts (receipt >= sample + latency).

    The k-th smallest residual rather than the smallest (k = n/250, at most 3), so a few
    misnumbered items cannot pull the line; the lower tail is sharp, so this costs nothing.
    """
    r = np.asarray(t_ns, dtype=np.float64) - period_ns * (np.asarray(index, dtype=np.float64) - start_index)
    k = min(r.size // 250, 3)
    return float(np.partition(r, k)[k]) if k else float(r.min())


def plausible_items(index: np.ndarray, t_ns: np.ndarray, period_ns: float, window: int = 16,
                    span_s: float = 30.0, tol_periods: float = 2.0) -> np.ndarray:
    """Items whose numbering the line may be fitted on: not earlier than the local lower
    envelope of their neighbours by more than ``tol_periods``.

    No packet arrives before it was sampled, so an item far earlier than the earliest
    receipts around it (the median over ``span_s`` seconds of each ``window`` items'
    minimum: a majority, which a stall or congestion does not move down; the crystal moves
    it by at most 300 ppm x 15 s = 4.5 ms inside that span) is numbered too high: a
    phantom lost run the numbering being refitted claimed. Fitted on, such items drag the
    envelope (and the whole-trial slope) onto the wrong numbering, and the renumbering
    follows it instead of correcting it."""
    x = np.asarray(index, dtype=np.float64)
    y = np.asarray(t_ns, dtype=np.float64)
    n_win = x.size // window
    if n_win < 8:
        return np.ones(x.size, dtype=bool)
    r = y - period_ns * (x - x[0])
    mins = r[: n_win * window].reshape(n_win, window).min(axis=1)
    h = max(int(span_s * 1e9 / period_ns / window) // 2, 1)
    span = 2 * h + 1
    pad = np.concatenate([np.full(h, np.nan), mins, np.full(h, np.nan)])
    floor = np.nanmedian(np.lib.stride_tricks.sliding_window_view(pad, span), axis=1)
    per_item = floor[np.minimum(np.arange(x.size) // window, n_win - 1)]
    ok = r >= per_item - tol_periods * period_ns
    return ok if ok.sum() >= max(2, x.size // 2) else np.ones(x.size, dtype=bool)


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


def ref_brackets(t_ns, ref_t_ns, ref_index) -> tuple[np.ndarray, np.ndarray]:
    """Index of the other stream's packet received last strictly before, and first strictly
    after, each of these receipts (NaN where there is none). Receipts that tie say nothing
    about order (one host timestamp for several notifications)."""
    t = np.asarray(t_ns, dtype=np.int64)
    rt = np.asarray(ref_t_ns, dtype=np.int64)
    ri = np.asarray(ref_index, dtype=np.float64)
    if rt.size == 0:
        nan = np.full(t.size, np.nan)
        return nan, nan.copy()
    pl = np.searchsorted(rt, t, side="left")
    pr = np.searchsorted(rt, t, side="right")
    before = np.where(pl > 0, ri[np.maximum(pl - 1, 0)], np.nan)
    after = np.where(pr < rt.size, ri[np.minimum(pr, rt.size - 1)], np.nan)
    return before, after


def order_fit(index, before, after, ratio: int = 2, quantile: float = 0.9,
              max_slack: float = 4.0) -> tuple[int, float]:
    """``(c, slack)`` relating this stream's indices to the other's by arrival order.

    The MYO samples IMU packet ``k`` between EMG packets ``2k-1`` and ``2k`` (``ratio`` 2)
    on one crystal, and both ride one link, so an IMU packet received after EMG ``e0`` and
    before ``e1`` has ``e0 + 1 <= ratio * k + c <= e1``, where ``c`` ties the two
    numberings' origins. ``c`` is the integer that puts the most packets of ``index`` (a
    numbering of this stream, mostly right) inside their bounds; ``slack`` is the
    ``quantile`` of how far (in the other stream's packets) the others are outside, not
    counting those a whole packet of this stream off (misnumbered, not order noise): 0 where both ride the same
    connection events in ready order, a packet or two where their deliveries are
    independent."""
    k = np.asarray(index, dtype=np.float64)
    lo, hi = np.asarray(before, dtype=np.float64) + 1, np.asarray(after, dtype=np.float64)
    ok = np.isfinite(lo) & np.isfinite(hi)
    if ok.sum() < 8:
        return 0, np.inf
    k, lo, hi = k[ok], lo[ok], hi[ok]
    mid = np.median(0.5 * (lo + hi) - ratio * k)
    best = None
    for c in range(int(np.floor(mid)) - 3, int(np.ceil(mid)) + 4):
        z = ratio * k + c
        v = np.maximum(lo - z, 0) + np.maximum(z - hi, 0)
        key = (-int((v == 0).sum()), float(np.minimum(v, 2 * ratio).sum()))
        if best is None or key < best[0]:
            best = (key, c, v)
    _, c, v = best
    # a violation of ``ratio`` or more is this stream misnumbered by one (or more), not
    # order noise: it says nothing about the slack
    noise = v[v < ratio]
    return int(c), float(min(np.quantile(noise, quantile) if noise.size else max_slack, max_slack))


def order_bounds(before, after, c: int, slack: float, ratio: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Index range (``lo``, ``hi``; NaN: open) each packet's arrival order allows
    (:func:`order_fit`)."""
    lo = (np.asarray(before, dtype=np.float64) + 1 - slack - c) / ratio
    hi = (np.asarray(after, dtype=np.float64) + slack - c) / ratio
    return lo, hi


def renumber(t_ns, index, seg, rate_hz: float, phase=None, modulus: int | None = None,
             costs: NumberingCosts = DEFAULT_COSTS, rounds: int = 2, ref=None) -> np.ndarray:
    """Offline numbering of a whole counter-less stream, not inheriting online mistakes.

    Per segment: fit the schedule (lower envelope) on the current numbering, number every
    item afresh as the cheapest path under it (:func:`viterbi_numbering`: phase, lateness
    and loss costs, with the whole trial as look-ahead), refit, renumber. The schedule is
    fitted on the :func:`plausible_items` only, and the first round also tries schedules
    fitted on the first and on the last fifth alone, keeping the cheapest path, so a
    stretch of the starting numbering shifted by a phantom run is not inherited. The first item
    of each segment keeps its index (the origin); ``phase`` is relative to the first item's.    The first item's own place on the line is chosen like the others' (``free_start``):
    it may have been late itself.
    """
    t = np.asarray(t_ns, dtype=np.int64)
    idx = np.asarray(index, dtype=np.int64).copy()
    seg = np.asarray(seg)
    period = 1e9 / rate_hz
    rel = None
    if phase is not None and modulus:
        ph = np.asarray(phase, dtype=np.int64)
        rel = (ph - ph[0]) % modulus
    if ref is not None:
        before, after = ref_brackets(t, ref[0], ref[1])
    for s in np.unique(seg):
        m = np.flatnonzero(seg == s)
        if m.size < 2:
            continue
        y = t[m].astype(np.float64)
        bounds, origin = None, int(idx[m[0]])
        for r in range(rounds + (ref is not None)):
            x = idx[m].astype(np.float64)
            ok = plausible_items(x, y, period)
            # the first round also tries lines fitted on the first and on the last fifth
            # alone (a run of misnumbered items elsewhere cannot drag those) and keeps the
            # cheapest path: the starting numbering's mistakes are not inherited. With a
            # ``ref`` the other stream's arrival order re-derives the numbering instead
            # (cheapest-line choice before the bounds: all combined IMU 99.73 -> 99.08 %)
            fits = [ok]
            if r == 0 and m.size >= 400 and ref is None:
                q = np.arange(m.size)
                fits += [ok & (q < m.size // 5), ok & (q >= m.size - m.size // 5)]
            best = None
            for f in fits:
                if f.sum() < 2:
                    continue
                b = blended_slope(x[f], y[f], period)
                a = lower_envelope_intercept(x[f], y[f], b, int(x[0]))
                u = (y - a) / b + x[0]
                cand, cost = viterbi_numbering(u, int(idx[m[0]]), None if rel is None else rel[m], modulus,
                                               costs.max_late_s * rate_hz, costs, y, free_start=True,
                                               bounds=bounds, with_cost=True)
                if best is None or cost < best[1]:
                    best = (cand, cost)
            new = best[0]
            if ref is not None and r == 0:
                c, slack = order_fit(new, before[m], after[m], ref[2])
                if np.isfinite(slack):
                    bounds = order_bounds(before[m], after[m], c, slack, ref[2])
            elif np.array_equal(new, idx[m]):
                idx[m] = new
                break
            idx[m] = new
        if bounds is None:  # with bounds the arrival order has placed the hidden runs
            idx[m] = centre_hidden_runs(idx[m], y, modulus, costs.clump_s)
        else:  # the bounds placed the first item too: back to the segment's origin
            idx[m] -= idx[m[0]] - origin
    return idx


def renumber_points(written: np.ndarray, index: np.ndarray) -> list[list[int]]:
    """``[written, index - written]`` wherever that difference changes (none: ``[]``)."""
    w = np.asarray(written, dtype=np.int64)
    dlt = np.asarray(index, dtype=np.int64) - w
    if w.size == 0 or not dlt.any():
        return []
    ch = np.flatnonzero(np.diff(dlt)) + 1
    pts = [[int(w[0]), int(dlt[0])]] + [[int(w[i]), int(dlt[i])] for i in ch]
    return pts


def fit_segments(index: np.ndarray, t_ns: np.ndarray, seg: np.ndarray,
                 period_ns: float) -> list[Segment]:
    out = []
    for s in np.unique(seg):
        m = seg == s
        x, y = np.asarray(index)[m], np.asarray(t_ns, dtype=np.float64)[m]
        b = lattice_slope(x, y, period_ns)
        if b is None:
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
               max_gap_ns: float = DEFAULT_MAX_GAP_S * 1e9, ref=None) -> tuple[ClockModel, np.ndarray, list[Gap]]:
    """Offline fit of a whole stream: (model, index of every item, gaps).

    ``seq`` (a device counter) is used as the index where given; otherwise ``phase`` /
    ``modulus`` (MYO characteristics) and time decide it. ``ref``: see :func:`renumber`.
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
        if len(idx):
            idx = renumber(t, idx, seg, rate_hz, phase, modulus, ref=ref)
    segments = fit_segments(idx, t, seg, period) if len(idx) else []
    gaps = gaps_from_indices(stream, idx, t, seg, "lost" if modulus else "dropped")
    return model_from_fit(stream, rate_hz, idx, t, seg, segments, latency_ns, gaps), idx, gaps


def frame_drops(t_ns, rate_hz: float, seq=None, stream: str = "camera") -> list[Gap]:
    """Dropped camera frames: from the frame counter where there is one, else from time
    through the one estimator, :func:`acquisition.devices.numbering.lost_between` (an
    interval of about k periods means k-1 frames missing)."""
    t = np.asarray(t_ns, dtype=np.int64)
    if t.size < 2:
        return []
    if seq is not None:
        s = np.asarray(seq, dtype=np.int64)
        return [Gap(stream, int(s[i]), int(s[i + 1] - s[i] - 1), int(t[i + 1]), "dropped_frame")
                for i in np.flatnonzero(np.diff(s) > 1)]
    lost = [lost_between(float(d), 1e9 / rate_hz) for d in np.diff(t)]
    return [Gap(stream, i, n, int(t[i + 1]), "dropped_frame", int(t[i])) for i, n in enumerate(lost) if n]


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

    With a device counter (``seq``, cameras) the index is the counter. Without one (the
    MYO's EMG with its round-robin phase, its IMU with nothing) the index is the causal
    Viterbi path of :mod:`acquisition.sync_numbering`: final once ``hold`` later items have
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
        self._fixed_gap_pos: list[int] = []  # position (in arrival order) of the item after each gap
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
        self.ref_wait_ns = 0.6e9  # the longest an item waits for the ref (below the hold: 0.8 s)
        self.ref_fit_n = 39  # items of a segment numbered before the order bounds' fit (< hold)
        self._defer: deque = deque()  # (position, u, phase, t) not yet in the path
        self._brk: list[tuple[int, float, float]] = []  # (position, ref before, ref after)
        self._order: tuple[int, float] | None = None  # (c, slack) of the current segment
        self._pushed_in_seg = 1

    def _numbering(self, first_index: int) -> FixedLagNumbering:
        return FixedLagNumbering(first_index, self.hold, self.modulus, self._max_late, self.costs,
                                 self.max_hold, self.margin)

    @property
    def n_final(self) -> int:
        """How many items (in arrival order) have their final index: what may be written."""
        return self._win0

    # -- gaps ----------------------------------------------------------------------------
    def _provisional_gaps(self) -> tuple[list[Gap], list[int]]:
        gaps, pos = [], []
        for p in range(max(self._win0, 1), len(self._idx)):
            m = self._idx[p] - self._idx[p - 1] - 1
            if m > 0 and p not in self._seg_starts:
                gaps.append(Gap(self.stream, self._idx[p - 1], m, self._t[p], "lost"))
                pos.append(p)
        return gaps, pos

    @property
    def gaps(self) -> list[Gap]:
        """Every gap so far (those among the newest ``hold`` items may still change)."""
        return self._fixed_gaps + self._provisional_gaps()[0]

    @property
    def _gap_pos(self) -> list[int]:
        return self._fixed_gap_pos + self._provisional_gaps()[1]

    def _finalise(self, values: list[int]) -> None:
        for v in values:
            p = self._win0
            self._idx[p] = v
            m = v - self._idx[p - 1] - 1 if p else 0
            if m > 0 and p not in self._seg_starts:
                self._fixed_gaps.append(Gap(self.stream, self._idx[p - 1], m, self._t[p], "lost"))
                self._fixed_gap_pos.append(p)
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
            self._fixed_gap_pos.append(pos)
        elif missing > 0 and kind == "dropped":
            self._fixed_gaps.append(Gap(self.stream, self._idx[-1], missing, t_ns, kind))
            self._fixed_gap_pos.append(pos)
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
        if self._final is not None and self._final[0] == self.n_received:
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
        else:
            idx = online
        gaps = gaps_from_indices(self.stream, idx, t, seg, "lost" if self.seq_free else "dropped")
        segments = fit_segments(idx, t, seg, self.period) if len(idx) else []
        model = model_from_fit(self.stream, self.rate_hz, idx, t, seg, segments, self.latency_ns, gaps)
        model.renumbered = renumber_points(online, idx)
        self._final = (self.n_received, (model, idx))
        return model, idx

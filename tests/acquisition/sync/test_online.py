"""The recorder's causal clock (acquisition/sync/online.py), as written and as refitted, on exact, seeded simulator traces under host and link stress."""

from __future__ import annotations

import numpy as np
import pytest

from acquisition.sim.myo import MyoSimParams, simulate_myo
from acquisition.sync import OnlineClock, fit_stream


def _received(tr):
    rec = ~tr.emg_lost
    return rec, tr.emg_receipt_ns[rec], tr.emg_char[rec], tr.emg_true_ns[rec]


def test_online_clock_matches_offline_indices():
    tr = simulate_myo(20, MyoSimParams(loss=0.02, loss_run=0.5), seed=7, t0_ns=10**12)
    rec, r, ch, true = _received(tr)
    oc = OnlineClock("emg", 100.0, modulus=4, latency_ns=37e6)
    got = []
    for t, c in zip(r, ch, strict=True):  # as the recorder writes: once final
        oc.add(int(t), phase=int(c))
        got += [oc.index_at(i) for i in range(len(got), oc.n_final)]
    got += [oc.index_at(i) for i in range(len(got), oc.n_received)]
    packets = np.flatnonzero(rec)
    assert got == list(packets - packets[0])
    model, idx = oc.final_model()
    err = model.time_of(idx) - true[:, 1]
    assert np.median(np.abs(err)) < 0.5e6


def _stalled(tr, stalls_s=(0.12, 0.5, 3.0, 7.5, 12.2), stall_ms=(70, 60, 60, 150, 300)):
    """The host stops reading for a while (a busy machine), then takes the backlog at once."""
    r = tr.emg_receipt_ns.copy()
    t0 = int(r[r >= 0].min())
    for at, ms in zip(stalls_s, stall_ms, strict=True):
        a, b = t0 + int(at * 1e9), t0 + int(at * 1e9 + ms * 1e6)
        m = (r >= a) & (r < b)
        r[m] = b + np.arange(m.sum()) * 20_000  # all delivered together when the host wakes up
    return r


def test_a_late_burst_is_not_mistaken_for_lost_packets():
    tr = simulate_myo(15, MyoSimParams(loss=0.01), seed=4, t0_ns=10**12)
    r_all = _stalled(tr)
    rec = ~tr.emg_lost
    r, ch = r_all[rec], tr.emg_char[rec]
    packets = np.flatnonzero(rec)
    want = packets - packets[0]
    oc = OnlineClock("emg", 100.0, modulus=4, latency_ns=37e6)
    for t, c in zip(r, ch, strict=True):
        oc.add(int(t), phase=int(c))
    got = np.array([oc.index_at(i) for i in range(r.size)])
    assert np.array_equal(got, want)
    assert oc.revisions > 0  # the stalls did look like lost runs at first
    assert oc.n_lost == int(tr.emg_lost[packets[0]:packets[-1]].sum())
    model, idx, _g = fit_stream("emg", r, 100.0, phase=ch, modulus=4)
    assert np.array_equal(idx, want)


def test_imu_losses_from_time_alone():
    """The IMU has no sequence information: its losses are found from time only."""
    tr = simulate_myo(60, MyoSimParams(loss=0.01), seed=1, t0_ns=10**12)
    rec = ~tr.imu_lost
    r = tr.imu_receipt_ns[rec]
    packets = np.flatnonzero(rec)
    oc = OnlineClock("imu", 50.0, latency_ns=37e6)
    for t in r:
        oc.add(int(t))
    got = np.array([oc.index_at(i) for i in range(r.size)])
    assert np.mean(got == packets - packets[0]) > 0.99
    assert oc.n_lost == int(tr.imu_lost[packets[0]:packets[-1]].sum()) > 0
    err = np.array([oc.time_of(i) for i in got]) - tr.imu_true_ns[rec]
    assert np.median(np.abs(err)) < 1e6


STALLS = dict(stall_every_s=4.0, stall_s=(0.4, 1.0))


STRESS = {
    "stalls": STALLS,
    "conn_7.5ms": dict(quantised=True, conn_interval_ms=7.5),
    "conn_15ms": dict(quantised=True, conn_interval_ms=15.0),
    "pareto_tail": dict(tail="pareto", tail_prob=0.02, tail_ms=5.0, tail_sigma=0.67, tail_max_ms=400.0),
    "loss_runs": dict(loss=0.015, loss_run=0.0, loss_burst=0.002, loss_burst_len=(2, 12)),
    "drift_+100": dict(drift_ppm=100.0),
    "drift_-100": dict(drift_ppm=-100.0),
}


def _as_written(r, ch, rate, modulus, ref=None):
    """Indices and times as written online; ``ref = (emg receipts, characteristics)``: the
    IMU's clock has the EMG's as its order reference (the recorder's armband), both fed in
    receipt order."""
    oc = OnlineClock("s", rate, modulus=modulus, latency_ns=37e6)
    feed = iter(())
    if ref is not None:
        emg = OnlineClock("e", 100.0, modulus=4, latency_ns=37e6)
        oc.ref = emg
        feed = iter(zip(*ref, strict=True))
    pending = next(feed, None)
    idx, est = np.empty(r.size, dtype=np.int64), np.empty(r.size)
    done = 0
    for i in range(r.size):
        while pending is not None and pending[0] <= r[i]:
            emg.add(int(pending[0]), phase=int(pending[1]))
            pending = next(feed, None)
        oc.add(int(r[i]), phase=None if ch is None else int(ch[i]))
        if i == r.size - 1:
            oc.settle()
        # as the recorder writes: each item once its index is final, the rest at the end
        for j in range(done, r.size if i == r.size - 1 else oc.n_final):
            idx[j] = oc.index_at(j)
            est[j] = oc.time_of(idx[j])
        done = max(done, oc.n_final)
    return idx, est


def _goals(idx, est, want, true, lost_reported):
    err = est - true
    assert np.percentile(np.abs(err - np.median(err)), 99) < 2e6
    assert np.mean(idx - idx[0] == want - want[0]) >= 0.999
    lost_true = int(want[-1] - want[0] + 1 - want.size)
    assert abs(lost_reported - lost_true) <= max(0.02 * lost_true, 0)


@pytest.mark.parametrize("name", list(STRESS))
@pytest.mark.parametrize("stream", ["emg", "imu"])
def test_numbering_and_times_hold_under_stress(name, stream):
    p = MyoSimParams(**{"offset_ms": 37, "drift_ppm": 50, "jitter_ms": 2, "loss": 0.01, **STRESS[name]})
    tr = simulate_myo(15, p, seed=3, t0_ns=10**12)
    r, ch, want, true = tr.received(stream)
    rate, mod = (100.0, 4) if stream == "emg" else (50.0, None)
    re, ce, _, _ = tr.received("emg")
    idx, est = _as_written(r, ch, rate, mod, None if stream == "emg" else (re, ce))
    d = np.diff(idx)
    _goals(idx, est, want, true, int((d[d > 1] - 1).sum()))  # online, as the recorder writes
    ref = None if stream == "emg" else (re, fit_stream("emg", re, 100.0, phase=ce, modulus=4)[1], 2)
    m, idx, _g = fit_stream(stream, r, rate, phase=ch, modulus=mod, latency_ns=37e6, ref=ref)
    _goals(idx, m.time_of(idx), want, true, m.n_lost)  # offline, the model stored in the file


@pytest.mark.parametrize("name", list(STRESS))
def test_offline_imu_numbering_bounded_by_the_emg_meets_the_goals(name):
    """The IMU's offline refit with the EMG's arrival order as soft bounds (renumber's
    ``ref``), through OnlineClock.final_model as the recorder calls it."""
    p = MyoSimParams(**{"offset_ms": 37, "drift_ppm": 50, "jitter_ms": 2, "loss": 0.01, **STRESS[name]})
    tr = simulate_myo(15, p, seed=3, t0_ns=10**12)
    re, ch, _we, _ = tr.received("emg")
    r, _, want, true = tr.received("imu")
    emg, imu = OnlineClock("emg", 100.0, modulus=4, latency_ns=37e6), OnlineClock("imu", 50.0, latency_ns=37e6)
    imu.ref = emg
    for t, c in zip(re, ch, strict=True):
        emg.add(int(t), phase=int(c))
    for t in r:
        imu.add(int(t))
    m, idx = imu.final_model()
    _goals(idx, m.time_of(idx), want, true, m.n_lost)


def test_online_imu_at_30ms_bounded_by_the_emg_claims_no_phantom_losses():
    """Round three's miss: at a 30 ms connection interval deliveries are routinely 0-1.5
    IMU periods late and the causal path claimed phantom losses (29 % on index). With the
    EMG's arrival order as bounds it holds the index."""
    p = MyoSimParams(offset_ms=37, drift_ppm=50, jitter_ms=2, loss=0.01, quantised=True,
                     conn_interval_ms=30.0, max_per_event=8)
    tr = simulate_myo(15, p, seed=3, t0_ns=10**12)
    r, _, want, true = tr.received("imu")
    re, ce, _, _ = tr.received("emg")
    idx, est = _as_written(r, None, 50.0, None, (re, ce))
    assert np.mean(idx - idx[0] == want - want[0]) >= 0.995
    d = np.diff(idx)
    assert int((d[d > 1] - 1).sum()) == int(want[-1] - want[0] + 1 - want.size)


def test_a_one_second_stall_does_not_shift_the_numbering():
    """The reported bug: a backlog longer than the hold window used to be taken for a lost
    run (numbering shifted for the rest of the trial)."""
    tr = simulate_myo(12, MyoSimParams(stall_every_s=3.0, stall_s=(0.9, 1.0)), seed=5, t0_ns=10**12)
    r, ch, want, true = tr.received("emg")
    assert (np.diff(r) < 1e5).sum() > 200  # long bursts were delivered
    idx, est = _as_written(r, ch, 100.0, 4)
    assert np.array_equal(idx - idx[0], want - want[0])
    oc = OnlineClock("emg", 100.0, modulus=4)
    for t, c in zip(r, ch, strict=True):
        oc.add(int(t), phase=int(c))
    model, idx2 = oc.final_model()
    assert np.array_equal(idx2, want - want[0]) and model.renumbered == []
    assert model.n_lost == int(want[-1] - want[0] + 1 - want.size)


def test_a_backlog_longer_than_the_hold_after_a_single_loss_keeps_the_numbering():
    """A stall's backlog (longer than ``hold``) right after a loss the phase shows: while
    the backlog is still arriving its lateness is not known, so extending the loss by a
    round of four (to make the backlog look on time) must not be made final."""
    idx = np.concatenate([np.arange(20), np.arange(21, 300)])  # packet 20 lost
    t = 10**12 + idx * 10_000_000 + 3_000_000
    stall = (idx >= 21) & (idx < 90)  # the host reads nothing for 0.7 s, then all at once
    t[stall] = t[np.flatnonzero(stall)[-1] + 1] - 1_000_000 + np.arange(stall.sum()) * 20_000
    got, _est = _as_written(t.astype(np.int64), idx % 4, 100.0, 4)
    assert np.array_equal(got - got[0], idx)


@pytest.mark.parametrize("margin", [0.0, None])
def test_a_congested_link_longer_than_the_hold_is_not_taken_for_a_lost_run(margin):
    """A link whose queue keeps every packet 5-10 periods late for longer than ``hold``
    (skipped connection events): claiming a run of four makes each delivery look less late,
    so without waiting for a close rival path to be ruled out (``margin`` 0: final once
    ``hold`` old) the claim becomes final before the on-time packets after the queue could
    refute it; with the default it waits for them."""
    k = np.arange(600)
    late = np.full(k.size, 0.4)  # periods behind the line
    c = (k >= 250) & (k < 330)
    late[c] = 5.0 + 5.0 * ((k[c] - 250) % 6) / 5.0
    t = np.maximum.accumulate(10**12 + ((k + late) * 10_000_000).astype(np.int64))
    oc = OnlineClock("emg", 100.0, modulus=4, **({} if margin is None else {"margin": margin}))
    got = []
    for x, ph in zip(t, k % 4, strict=True):
        oc.add(int(x), phase=int(ph))
        got += [oc.index_at(i) for i in range(len(got), oc.n_final)]
    got = np.array(got + [oc.index_at(i) for i in range(len(got), oc.n_received)])
    right = np.array_equal(got - got[0], k)
    assert right == (margin is None)


def test_online_imu_order_origin_survives_a_congested_start():
    """The order bounds' origin used to be fitted on the segment's first 20 IMU packets;
    where the link was congested in those (seed 2 at 30 ms: packets 2-4 periods late) their
    numbering was one off, the origin with it, and every later packet was bounded one off
    (0.8 % on index). Fitted after 39 (still before any index is final) it holds."""
    p = MyoSimParams(offset_ms=37, drift_ppm=50, jitter_ms=2, loss=0.01, quantised=True,
                     conn_interval_ms=30.0, max_per_event=8)
    tr = simulate_myo(20, p, seed=2, t0_ns=10**12)
    r, _, want, _true = tr.received("imu")
    re, ce, _, _ = tr.received("emg")
    idx, _est = _as_written(r, None, 50.0, None, (re, ce))
    assert np.mean(idx - idx[0] == want - want[0]) >= 0.99


def test_written_times_stay_continuous_at_a_staircase_corner():
    """30 ms connection events, seed 6: 36 s in, the drift carries a sample past an event
    and the earliest receipts drop by a lattice step (10 ms). The numbering's envelope
    follows; the true line does not jump, and the written times no longer do either (their
    line moves at most as fast as a crystal drifts): no step between neighbours, online
    p99 10.6 -> 4.3 ms; and once the corner is seen the line turns to the corner's slope
    instead of creeping toward the new envelope at 100 ppm: 4.3 -> 1.1 ms, the last 20 s
    within 0.5 ms of the truth (up to 4.4 ms off before). The numbering is unchanged."""
    p = MyoSimParams(offset_ms=37, drift_ppm=50, jitter_ms=2, loss=0.01, quantised=True,
                     conn_interval_ms=30.0, max_per_event=8)
    tr = simulate_myo(60, p, seed=6, t0_ns=10**12)
    r, ch, want, true = tr.received("emg")
    idx, est = _as_written(r, ch, 100.0, 4)
    assert np.array_equal(idx - idx[0], want - want[0])
    err = est - true
    settled = r - r[0] > 3e9  # the line's first seconds settle freely (time_warmup_s)
    assert np.max(np.abs(np.diff(err[settled]))) < 1e6  # it jumped by 9 ms at the corner
    err = err - np.median(err)
    assert np.percentile(np.abs(err), 99) < 2e6
    assert np.max(np.abs(err[r - r[0] > 40e9])) < 1e6

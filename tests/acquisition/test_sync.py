"""Clock correction and gap detection on exact, seeded simulator traces."""

from __future__ import annotations

import numpy as np
import pytest

from acquisition.sim.myo import MyoSimParams, simulate_myo
from acquisition.sync import OnlineClock, fit_stream, flash_offset_ns, frame_drops
from dataset.clock_model import ClockModel


def _received(tr):
    rec = ~tr.emg_lost
    return rec, tr.emg_receipt_ns[rec], tr.emg_char[rec], tr.emg_true_ns[rec]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_offline_fit_finds_every_lost_packet_and_corrects_times(seed):
    p = MyoSimParams(offset_ms=37, drift_ppm=50, jitter_ms=2, loss=0.02, loss_run=0.6)
    tr = simulate_myo(30, p, seed=seed, t0_ns=5 * 10**12)
    rec, r, ch, true = _received(tr)
    model, idx, gaps = fit_stream("emg", r, 100.0, phase=ch, modulus=4, latency_ns=37e6)
    packets = np.flatnonzero(rec)
    assert np.array_equal(idx, packets - packets[0])  # every packet at its true index
    lost_between = int(tr.emg_lost[packets[0]:packets[-1]].sum())
    assert lost_between > 0 and model.n_lost == lost_between
    # runs of four or more (invisible to the characteristic round-robin) were injected too
    runs = np.diff(packets)
    assert (runs > 4).any()
    err = model.time_of(idx) - true[:, 1]
    assert np.median(np.abs(err)) < 0.5e6 and np.percentile(np.abs(err), 99) < 2e6
    assert abs(model.drift_ppm - 50) < 20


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


def test_clock_model_round_trips_through_metadata():
    tr = simulate_myo(5, MyoSimParams(), seed=1)
    _rec, r, ch, _ = _received(tr)
    m, _, _ = fit_stream("emg", r, 100.0, phase=ch, modulus=4, latency_ns=37e6)
    md = m.to_metadata()
    assert all(isinstance(v, str) for v in md.values())
    back = ClockModel.from_metadata(md)
    assert back.n_lost == m.n_lost and len(back.segments) == len(m.segments)
    assert np.allclose(back.time_of([0, 10, 400]), m.time_of([0, 10, 400]), atol=1e3)


def test_segments_break_at_long_gaps():
    t = np.concatenate([np.arange(100) * 10e6, 5e9 + np.arange(100) * 10e6]).astype(np.int64)
    m, idx, gaps = fit_stream("x", t, 100.0)
    assert len(m.segments) == 2
    assert [g.kind for g in gaps] == ["segment_break"]
    assert gaps[0].missing == 400


def test_frame_drops_from_counter_and_from_time():
    seq = np.array([0, 1, 2, 5, 6, 9])
    t = (seq * 33.3e6).astype(np.int64)
    by_seq = frame_drops(t, 30.0, seq)
    assert [(g.after_index, g.missing) for g in by_seq] == [(2, 2), (6, 2)]
    by_time = frame_drops(t, 30.0)
    assert [g.missing for g in by_time] == [2, 2]


def test_flash_offset():
    t = np.arange(60) * 33e6
    b = np.full(60, 50.0)
    b[31:34] = 230
    off = flash_offset_ns(t, b, event_ns=t[30] - 20e6)
    assert off == pytest.approx(t[31] - (t[30] - 20e6))
    assert flash_offset_ns(t, np.full(60, 50.0), t[30]) is None


@pytest.mark.parametrize("stamp", [0, 5, 1_797_105_405_959_668_068, 3 * 10**9])
@pytest.mark.parametrize("data", [b"", b"\xff\xd8" + bytes(range(256)) * 300])
def test_hand_built_compressed_image_matches_protobuf(stamp, data):
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

    from acquisition.mcap_io import encode_compressed_image

    ref = CompressedImage(frame_id="eye", data=data, format="jpeg")
    ref.timestamp.FromNanoseconds(stamp)
    got = encode_compressed_image(stamp, "eye", data, "jpeg")
    assert got == ref.SerializeToString()
    back = CompressedImage.FromString(got)
    assert back.data == data and back.timestamp.ToNanoseconds() == stamp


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


# -- host and link stresses (issue 11, item 3): numbering and times hold --------------------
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


def test_order_fit_finds_the_origin_and_no_slack_on_shared_connection_events():
    from acquisition.sync import order_bounds, order_fit, ref_brackets

    emg_t = np.arange(0, 200) * 10 + 5  # EMG packet e ready at 10 e + 5 (its second sample)
    imu_t = np.arange(3, 100) * 20  # IMU packet k at 20 k: between EMG 2k - 1 and 2k
    before, after = ref_brackets(imu_t, emg_t, np.arange(200))
    c, slack = order_fit(np.arange(97), before, after)
    assert (c, slack) == (6, 0.0)  # IMU 0 here is the device's IMU 3: 2 * 3 = 6
    lo, hi = order_bounds(before, after, c, slack)
    assert np.all(lo <= np.arange(97)) and np.all(np.arange(97) <= hi) and np.all(hi - lo < 1)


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


def test_offline_renumbering_is_recorded_where_it_differs():
    from acquisition.sync import renumber_points

    written = np.array([0, 1, 2, 7, 8, 9, 10])
    offline = np.array([0, 1, 2, 3, 8, 9, 10])
    pts = renumber_points(written, offline)
    m = ClockModel("emg", 100.0, renumbered=pts)
    assert list(m.index_of(written)) == list(offline)
    back = ClockModel.from_metadata({**m.to_metadata(), "segments": "[]"})
    assert back.renumbered == pts


def test_a_late_first_packet_does_not_shift_the_offline_numbering():
    """The first item of a segment keeps its index, but not its place on the line: one
    2.5 periods late used to make the numbering claim a phantom loss right after it."""
    from acquisition.sync_numbering import viterbi_numbering

    k = np.arange(200)
    u = k + 2.0 + 0.1 * (k % 3)  # the line (fitted on a numbering with a phantom) is 2 periods early
    u[0] = 2.6  # and the first delivery was late
    assert np.array_equal(viterbi_numbering(u, 0, free_start=True), k)
    assert (np.diff(viterbi_numbering(u, 0)) > 1).any()  # fixed on the origin: the phantom stays


def test_a_misnumbering_cannot_drag_the_slope_beyond_any_crystal():
    from acquisition.sync import DRIFT_LIMIT_PPM, blended_slope

    x = np.arange(4000, dtype=np.float64)
    y = x * 10e6 + 4 * 10e6 * (x // 150)  # a phantom run of four every 150 items
    b = blended_slope(x, y, 10e6)
    assert abs(b / 10e6 - 1) <= DRIFT_LIMIT_PPM * 1e-6 + 1e-12


# -- what is knowable (acquisition/sim/oracle.py) --------------------------------------------
def test_oracle_counts_a_hidden_loss_inside_one_backlog():
    from acquisition.sim.oracle import oracle_on_index, unidentifiable

    r = 10**9 + np.arange(11) * 20_000  # one backlog, 20 us apart
    w = np.concatenate([np.arange(5), np.arange(6, 12)])  # one lost after the fifth
    # one run, 10 gaps: packet j is right with probability max(j, 10 - j) / 10 at best
    assert unidentifiable(w, r) == pytest.approx(11 - 8.5)
    assert unidentifiable(w, r, modulus=4) == 0  # the phase shows a single loss
    w4 = np.concatenate([np.arange(5), np.arange(9, 15)])  # a run of four: phase-blind
    assert unidentifiable(w4, r, modulus=4) == pytest.approx(2.5)
    spread = 10**9 + np.arange(11) * 10_000_000  # on time: the receipts place it
    assert oracle_on_index(w, spread) == 1.0


def test_hidden_runs_go_to_the_middle_of_their_backlog():
    from acquisition.sync_numbering import centre_hidden_runs

    r = 10**9 + np.arange(11) * 20_000
    got = centre_hidden_runs(np.concatenate([np.arange(10), [14]]), r, modulus=4)
    assert list(np.diff(got)) == [1] * 5 + [5] + [1] * 4
    kept = np.concatenate([np.arange(5), np.arange(7, 13)])  # a run of two: pinned by phase
    assert np.array_equal(centre_hidden_runs(kept, r, modulus=4), kept)


def test_imu_numbering_in_stalls_reaches_the_oracle():
    """Where the index goal is out of reach by any numbering (losses inside backlogs), the
    offline numbering gets within 0.1 % of the best possible (an expectation: pooled)."""
    from acquisition.sim.oracle import unidentifiable

    p = MyoSimParams(offset_ms=37, drift_ppm=50, jitter_ms=2, loss=0.01, **STALLS)
    right, wrong_best, n = 0, 0.0, 0
    for seed in (1, 2, 3, 5, 7):
        tr = simulate_myo(20, p, seed=seed, t0_ns=10**12)
        r, _ch, want, _true = tr.received("imu")
        wrong_best += unidentifiable(want, r)
        m, idx, _g = fit_stream("imu", r, 50.0, latency_ns=37e6)
        right += int(np.sum(idx - idx[0] == want - want[0]))
        n += want.size
        assert m.n_lost == int(want[-1] - want[0] + 1 - want.size)
    bound = 1 - wrong_best / n
    assert bound < 0.999  # the index goal is unreachable here
    assert right / n >= bound - 0.001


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


@pytest.mark.parametrize("at", [0.8, 0.93])
def test_offline_renumbering_does_not_inherit_a_shifted_online_numbering(at):
    """The offline refit starts from the numbering written online. Where that was shifted
    by a phantom run for the last part of the trial (what a stall used to cause), the line
    fitted on it follows the shift (its slope pinned at the drift limit) and renumbering
    under that line kept it. Lines fitted on the first or last fifth alone, the cheapest
    path kept, re-derive the numbering from the whole trial."""
    from acquisition.sync import renumber

    p = MyoSimParams(offset_ms=37, drift_ppm=-100, jitter_ms=2, loss=0.015, loss_run=0.0, quantised=True,
                     conn_interval_ms=15.0, loss_burst=0.001, stall_every_s=5.0, stall_s=(0.1, 1.0),
                     **STRESS["pareto_tail"])
    tr = simulate_myo(60, p, seed=0, t0_ns=10**12)
    r, ch, want, _true = tr.received("emg")
    w = want - want[0]
    bad = w.copy()
    bad[int(at * w.size):] += 8
    idx = renumber(r, bad, np.zeros(r.size, dtype=np.int64), 100.0, ch, 4)
    assert np.mean(idx - idx[0] == w) >= 0.99


def test_the_stored_line_follows_the_crystal_not_the_connection_event_grid():
    """At 30 ms connection events the earliest EMG receipts follow the grid (the host's
    clock) and step by 10 ms where the crystal's drift carries a sample past an event;
    a fit through them took the grid's slope and put the step into the corrected times
    (p99 5.5 ms on this trace). The staircase's corners give the crystal's line."""
    from acquisition.sync import lattice_slope

    p = MyoSimParams(offset_ms=37, drift_ppm=50, jitter_ms=2, loss=0.01, quantised=True,
                     conn_interval_ms=30.0, max_per_event=8)
    tr = simulate_myo(60, p, seed=6, t0_ns=10**12)
    r, ch, want, true = tr.received("emg")
    m, idx, _g = fit_stream("emg", r, 100.0, phase=ch, modulus=4, latency_ns=37e6)
    assert np.array_equal(idx - idx[0], want - want[0])
    err = m.time_of(idx) - true
    assert np.percentile(np.abs(err - np.median(err)), 99) < 2e6
    # no grid, no staircase: the slope is left to the envelope fit
    t = (10**12 + np.arange(3000) * 10e6 * (1 - 50e-6) + np.abs(np.random.default_rng(0).normal(0, 2e6, 3000)))
    assert lattice_slope(np.arange(3000), t, 10e6) is None


def test_no_staircase_is_read_into_stalls_without_a_grid():
    """Host stalls without connection events: the earliest receipts drift smoothly, and a
    last window inside a backlog is no lattice step (seed 5: 2.97 ms p99 when it was)."""
    from acquisition.sync import lattice_slope

    p = MyoSimParams(offset_ms=37, drift_ppm=50, jitter_ms=2, loss=0.01, stall_every_s=5.0, stall_s=(0.1, 1.0))
    tr = simulate_myo(60, p, seed=5, t0_ns=10**12)
    r, ch, want, true = tr.received("emg")
    m, idx, _g = fit_stream("emg", r, 100.0, phase=ch, modulus=4, latency_ns=37e6)
    assert lattice_slope(idx, r, 10e6) is None
    err = m.time_of(idx) - true
    assert np.percentile(np.abs(err - np.median(err)), 99) < 0.5e6

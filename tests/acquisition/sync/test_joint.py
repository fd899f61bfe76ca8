"""The EMG's hidden runs placed by its IMU's arrival order (acquisition/sync/joint.py)."""

from __future__ import annotations

import numpy as np

from acquisition.sync.joint import spread_by_partner
from acquisition.sync.numbering import centre_hidden_runs, deliveries

EMG_NS, IMU_NS = 10_000_000, 20_000_000


def armband(lost_emg, lost_imu=(), stall=(1.0, 1.6), n_emg=300):
    """Receipts of one armband: EMG packet e ready at e x 10 ms, IMU k between EMG 2k - 1 and
    2k; on time (0.5 ms late) except a host stall, whose backlog comes 20 us apart in the order
    the packets became ready (one FIFO). Returns (EMG receipts, true EMG indices, IMU receipts,
    true IMU indices), arrival order."""
    ready = [(e * EMG_NS, 0, e) for e in range(n_emg) if e not in lost_emg]
    ready += [((2 * k - 0.5) * EMG_NS, 1, k) for k in range(1, n_emg // 2) if k not in lost_imu]
    ready.sort()
    a, b = (int(s * 1e9) for s in stall)
    t, last = [], -1
    for r, _, _ in ready:
        x = b if a <= r < b else r + 500_000
        last = max(x, last + 20_000)
        t.append(last)
    t = np.asarray(t, dtype=np.int64)
    src = np.array([s for _, s, _ in ready])
    idx = np.array([i for _, _, i in ready], dtype=np.int64)
    return t[src == 0], idx[src == 0], t[src == 1], idx[src == 1]


def test_a_hidden_four_goes_where_the_imu_packets_say():
    # EMG 120-123 lost inside the backlog of 1.0-1.6 s (EMG 100-159): the phase shows no loss
    et, ei, it, ii = armband(lost_emg=set(range(120, 124)))
    seg = np.zeros(et.size, dtype=np.int64)
    path = centre_hidden_runs(ei, et, modulus=4)  # the EMG alone: the run to the middle
    assert not np.array_equal(path, ei)
    fixed = spread_by_partner(path, et, seg, it, ii)
    assert np.array_equal(fixed, ei)
    # an IMU numbering off inside the backlog changes nothing: only its neighbours are read
    ii_off = ii.copy()
    inside = (it >= 1.6e9) & (it < 1.6e9 + 5_000_000)  # the backlog, handed over at 1.6 s
    assert inside.sum() > 20
    ii_off[inside] = 0
    assert np.array_equal(spread_by_partner(path, et, seg, it, ii_off), ei)


def test_nothing_moves_without_partner_packets_or_without_a_hidden_run():
    et, ei, it, ii = armband(lost_emg=set(range(120, 124)))
    seg = np.zeros(et.size, dtype=np.int64)
    path = centre_hidden_runs(ei, et, modulus=4)
    far = it[(it < 0.9e9) | (it > 1.7e9)], ii[(it < 0.9e9) | (it > 1.7e9)]
    assert np.array_equal(spread_by_partner(path, et, seg, *far), path)  # no IMU in the backlog
    et2, ei2, it2, ii2 = armband(lost_emg={130})  # a single loss: the phase already pins it
    assert np.array_equal(spread_by_partner(ei2, et2, np.zeros(et2.size, dtype=np.int64), it2, ii2), ei2)


def test_an_imu_loss_of_its_own_is_not_mistaken_for_the_emg_run():
    # IMU 70 lost too, inside the same backlog: the IMU's numbering carries the gap, the EMG's
    # run still goes to its own place (the cheapest of both)
    et, ei, it, ii = armband(lost_emg=set(range(120, 124)), lost_imu={70})
    seg = np.zeros(et.size, dtype=np.int64)
    path = centre_hidden_runs(ei, et, modulus=4)
    assert np.array_equal(spread_by_partner(path, et, seg, it, ii), ei)


def test_three_hidden_quanta_beside_a_single_loss():
    """A run of 12 (three quanta, phase-blind) and a single loss (phase-pinned) in one backlog,
    as all combined seed 1 had: the EMG alone merges them or centres the 12; the IMU splits them."""
    lost = set(range(110, 122)) | {140}
    et, ei, it, ii = armband(lost_emg=lost)
    seg = np.zeros(et.size, dtype=np.int64)
    merged = ei.copy()
    p140 = int(np.searchsorted(ei, 141))  # first packet after the single loss
    p110 = int(np.searchsorted(ei, 122))  # first packet after the run of 12
    merged[p110:p140] -= 12  # the 12 moved onto the single loss: a run of 13 there
    assert (np.diff(merged) - 1).max() == 13
    assert np.array_equal(spread_by_partner(merged, et, seg, it, ii), ei)
    assert np.array_equal(spread_by_partner(centre_hidden_runs(ei, et, modulus=4), et, seg, it, ii), ei)


def test_deliveries_are_runs_of_close_receipts():
    t = np.array([0, 10, 20, 1_000, 1_005, 5_000])
    assert deliveries(t, 50) == [(0, 2), (3, 4)]
    assert deliveries(t[:1], 50) == []

"""The swap test (acquisition/sim/oracle.py) and its simulator hook (``simulate_myo(imu_lost=)``)."""

from __future__ import annotations

import numpy as np
import pytest

from acquisition.sim.myo import MyoSimParams, simulate_myo
from acquisition.sim.oracle import imu_swap_bound, imu_swap_ties

T0 = 10**12
# the same draws, so the same IMU losses (101, 105, 132: all isolated) on both grids
GRID_30 = MyoSimParams(quantised=True, conn_interval_ms=30.0, max_per_event=8, loss=0.03)
GRID_7_5 = MyoSimParams(quantised=True, conn_interval_ms=7.5, loss=0.03)


def _same_receipts(a, b) -> bool:
    return (np.array_equal(a.emg_receipt_ns, b.emg_receipt_ns)
            and np.array_equal(a.received("imu")[0], b.received("imu")[0]))


def test_imu_lost_hook_is_off_by_default_and_replaces_only_the_mask():
    a = simulate_myo(3, GRID_30, seed=0, t0_ns=T0)
    same = simulate_myo(3, GRID_30, seed=0, t0_ns=T0, imu_lost=a.imu_lost)
    for f in ("emg_receipt_ns", "emg_lost", "emg_true_ns", "imu_receipt_ns", "imu_lost", "imu_true_ns"):
        assert np.array_equal(getattr(a, f), getattr(same, f))
    m = a.imu_lost.copy()
    m[101], m[100] = False, True
    b = simulate_myo(3, GRID_30, seed=0, t0_ns=T0, imu_lost=m)
    assert np.array_equal(b.imu_lost, m) and np.array_equal(b.emg_lost, a.emg_lost)
    assert b.imu_receipt_ns[101] >= 0 > b.imu_receipt_ns[100]
    with pytest.raises(ValueError):
        simulate_myo(3, GRID_30, seed=0, t0_ns=T0, imu_lost=m[:-1])


def test_a_loss_moved_within_one_connection_event_shows_in_the_arrival_order():
    """On a 30 ms grid IMU packets 101 and 102 ride one connection event, but the EMG packets
    that became ready between them (2k and 2k + 1, between IMU k and k + 1) ride it too, in
    the armband's queue order, and the host stamps every callback as it comes: which of the
    two was lost shows in where the received one sits among them."""
    a = simulate_myo(3, GRID_30, seed=0, t0_ns=T0)
    assert np.flatnonzero(a.imu_lost).tolist() == [101, 105, 132]
    for dst in (100, 102):
        m = a.imu_lost.copy()
        m[101], m[dst] = False, True
        assert not _same_receipts(a, simulate_myo(3, GRID_30, seed=0, t0_ns=T0, imu_lost=m))
    assert imu_swap_ties(3, GRID_30, seed=0, t0_ns=T0) == {}
    assert imu_swap_bound(3, GRID_30, seed=0, t0_ns=T0) == 1.0


def test_a_loss_with_no_emg_packet_between_cannot_be_seen():
    """With 20 % loss, seed 0 loses IMU 127 and the two EMG packets that became ready
    between IMU 127 and 128 (254, 255): moving the loss to 128 leaves the host's receipts
    the same on both streams, so the bound is below 1 by half a packet."""
    p = MyoSimParams(quantised=True, conn_interval_ms=30.0, max_per_event=8, loss=0.2)
    a = simulate_myo(3, p, seed=0, t0_ns=T0)
    assert a.imu_lost[127] and not a.imu_lost[126] and not a.imu_lost[128]
    assert a.emg_lost[254] and a.emg_lost[255] and not a.emg_lost[253] and not a.emg_lost[256]
    m = a.imu_lost.copy()
    m[127], m[128] = False, True
    assert _same_receipts(a, simulate_myo(3, p, seed=0, t0_ns=T0, imu_lost=m))
    assert imu_swap_ties(3, p, seed=0, t0_ns=T0) == {127: 2}
    n = int((a.imu_receipt_ns >= 0).sum())
    assert imu_swap_bound(3, p, seed=0, t0_ns=T0) == pytest.approx(1 - 0.5 / n)


def test_a_loss_whose_move_changes_the_receipts_keeps_the_bound_at_one():
    """The same losses on a 7.5 ms grid: every IMU packet has its own connection event, so
    moving a loss moves a receipt and the worlds are told apart."""
    a = simulate_myo(3, GRID_7_5, seed=0, t0_ns=T0)
    assert np.flatnonzero(a.imu_lost).tolist() == [101, 105, 132]
    for dst in (100, 102):
        m = a.imu_lost.copy()
        m[101], m[dst] = False, True
        assert not _same_receipts(a, simulate_myo(3, GRID_7_5, seed=0, t0_ns=T0, imu_lost=m))
    assert imu_swap_ties(3, GRID_7_5, seed=0, t0_ns=T0) == {}
    assert imu_swap_bound(3, GRID_7_5, seed=0, t0_ns=T0) == 1.0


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


def test_the_phase_oracle_does_not_know_a_run_of_five_from_a_four_and_a_one():
    """One backlog, a hidden run of 4 at gap 2 and a single (phase-pinned) loss at gap 7.
    The host sees one lost at gap 7 mod 4 and five in all: the four may sit in any gap,
    the pinned one's too (a run of 5), weighted by the loss model."""
    from acquisition.sim.oracle import loss_prior, unidentifiable_by_phase

    p = MyoSimParams(loss=0.015, loss_run=0.0, loss_burst=0.001, loss_burst_len=(2, 12))
    q = loss_prior(p)
    assert q[1] == pytest.approx(0.015) and q[5] == pytest.approx(0.001 / 11)
    r = 10**9 + np.arange(11) * 20_000
    lost = np.zeros(10, dtype=int)
    lost[2], lost[7] = 4, 1
    w = np.concatenate([[0], np.cumsum(lost + 1)])
    a, c = q[4], q[5] / q[1]  # a quantum in a free gap / on top of the pinned one
    W = 9 * a + c
    want = 0.0
    for j in range(11):
        p1 = (a * sum(1 for g in range(j) if g != 7) + c * (j > 7)) / W
        want += 1 - max(p1, 1 - p1)
    assert unidentifiable_by_phase(w, r, q) == pytest.approx(want)
    # a run of 5 at gap 7 gives the host the same receipts and characteristics: the same
    # expected count; the lengths-given oracle took that world for fully known
    from acquisition.sim.oracle import unidentifiable

    five = np.zeros(10, dtype=int)
    five[7] = 5
    w5 = np.concatenate([[0], np.cumsum(five + 1)])
    assert unidentifiable_by_phase(w5, r, q) == pytest.approx(want)
    assert unidentifiable(w5, r, 4) == 0 and unidentifiable(w, r, 4) > 0

"""Sync accuracy on the simulated MYO, one row per stress scenario, EMG and IMU.

Per scenario and stream, for the numbering and times as the recorder writes them online
(each packet once its index is final: ``hold`` newer ones arrived and no close rival
numbering is left) and for the offline refit stored in the file:
p99 |error| of the corrected times against the simulator's truth after removing one
constant offset (ms), the fraction of packets on their true index, and lost packets
reported / truly lost. Goals: p99 < 2 ms, >= 99.9 % on the true index, lost within 2 %.

``oracle``: the most packets any numbering from the host's observations could put on
their true index, in expectation (:mod:`acquisition.sim.oracle`: inside a delivery --
receipts less than 0.25 ms apart, e.g. a stall's backlog -- where a lost run sits is not
seen in time, except EMG runs of a length not divisible by 4, which the phase pins; the
bound is given the truth about everything else). For the IMU on a connection-event grid
(the quantised scenarios) it is the smaller of that and the swap test's bound
(:func:`acquisition.sim.oracle.imu_swap_bound`: an isolated lost IMU packet moved by a
slot, the same draws otherwise, that gives the host the same receipts on both streams
cannot be placed by any method). A row whose oracle is below 99.9 % cannot meet the index
goal by any method working from those receipts.

    .venv/bin/python bench/sync.py [--seconds 60] [--seeds 2] [--only NAME]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from acquisition.sim.myo import MyoSimParams, simulate_myo
from acquisition.sim.oracle import imu_swap_ties, swap_unidentifiable, unidentifiable
from acquisition.sync import OnlineClock, fit_stream

BASE = MyoSimParams(offset_ms=37.0, drift_ppm=50.0, jitter_ms=2.0, loss=0.01)
STALLS = dict(stall_every_s=5.0, stall_s=(0.1, 1.0))
TAIL = dict(tail="pareto", tail_prob=0.02, tail_ms=5.0, tail_sigma=0.67, tail_max_ms=400.0)
LOSS = dict(loss=0.015, loss_run=0.0, loss_burst=0.001, loss_burst_len=(2, 12))
SCENARIOS = {
    "baseline (today's default)": {},
    "stalls 0.1-1 s every ~5 s": STALLS,
    "conn. interval 7.5 ms": dict(quantised=True, conn_interval_ms=7.5),
    "conn. interval 15 ms": dict(quantised=True, conn_interval_ms=15.0),
    "conn. interval 30 ms": dict(quantised=True, conn_interval_ms=30.0, max_per_event=8),
    "Pareto latency tail": TAIL,
    "1.5 % loss + runs 2-12": LOSS,
    "drift +100 ppm": dict(drift_ppm=100.0),
    "drift -100 ppm": dict(drift_ppm=-100.0),
    "all combined (15 ms)": dict(quantised=True, conn_interval_ms=15.0, drift_ppm=-100.0,
                                 **STALLS, **TAIL, **LOSS),
}


def online(r, ch, rate, modulus, latency):
    """Index and corrected time of each packet as written (once final: ``OnlineClock.n_final``)."""
    oc = OnlineClock("s", rate, modulus=modulus, latency_ns=latency)
    idx = np.empty(r.size, dtype=np.int64)
    est = np.empty(r.size)
    done = 0
    for i in range(r.size):
        oc.add(int(r[i]), phase=None if ch is None else int(ch[i]))
        for j in range(done, oc.n_final):
            idx[j] = oc.index_at(j)
            est[j] = oc.time_of(idx[j])
        done = max(done, oc.n_final)
    for j in range(done, r.size):
        idx[j] = oc.index_at(j)
        est[j] = oc.time_of(idx[j])
    d = np.diff(idx)
    return idx, est, int((d[d > 1] - 1).sum())


def online_pair(re, ch, ri, latency):
    """The IMU as written when its clock has the EMG's as ``ref`` (the recorder's armband),
    both fed in receipt order."""
    emg = OnlineClock("e", 100.0, modulus=4, latency_ns=latency)
    oc = OnlineClock("s", 50.0, latency_ns=latency)
    oc.ref = emg
    idx = np.empty(ri.size, dtype=np.int64)
    est = np.empty(ri.size)
    order = np.argsort(np.concatenate([re, ri]), kind="stable")
    done = 0
    for k in order:
        if k < re.size:
            emg.add(int(re[k]), phase=int(ch[k]))
            continue
        oc.add(int(ri[k - re.size]))
        for j in range(done, oc.n_final):
            idx[j] = oc.index_at(j)
            est[j] = oc.time_of(idx[j])
        done = max(done, oc.n_final)
    oc.settle()
    for j in range(done, ri.size):
        idx[j] = oc.index_at(j)
        est[j] = oc.time_of(idx[j])
    d = np.diff(idx)
    return idx, est, int((d[d > 1] - 1).sum())


def score(idx, est, lost, want, true, lost_true):
    e = est - true
    e = np.abs(e - np.median(e)) / 1e6
    return np.percentile(e, 99), np.mean(idx - idx[0] == want - want[0]), lost / max(lost_true, 1)


def run(p: MyoSimParams, seconds: float, seeds: int) -> dict:
    out = {}
    emg_fit = {}  # seed -> (receipts, offline index) of the EMG: the IMU's order reference
    for stream, rate, mod in (("emg", 100.0, 4), ("imu", 50.0, None)):
        rows = {"online": [], "offline": []}
        wrong, swap_wrong, n_all = 0.0, 0.0, 0
        for seed in range(seeds):
            tr = simulate_myo(seconds, p, seed=seed, t0_ns=10**12)
            r, ch, want, true = tr.received(stream)
            wrong += unidentifiable(want, r, mod)
            if stream == "imu" and p.quantised:  # two simulations per isolated loss: grids only
                swap_wrong += swap_unidentifiable(imu_swap_ties(seconds, p, seed, 10**12, trace=tr))
            n_all += want.size
            lost_true = int(want[-1] - want[0] + 1 - want.size)
            if stream == "emg":
                idx, est, lost = online(r, ch, rate, mod, p.offset_ms * 1e6)
            else:
                idx, est, lost = online_pair(*emg_fit[seed][2:], r, p.offset_ms * 1e6)
            rows["online"].append((idx, est, lost, want, true, lost_true))
            ref = None if stream == "emg" else (*emg_fit[seed][:2], 2)
            m, idx, _g = fit_stream(stream, r, rate, phase=ch, modulus=mod, latency_ns=p.offset_ms * 1e6, ref=ref)
            if stream == "emg":
                emg_fit[seed] = (r, idx, r, ch)
            rows["offline"].append((idx, m.time_of(idx), m.n_lost, want, true, lost_true))
        for k, v in rows.items():
            cat = [np.concatenate([x[i] for x in v]) if i in (0, 1, 3, 4) else sum(x[i] for x in v)
                   for i in range(6)]
            # indices of different seeds start at 0 each: compare per seed, then pool
            p99 = np.percentile(np.concatenate([np.abs((x[1] - x[4]) - np.median(x[1] - x[4])) for x in v]),
                                99) / 1e6
            on_idx = np.mean(np.concatenate([x[0] - x[0][0] == x[3] - x[3][0] for x in v]))
            out[(stream, k)] = (p99, on_idx, cat[2], cat[5])
        out[(stream, "oracle")] = 1.0 - max(wrong, swap_wrong) / max(n_all, 1)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--only", default=None, help="run the scenarios whose name contains this")
    a = ap.parse_args()
    print(f"sync bench: {a.seeds} seeds x {a.seconds:.0f} s per scenario; base: offset {BASE.offset_ms} ms, "
          f"drift {BASE.drift_ppm} ppm, jitter {BASE.jitter_ms} ms, loss {BASE.loss:.0%}")
    print("p99 = p99 |error| after removing one constant offset; idx = packets on their true index; "
          "lost = reported/true")
    hdr = f"{'scenario':<28} {'stream':<4} {'online p99 ms':>13} {'idx':>8} {'lost':>13}   " \
          f"{'offline p99 ms':>14} {'idx':>8} {'lost':>13} {'oracle':>8}  goals"
    print(hdr)
    print("-" * len(hdr))
    t0 = time.perf_counter()
    for name, kw in SCENARIOS.items():
        if a.only and a.only not in name:
            continue
        res = run(replace(BASE, **kw), a.seconds, a.seeds)
        for stream in ("emg", "imu"):
            cells, ok = [], True
            for k in ("online", "offline"):
                p99, on_idx, lost, lost_true = res[(stream, k)]
                ratio = lost / max(lost_true, 1)
                ok &= p99 < 2 and on_idx >= 0.999 and abs(ratio - 1) <= 0.02
                cells.append(f"{p99:>13.3f} {on_idx:>8.2%} {f'{lost}/{lost_true}':>13}")
            orc = res[(stream, "oracle")]
            verdict = "met" if ok else "MISSED" if orc >= 0.999 else "MISSED (oracle < 99.9 %)"
            print(f"{name:<28} {stream:<4} {cells[0]}   {cells[1]:>37} {orc:>8.2%}  {verdict}")
    print(f"goals: p99 < 2 ms, >= 99.9 % on the true index, lost reported within 2 % of the truth "
          f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()

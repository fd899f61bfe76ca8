"""Sync accuracy on the simulated MYO, one row per stress scenario, EMG and IMU.

Per scenario and stream, for the numbering and times as the recorder writes them online
(each packet once its index is final: ``hold`` newer ones arrived and no close rival
numbering is left) and for the offline refit stored in the file (``final_model()`` of the
very clocks that numbered the trial online, the IMU's with its EMG's as ``ref``, as the
recorder's armband has them):
p99 |error| of the corrected times against the simulator's truth after removing one
constant offset (ms), the fraction of packets on their true index, and lost packets
reported / truly lost. Goals: the stored model p99 < 2 ms, online p99 < 3 ms, >= 99.9 % on
the true index, lost within 2 %. ``at oracle``: the index goal is out of the oracle's reach
(below) and the numbering is within 0.05 points of it; for an IMU row whose own-receipts
bound is the smaller (off a grid always) that bounds a numbering of the IMU's own receipts
only, not one that also uses the EMG's order, so there it proves nothing. ``bound`` (connection-event
grids): the p99 of the best causal clock, which cannot know the crystal's drift before the
staircase's first corner (:mod:`acquisition.sim.time_oracle`); ``at bound``: the online time
goal is out of reach.

``oracle``: the most packets any numbering from the host's observations could put on
their true index, in expectation (:mod:`acquisition.sim.oracle`: inside a delivery --
receipts less than 0.25 ms apart, e.g. a stall's backlog -- where a lost run sits is not
seen in time, except EMG runs of a length not divisible by 4, which the phase pins; the
bound is given the truth about everything else). For the IMU on a connection-event grid
(the quantised scenarios) it is the smaller of that and the swap test's bound
(:func:`acquisition.sim.oracle.imu_swap_bound`: an isolated lost IMU packet moved by a
slot, the same draws otherwise, that gives the host the same receipts on both streams
cannot be placed by any method). For the EMG it is the smaller of the first and a bound
handed only what the host can know of a backlog's hidden runs
(:func:`acquisition.sim.oracle.unidentifiable_by_phase`: every spread of the hidden
multiples of four over its gaps, a pinned gap's included, weighted by the loss model). A
row whose oracle is below 99.9 % cannot meet the index goal by any method working from
those receipts. Both EMG bounds read the EMG's receipts alone: the stored model also reads
where the IMU's packets sit among them (:func:`acquisition.sync.joint.spread_by_partner`),
which places hidden runs those bounds count as lost, so for the stored EMG they bound
nothing (the online numbering does not read the IMU).

    .venv/bin/python bench/sync.py [--seconds 60] [--seeds 2] [--first-seed 0] [--only NAME]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from acquisition.sim.myo import MyoSimParams, simulate_myo
from acquisition.sim.oracle import (
    imu_swap_ties,
    loss_prior,
    swap_unidentifiable,
    unidentifiable,
    unidentifiable_by_phase,
)
from acquisition.sim.time_oracle import causal_p99_ms, causal_time_errors
from acquisition.sync import OnlineClock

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


def recorded(re, ch, ri, latency):
    """Both streams as the recorder's armband handles them: the EMG clock and the IMU clock
    with the EMG's as ``ref``, fed in receipt order. Returns, per stream, (index and
    corrected time of each packet as written: once final, ``OnlineClock.n_final``; the
    rest at the end) and the clock, whose ``final_model()`` is the model the file stores."""
    emg = OnlineClock("e", 100.0, modulus=4, latency_ns=latency)
    imu = OnlineClock("s", 50.0, latency_ns=latency)
    imu.ref = emg
    out = {"emg": (emg, np.empty(re.size, dtype=np.int64), np.empty(re.size), [0]),
           "imu": (imu, np.empty(ri.size, dtype=np.int64), np.empty(ri.size), [0])}

    def written(name: str, upto: int) -> None:
        oc, idx, est, done = out[name]
        for j in range(done[0], upto):
            idx[j] = oc.index_at(j)
            est[j] = oc.time_of(idx[j])
        done[0] = max(done[0], upto)

    for k in np.argsort(np.concatenate([re, ri]), kind="stable"):
        if k < re.size:
            emg.add(int(re[k]), phase=int(ch[k]))
            written("emg", emg.n_final)
        else:
            imu.add(int(ri[k - re.size]))
            written("imu", imu.n_final)
    imu.settle()
    written("emg", re.size)
    written("imu", ri.size)
    return {name: (idx, est, oc) for name, (oc, idx, est, _d) in out.items()}


def lost_in(idx) -> int:
    d = np.diff(idx)
    return int((d[d > 1] - 1).sum())


def run(p: MyoSimParams, seconds: float, seeds: range, online_only: bool = False) -> dict:
    out = {}
    rows = {(s, k): [] for s in ("emg", "imu") for k in ("online", "offline")}
    wrong = {"emg": 0.0, "imu": 0.0}
    swap_wrong, by_phase, n_all = 0.0, 0.0, {"emg": 0, "imu": 0}
    causal = {"emg": [], "imu": []}  # the best causal clock's errors (grids: time_oracle)
    for seed in seeds:
        tr = simulate_myo(seconds, p, seed=seed, t0_ns=10**12)
        got = {s: tr.received(s) for s in ("emg", "imu")}
        rec = recorded(got["emg"][0], got["emg"][1], got["imu"][0], p.offset_ms * 1e6)
        for stream, mod in (("emg", 4), ("imu", None)):
            causal[stream].append(causal_time_errors(tr, stream))
            r, _ch, want, true = got[stream]
            n_all[stream] += want.size
            lost_true = int(want[-1] - want[0] + 1 - want.size)
            idx, est, oc = rec[stream]
            rows[(stream, "online")].append((idx, est, lost_in(idx), want, true, lost_true))
            if online_only:  # the written numbering and times only: no oracles, no stored model
                continue
            wrong[stream] += unidentifiable(want, r, mod)
            if stream == "emg":  # knowing only what the host knows of the hidden runs
                by_phase += unidentifiable_by_phase(want, r, loss_prior(p))
            m, fidx = oc.final_model()  # what the trial file stores
            rows[(stream, "offline")].append((fidx, m.time_of(fidx), m.n_lost, want, true, lost_true))
        if p.quantised and not online_only:  # two simulations per isolated IMU loss: grids only
            swap_wrong += swap_unidentifiable(imu_swap_ties(seconds, p, seed, 10**12, trace=tr))
    for (stream, k), v in rows.items():
        if not v:  # online_only: no stored rows
            out[(stream, k)] = None
            continue
        # indices of different seeds start at 0 each: compare per seed, then pool
        p99 = np.percentile(np.concatenate([np.abs((x[1] - x[4]) - np.median(x[1] - x[4])) for x in v]),
                            99) / 1e6
        on_idx = np.mean(np.concatenate([x[0] - x[0][0] == x[3] - x[3][0] for x in v]))
        out[(stream, k)] = (p99, on_idx, sum(x[2] for x in v), sum(x[5] for x in v))
    for stream, w in (("emg", max(wrong["emg"], by_phase)), ("imu", max(wrong["imu"], swap_wrong))):
        out[(stream, "oracle")] = None if online_only else 1.0 - w / max(n_all[stream], 1)
    for stream in ("emg", "imu"):
        out[(stream, "bound")] = causal_p99_ms(causal[stream]) if p.quantised else None
    return out


def verdict(p99: float, on_idx: float, ratio: float, oracle: float, p99_goal: float,
            bound: float | None = None) -> str:
    """``met``; ``at oracle`` where the index goal is out of any method's reach (oracle
    below 99.9 %) and this is within 0.05 points of the oracle; ``at bound`` where the time
    goal is (the causal bound at or above it); else ``MISSED``."""
    lost_ok = abs(ratio - 1) <= 0.02
    idx_ok = on_idx >= 0.999 or (oracle < 0.999 and on_idx >= oracle - 0.0005)
    time_ok = p99 < p99_goal or (bound is not None and bound >= p99_goal)
    if not (lost_ok and idx_ok and time_ok):
        return "MISSED"
    if on_idx < 0.999:
        return "at oracle"
    return "met" if p99 < p99_goal else "at bound"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--first-seed", type=int, default=0,
                    help="seeds first-seed .. first-seed + seeds - 1 (2 --seeds 7: the held-out seeds 2-8)")
    ap.add_argument("--only", default=None, help="run the scenarios whose name contains this")
    ap.add_argument("--online-only", action="store_true",
                    help="only what the recorder writes online (the oracles' columns and the stored "
                         "model left out: about 8x faster, for changes to the online clock)")
    a = ap.parse_args()
    seeds = range(a.first_seed, a.first_seed + a.seeds)
    print(f"sync bench: seeds {seeds.start}-{seeds.stop - 1} x {a.seconds:.0f} s per scenario; base: offset {BASE.offset_ms} ms, "
          f"drift {BASE.drift_ppm} ppm, jitter {BASE.jitter_ms} ms, loss {BASE.loss:.0%}")
    print("p99 = p99 |error| after removing one constant offset; idx = packets on their true index; "
          "lost = reported/true; bound = the best causal clock's p99 (grids only)")
    hdr = f"{'scenario':<28} {'stream':<4} {'online p99 ms':>13} {'idx':>8} {'lost':>9} {'bound':>6}   " \
          f"{'stored p99 ms':>13} {'idx':>8} {'lost':>9} {'oracle':>8}  goals: stored | online"
    print(hdr)
    print("-" * len(hdr))
    t0 = time.perf_counter()
    for name, kw in SCENARIOS.items():
        if a.only and a.only not in name:
            continue
        res = run(replace(BASE, **kw), a.seconds, seeds, online_only=a.online_only)
        for stream in ("emg", "imu"):
            orc, bound = res[(stream, "oracle")], res[(stream, "bound")]
            cells, marks = [], []
            for k, goal in (("online", 3.0), ("offline", 2.0)):
                if res[(stream, k)] is None:
                    cells.append(f"{'-':>13} {'-':>8} {'-':>9}")
                    marks.append("-")
                    continue
                p99, on_idx, lost, lost_true = res[(stream, k)]
                # without the oracle (--online-only) the index goal is 99.9 % for every row; the
                # stored EMG reads the IMU's order, which the EMG oracles do not: 99.9 % for it too
                bounded = orc is not None and not (stream == "emg" and k == "offline")
                marks.append(verdict(p99, on_idx, lost / max(lost_true, 1), orc if bounded else 1.0,
                                     goal, bound if k == "online" else None))
                cells.append(f"{p99:>13.3f} {on_idx:>8.2%} {f'{lost}/{lost_true}':>9}")
            b = "-" if bound is None else f"{bound:.2f}"
            o = "-" if orc is None else f"{orc:.2%}"
            print(f"{name:<28} {stream:<4} {cells[0]} {b:>6}   {cells[1]} {o:>8}  {marks[1]} | {marks[0]}")
    print(f"goals: stored p99 < 2 ms, online p99 < 3 ms; >= 99.9 % on the true index; lost reported within "
          f"2 % of the truth ({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()

"""Sync accuracy on the simulated MYO: 37 ms offset, 50 ppm drift, 2 ms jitter, 1 % loss.

Prints, per method, the median and 99th-percentile error of corrected EMG timestamps
against the simulator's ground truth and the fraction of lost packets detected. The raw
receipt time is the baseline (what you get without correction).

    .venv/bin/python bench/sync.py [--seconds 60] [--seeds 5]
"""

from __future__ import annotations

import argparse

import numpy as np

from acquisition.sim.myo import MyoSimParams, simulate_myo
from acquisition.sync import OnlineClock, fit_stream


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--seeds", type=int, default=5)
    a = ap.parse_args()
    p = MyoSimParams(offset_ms=37.0, drift_ppm=50.0, jitter_ms=2.0, loss=0.01)
    rows = {"raw receipt": [], "online (as written)": [], "offline (stored model)": []}
    lost_true = lost_found_on = lost_found_off = 0
    for seed in range(a.seeds):
        tr = simulate_myo(a.seconds, p, seed=seed, t0_ns=10**12)
        rec = ~tr.emg_lost
        r, ch, true = tr.emg_receipt_ns[rec], tr.emg_char[rec], tr.emg_true_ns[rec][:, 0]
        pk = np.flatnonzero(rec)
        lost_true += int(tr.emg_lost[pk[0]:pk[-1]].sum())
        rows["raw receipt"].append(r - true)
        oc = OnlineClock("emg", 100.0, modulus=4, latency_ns=p.offset_ms * 1e6)
        est = np.empty(r.size)
        for i, (t, c) in enumerate(zip(r, ch, strict=True)):
            oc.add(int(t), phase=int(c))
            j = i - oc.hold  # written once it is ``hold`` packets old, like the recorder
            if j >= 32:
                est[j] = oc.time_of(oc.index_at(j)) - 5e6
        for j in range(max(0, r.size - oc.hold), r.size):
            est[j] = oc.time_of(oc.index_at(j)) - 5e6
        for j in range(min(32, r.size)):
            est[j] = oc.time_of(oc.index_at(j)) - 5e6  # the warm-up packets, written after 32 arrived
        rows["online (as written)"].append(est - true)
        lost_found_on += oc.n_lost
        m, idx, _g = fit_stream("emg", r, 100.0, phase=ch, modulus=4, latency_ns=p.offset_ms * 1e6)
        rows["offline (stored model)"].append(m.time_of(idx) - 5e6 - true)
        lost_found_off += m.n_lost
    print(f"sync bench: {a.seeds} seeds x {a.seconds:.0f} s, offset {p.offset_ms} ms, drift {p.drift_ppm} ppm, "
          f"jitter {p.jitter_ms} ms, loss {p.loss:.0%}")
    print(f"{'method':<24} {'median |err| ms':>16} {'p99 |err| ms':>13} {'lost detected':>14}")
    found = {"raw receipt": None, "online (as written)": lost_found_on, "offline (stored model)": lost_found_off}
    for k, v in rows.items():
        e = np.abs(np.concatenate(v)) / 1e6
        f = found[k]
        det = "-" if f is None else f"{f}/{lost_true} ({f / max(lost_true, 1):.0%})"
        print(f"{k:<24} {np.median(e):>16.3f} {np.percentile(e, 99):>13.3f} {det:>14}")
    print("goals: median < 0.5 ms, p99 < 2 ms, 100 % of lost packets detected")


if __name__ == "__main__":
    main()

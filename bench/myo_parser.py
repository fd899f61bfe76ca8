"""MYO parser: notifications parsed per second on one core.

    python bench/myo_parser.py [--packets 200000] [--quick]

Rows: ``parse_emg`` and ``parse_imu`` on real byte strings (the protocol functions), and the
driver's whole per-notification path (parse + round-robin loss inference + bounded queue put)
for EMG and IMU, fed in round-robin order without BLE. The MYO sends 100 EMG notifications/s
(200 Hz, 2 samples each) and 50 IMU notifications/s; the issue budgets 400 notifications/s, and
the goal is >= 100x that (40,000/s) on one core for the full driver path.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from acquisition.drivers import myo_protocol as mp  # noqa: E402
from acquisition.drivers.myo import MyoArmband, MyoConfig  # noqa: E402

DEVICE_RATE = 400  # notifications/s, the budget (real: 100 EMG + 50 IMU)
GOAL = 100 * DEVICE_RATE


def timed(fn, n: int) -> float:
    t0 = time.perf_counter()
    fn(n)
    return n / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--packets", type=int, default=200_000)
    ap.add_argument("--quick", action="store_true", help="50,000 packets")
    args = ap.parse_args()
    n = 50_000 if args.quick else args.packets
    rng = np.random.default_rng(0)
    emg = [bytearray(rng.integers(-128, 128, 16, dtype=np.int8).tobytes()) for _ in range(1024)]
    imu = [bytearray(mp.encode_imu(rng.normal(size=4) / 2, rng.normal(size=3), rng.normal(size=3) * 100))
           for _ in range(1024)]

    def parse_emg(k):
        for i in range(k):
            mp.parse_emg(emg[i & 1023])

    def parse_imu(k):
        for i in range(k):
            mp.parse_imu(imu[i & 1023])

    band = MyoArmband(MyoConfig(queue_size=1024))

    def driver_emg(k):
        on = band._on_emg
        for i in range(k):
            on(i & 3, emg[i & 1023])

    def driver_imu(k):
        on = band._on_imu
        for i in range(k):
            on(None, imu[i & 1023])

    rows = [("parse_emg", timed(parse_emg, n)), ("parse_imu", timed(parse_imu, n)),
            ("driver EMG path", timed(driver_emg, n)), ("driver IMU path", timed(driver_imu, n))]
    print(f"{'path':18} {'packets/s':>12} {'us/packet':>10} {'x 400/s':>9} {'goal':>6}")
    for name, rate in rows:
        print(f"{name:18} {rate:12,.0f} {1e6 / rate:10.2f} {rate / DEVICE_RATE:9.0f} "
              f"{'OK' if rate >= GOAL else 'LOW':>6}")
    full = min(rows[2][1], rows[3][1])
    print(f"\nslowest full driver path: {full:,.0f}/s = {full / DEVICE_RATE:.0f}x the 400 notifications/s "
          f"budget (goal >= 100x): {'OK' if full >= GOAL else 'BELOW GOAL'}")


if __name__ == "__main__":
    main()

"""The drop-oldest queue between device threads and the recorder."""

from __future__ import annotations

import threading
import time

from acquisition.drivers.ringqueue import DropOldestQueue


def test_drops_oldest_when_full_and_reports_it():
    q = DropOldestQueue(3)
    assert [q.put(i) for i in range(5)] == [True, True, True, False, False]
    assert q.dropped == 2 and q.qsize() == 3
    assert [q.get(0) for _ in range(4)] == [2, 3, 4, None]


def test_get_waits_for_a_producer_and_times_out():
    q = DropOldestQueue(2)
    t0 = time.monotonic()
    assert q.get(0.05) is None and time.monotonic() - t0 >= 0.04
    threading.Timer(0.05, q.put, args=("x",)).start()
    assert q.get(2) == "x"

"""The sign-in throttle's policy, on a clock the test moves."""

from __future__ import annotations

import threading

import pytest

from labelling_app.throttle import FailureThrottle


class Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def test_locks_after_max_failures_until_the_oldest_ages_out():
    clk = Clock()
    th = FailureThrottle(max_failures=3, window_s=60, clock=clk)
    for dt in (0, 10, 10):
        clk.t += dt
        assert th.retry_after("a") == 0
        th.failure("a")
    assert th.retry_after("a") == pytest.approx(40)  # first failure at 1000, now 1020
    assert th.retry_after("b") == 0
    clk.t += 40
    assert th.retry_after("a") == 0  # the first failure left the window
    th.failure("a")
    assert th.retry_after("a") == pytest.approx(10)  # failures at 1010, 1020, 1060


def test_success_clears_and_old_entries_are_forgotten():
    clk = Clock()
    th = FailureThrottle(max_failures=2, window_s=5, clock=clk)
    th.failure("a")
    th.success("a")
    th.failure("a")
    assert th.retry_after("a") == 0
    th.failure("x")
    clk.t += 5
    assert th.retry_after("x") == 0 and "x" not in th._failures


def test_counts_are_exact_under_threads():
    th = FailureThrottle(max_failures=1000, window_s=60)
    workers = [threading.Thread(target=lambda: [th.failure("a") for _ in range(100)]) for _ in range(8)]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    assert len(th._failures["a"]) == 800 and th.retry_after("a") == 0
    for _ in range(200):
        th.failure("a")
    assert th.retry_after("a") > 0


@pytest.mark.parametrize("kw", [{"max_failures": 0}, {"window_s": 0}])
def test_bad_settings_are_refused(kw):
    with pytest.raises(ValueError, match="max_failures"):
        FailureThrottle(**kw)


def test_acquire_counts_before_the_check():
    """The try is counted when it is allowed, so parallel tries cannot all slip through."""
    clk = Clock()
    th = FailureThrottle(max_failures=5, window_s=60, clock=clk)
    allowed = []
    start = threading.Barrier(40)

    def worker():
        start.wait(timeout=10)
        allowed.append(th.acquire("a") == 0)

    ts = [threading.Thread(target=worker) for _ in range(40)]
    for t in ts:
        t.start()
    for t in ts:
        t.join(timeout=10)
    assert allowed.count(True) == 5 and th.acquire("a") == pytest.approx(60)
    th.success("a")  # a right password clears the record
    assert th.acquire("a") == 0

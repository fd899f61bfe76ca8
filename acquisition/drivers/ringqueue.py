"""A bounded, thread-safe queue that drops its *oldest* item when full.

The device threads must never block on a slow recorder, and when something has to go it
should be the stalest data. ``queue.Queue`` can do that only with a get-then-put dance (three
lock round trips per item once full); a ``deque(maxlen=...)`` under one condition does it in one.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import Generic, TypeVar

T = TypeVar("T")


class DropOldestQueue(Generic[T]):
    def __init__(self, maxsize: int):
        self.maxsize = max(1, int(maxsize))
        self._items: deque[T] = deque(maxlen=self.maxsize)
        self._cv = threading.Condition(threading.Lock())
        self.dropped = 0

    def put(self, item: T) -> bool:
        """Append ``item``; returns False when the oldest item was dropped to make room."""
        with self._cv:
            full = len(self._items) == self.maxsize
            if full:
                self.dropped += 1
            self._items.append(item)
            self._cv.notify()
        return not full

    def get(self, timeout: float | None = None) -> T | None:
        """Oldest item; waits up to ``timeout`` s (None: forever, 0: not at all); None if empty."""
        with self._cv:
            if not self._items and timeout != 0:
                deadline = None if timeout is None else time.monotonic() + timeout
                while not self._items:
                    left = None if deadline is None else deadline - time.monotonic()
                    if left is not None and left <= 0:
                        break
                    self._cv.wait(left)
            return self._items.popleft() if self._items else None

    def qsize(self) -> int:
        return len(self._items)

    def notify_all(self) -> None:
        """Wake every waiting reader (e.g. when the source stops)."""
        with self._cv:
            self._cv.notify_all()

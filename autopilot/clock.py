"""Clocks: everything below a process's node takes one as an argument, so tests step time by
hand. Wall-clock time guards links (heartbeats, timeouts); simulated time comes from the plant."""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    def now_s(self) -> float: ...

    def sleep(self, duration_s: float) -> None: ...


class MonotonicClock:
    """The machine's monotonic clock."""

    def now_s(self) -> float:
        return time.monotonic()

    def sleep(self, duration_s: float) -> None:
        if duration_s > 0:
            time.sleep(duration_s)


class FakeClock:
    """A clock that moves only when told (``advance``) or when ``sleep`` is called."""

    def __init__(self, start_s: float = 0.0):
        self.t_s = float(start_s)

    def now_s(self) -> float:
        return self.t_s

    def sleep(self, duration_s: float) -> None:
        self.advance(max(0.0, duration_s))

    def advance(self, duration_s: float) -> None:
        if duration_s < 0:
            raise ValueError("time does not run backwards")
        self.t_s += duration_s

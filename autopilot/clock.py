"""Clocks: everything below a process's node takes one as an argument, so tests step time by
hand. Wall-clock time guards links (heartbeats, timeouts); simulated time comes from the plant."""

from __future__ import annotations

import sys
import time
from typing import Protocol

TIMER_SLACK_NS = 1000  # see tighten_timer_slack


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


def tighten_timer_slack(slack_ns: int = TIMER_SLACK_NS) -> bool:
    """Let this process's sleeps end within ``slack_ns`` of their time (Linux's default timer
    slack, 50 us, lets the kernel wake a sleeper up to that late to batch wake-ups): a real-time
    pacer then sleeps closer to its deadline and spins less before it. True if it was set
    (Linux: prctl PR_SET_TIMERSLACK); elsewhere nothing changes."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes  # (only here: a lockstep process never needs it)
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(29, int(slack_ns), 0, 0, 0) == 0  # 29: PR_SET_TIMERSLACK
    except (OSError, AttributeError):
        return False

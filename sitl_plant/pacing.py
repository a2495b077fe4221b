"""Pacing policies of the plant process, on an injected ``Clock`` (wall time).

* ``SleepDebtPacer``: real-time mode with a speed factor, ArduPilot's ``sync_frame_time``
  scheme. Each step adds (target wall period - wall time since the last step) to a sleep debt;
  it sleeps only once the debt is worth a sleep (a few ms, so short periods are paced by
  occasional sleeps instead of many tiny ones), and a large negative debt (the machine fell
  behind) is clamped, so a slow patch is not followed by a burst of unpaced steps.
* ``LockstepPacer``: lockstep mode, where a step happens when the autopilot answers. What is
  left to time is the silence: after ``resend_after_s`` without an answer the last state is sent
  again (so a restarted or lossy autopilot can rejoin), after ``stall_after_s`` a stall is
  reported, and the report repeats every ``report_every_s`` while it lasts.

Both are pure policy: the node sleeps, sends and prints; these decide when.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from autopilot.clock import Clock


class SleepDebtPacer:
    """Keep simulated time at ``speed`` times wall time.

    Parameters
    ----------
    clock : wall clock (``now_s``, ``sleep``)
    speed : simulated seconds per wall second (> 0)
    min_sleep_s : sleep only when the debt exceeds this [s]
    max_lag_s : the most the pacer falls behind before it forgets the lag [s]
    """

    def __init__(self, clock: Clock, speed: float = 1.0, min_sleep_s: float = 0.002,
                 max_lag_s: float = 0.1):
        if not (math.isfinite(speed) and speed > 0):
            raise ValueError(f"speed factor must be a positive number, got {speed!r}")
        self.clock = clock
        self.speed = float(speed)
        self.min_sleep_s = min_sleep_s
        self.max_lag_s = max_lag_s
        self.debt_s = 0.0
        self.overruns = 0  # steps after which the debt was clamped (fell behind by max_lag_s)
        self._last_s = clock.now_s()

    def restart(self) -> None:
        """Forget the past (e.g. after a pause while no autopilot was connected)."""
        self.debt_s = 0.0
        self._last_s = self.clock.now_s()

    def pace(self, period_s: float) -> None:
        """Call once per simulated step of ``period_s``; sleeps as needed."""
        now = self.clock.now_s()
        self.debt_s += period_s / self.speed - (now - self._last_s)
        if self.debt_s < -self.max_lag_s:
            self.debt_s = -self.max_lag_s
            self.overruns += 1
        if self.debt_s > self.min_sleep_s:
            self.clock.sleep(self.debt_s)
            self.debt_s -= self.clock.now_s() - now
        self._last_s = self.clock.now_s()


class LockstepAction(Enum):
    WAIT = "wait"
    RESEND = "resend"  # send the last state again
    RESEND_AND_REPORT = "resend and report a stall"


@dataclass
class LockstepPacer:
    """When to resend the awaited state and report a stall, in wall time.

    ``sent()`` when a new state goes out, ``poll()`` whenever the node wakes up, and
    ``timeout_s()`` tells the node how long it may sleep before the next decision.
    """

    clock: Clock
    resend_after_s: float = 0.5
    stall_after_s: float = 2.0
    report_every_s: float = 5.0
    stalls: int = 0  # distinct stalls (each silence longer than stall_after_s counts once)
    _sent_s: float = 0.0
    _resent_s: float = 0.0
    _reported_s: float | None = None

    def __post_init__(self):
        self.sent()

    def sent(self) -> None:
        """A new state was sent: the silence starts now."""
        self._sent_s = self._resent_s = self.clock.now_s()
        self._reported_s = None

    def silence_s(self) -> float:
        """Wall time since the awaited state was first sent."""
        return self.clock.now_s() - self._sent_s

    def poll(self) -> LockstepAction:
        now = self.clock.now_s()
        if now - self._resent_s < self.resend_after_s:
            return LockstepAction.WAIT
        self._resent_s = now
        if now - self._sent_s >= self.stall_after_s and (
                self._reported_s is None or now - self._reported_s >= self.report_every_s):
            if self._reported_s is None:
                self.stalls += 1
            self._reported_s = now
            return LockstepAction.RESEND_AND_REPORT
        return LockstepAction.RESEND

    def timeout_s(self) -> float:
        """Wall time until ``poll`` may decide something new (>= 0)."""
        return max(0.0, self._resent_s + self.resend_after_s - self.clock.now_s())

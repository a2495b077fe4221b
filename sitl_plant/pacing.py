"""Pacing policies of the plant process, on an injected ``Clock`` (wall time).

* ``DeadlinePacer``: real-time mode with a speed factor (what the node uses). Step k is due at
  the absolute deadline t0 + sum of the wall periods (period / speed), so one late step does not
  shift the steps after it. It waits with a coarse sleep to ``spin_s`` before the deadline, then
  a short busy wait to the deadline itself (a sleep overshoots by 0.05-0.2 ms on an idle
  Linux machine with the default 50 us timer slack; the plant process tightens its slack to
  1 us, ``autopilot.clock.tighten_timer_slack``, and the 0.05 ms spin absorbs the rest: a
  spin of 0.3 ms at 250 Hz was 7.5 % of a core by itself, 0.1 ms 2.5 %; measured idle at x1,
  0.05 ms kept the lateness p50 at 0.002 ms where no spin gave 0.02 ms). A step late by up
  to ``max_lag_s`` is caught up: the next steps run back to back until the schedule is met
  again, so simulated time stays locked to wall time; a step later than that re-anchors the
  schedule at its own time instead (an overrun: the lag is slipped, counted and never caught
  up, so a long stall is not followed by a burst of unpaced steps). Periods shorter than a
  sleep (high speed factors) need no special case: the pacer then only spins, and the
  deadlines keep the speed exact.
  (It replaced ArduPilot's sleep-debt scheme, which released steps early by up to 1.3 ms at
  p99 rather than sleep less than its minimum, let sleeps overshoot unchecked, and after a
  long stall stayed behind and won the lag back in a burst.)
* ``LockstepPacer``: lockstep mode, where a step happens when the autopilot answers. What is
  left to time is the silence: after ``resend_after_s`` without an answer the last state is sent
  again (so a restarted or lossy autopilot can rejoin), after ``stall_after_s`` a stall is
  reported, and the report repeats every ``report_every_s`` while it lasts.

All are pure policy: the node sleeps, sends and prints; these decide when.

What real-time jitter means here: the lateness of each step, i.e. the wall time at which the
step starts minus its deadline (``DeadlinePacer.due_s``). A statistic of the wall period
between steps counts one late step twice (the long period, then the short one that catches up)
and every step of a catch-up once more, yet misses a lag that grows slowly (each period a
little long).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from autopilot.clock import Clock


class DeadlinePacer:
    """Release each step at its absolute deadline, simulated time at ``speed`` x wall time.

    Parameters
    ----------
    clock : wall clock (``now_s``, ``sleep``)
    speed : simulated seconds per wall second (> 0)
    spin_s : the last part of each wait is a busy wait on ``clock.now_s`` [s]; 0 = sleep only
    max_lag_s : the most lag that is caught up; a later step re-anchors the schedule [s]

    ``due_s`` is the deadline of the step just released (as scheduled, before any re-anchor),
    so its lateness is ``clock.now_s() - due_s``. ``overruns`` counts re-anchors and
    ``slipped_s`` the wall time they gave up (simulated time fell behind by that much).
    """

    def __init__(self, clock: Clock, speed: float = 1.0, spin_s: float = 0.00005,
                 max_lag_s: float = 0.1):
        self.clock = clock
        if not (math.isfinite(speed) and speed > 0):
            raise ValueError(f"speed factor must be a positive number, got {speed!r}")
        self.speed = float(speed)
        self.spin_s = spin_s
        self.max_lag_s = max_lag_s
        self.overruns = 0
        self.slipped_s = 0.0
        self.restart()

    def restart(self) -> None:
        """Anchor the schedule now (at the start, and after a pause with no autopilot)."""
        self.due_s = self._anchor_s = self.clock.now_s()

    def next_due_s(self, period_s: float) -> float:
        """The deadline of the step after the one running (before any re-anchor)."""
        return self._anchor_s + period_s / self.speed

    def pace(self, period_s: float) -> None:
        """Call after each step of ``period_s`` simulated seconds; returns when the next step is
        due (at once while catching up, or after re-anchoring a step later than max_lag_s)."""
        due = self.due_s = self._anchor_s = self.next_due_s(period_s)
        now = self.clock.now_s()
        if now - due > self.max_lag_s:
            self.overruns += 1
            self.slipped_s += now - due
            self._anchor_s = now  # later steps count from here: no burst to win the lag back
            return
        if due - now > self.spin_s:
            self.clock.sleep(due - now - self.spin_s)
        if self.spin_s > 0:
            while self.clock.now_s() < due:
                pass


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

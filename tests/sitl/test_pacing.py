"""The real-time pacing policy (``sitl_plant.pacing.DeadlinePacer``) on a fake wall clock: steps
are released on an absolute schedule, a late step is caught up without shifting the steps after
it, a step too late to catch up re-anchors the schedule instead of causing a burst, and speed
factors above 1 keep their speed exactly, also when the wall period is shorter than a sleep."""

from __future__ import annotations

import pytest

from autopilot.clock import FakeClock
from sitl_plant.pacing import DeadlinePacer

PERIOD_S = 0.004  # the default control period
US = 1e-6


class RecordingClock(FakeClock):
    """A fake clock that records its sleeps; with ``tick_s`` every reading advances it (so a
    busy wait on it ends, as on a real clock)."""

    def __init__(self, tick_s: float = 0.0):
        super().__init__()
        self.tick_s = tick_s
        self.sleeps: list[float] = []

    def now_s(self) -> float:
        self.t_s += self.tick_s
        return self.t_s

    def sleep(self, duration_s: float) -> None:
        self.sleeps.append(duration_s)
        super().sleep(duration_s)


def _fly(pacer: DeadlinePacer, clock: FakeClock, work_s: list[float]) -> list[float]:
    """Release times of the steps after the first, each step taking ``work_s[k]`` of wall time."""
    released = []
    for w in work_s:
        clock.advance(w)
        pacer.pace(PERIOD_S)
        released.append(clock.t_s)
    return released


def test_steps_are_released_on_their_absolute_deadlines_whatever_each_step_costs():
    clock = RecordingClock()
    pacer = DeadlinePacer(clock, speed=1.0, spin_s=0.0)
    work = [0.0001, 0.003, 0.0005, 0.0039, 0.002] * 40  # all within the period
    released = _fly(pacer, clock, work)
    assert released == pytest.approx([(k + 1) * PERIOD_S for k in range(len(work))], abs=1e-9)
    assert pacer.overruns == 0


def test_a_late_step_is_caught_up_without_shifting_the_steps_after_it():
    clock = RecordingClock()
    pacer = DeadlinePacer(clock, speed=1.0, spin_s=0.0, max_lag_s=0.1)
    work = [0.0005] * 10 + [0.011] + [0.0005] * 20  # step 10 takes 11 ms: 7 ms late
    released = _fly(pacer, clock, work)
    due = [(k + 1) * PERIOD_S for k in range(len(work))]
    late_ms = [round((r - d) * 1e3, 6) for r, d in zip(released, due)]
    # THEN the steps before are on time, the late one and a short catch-up after it are late,
    # each by less than the one before (the catch-up runs steps back to back: 3.5 ms gained a
    # step), and from then on every step is on its original deadline again
    assert late_ms[:10] == [0.0] * 10
    assert late_ms[10:13] == pytest.approx([7.0, 3.5, 0.0], abs=1e-6)
    assert late_ms[13:] == pytest.approx([0.0] * 18, abs=1e-6)
    assert pacer.overruns == 0 and pacer.slipped_s == 0.0


def test_a_step_too_late_to_catch_up_re_anchors_the_schedule_instead_of_a_burst():
    clock = RecordingClock()
    pacer = DeadlinePacer(clock, speed=1.0, spin_s=0.0, max_lag_s=0.1)
    _fly(pacer, clock, [0.0005] * 5)
    clock.advance(1.0)  # a one-second hiccup during a step
    pacer.pace(PERIOD_S)
    hiccup_end_s = clock.t_s
    # THEN it counts as one overrun, the lag is given up (not caught up) ...
    assert pacer.overruns == 1
    assert pacer.slipped_s == pytest.approx(1.0 - PERIOD_S, abs=1e-9)
    # ... and the next steps keep the period from there: no step released early to win it back
    released = _fly(pacer, clock, [0.0005] * 10)
    assert released == pytest.approx([hiccup_end_s + (k + 1) * PERIOD_S for k in range(10)],
                                     abs=1e-9)
    assert pacer.overruns == 1


def test_the_due_time_of_a_re_anchored_step_is_its_original_deadline():
    # the node measures lateness against due_s: a step that forced a re-anchor shows its lag
    clock = RecordingClock()
    pacer = DeadlinePacer(clock, speed=1.0, spin_s=0.0, max_lag_s=0.02)
    clock.advance(0.05)
    pacer.pace(PERIOD_S)
    assert clock.now_s() - pacer.due_s == pytest.approx(0.05 - PERIOD_S)


@pytest.mark.parametrize("speed", [1.0, 3.0, 5.0, 20.0])
def test_speed_factors_keep_their_speed_also_when_the_wall_period_is_shorter_than_a_sleep(speed):
    clock = RecordingClock()
    pacer = DeadlinePacer(clock, speed=speed, spin_s=0.0)
    work_s = 0.0001  # 0.1 ms a step: x20 leaves 0.1 ms of a 0.2 ms wall period
    _fly(pacer, clock, [work_s] * 1000)  # 4 s of simulated time
    assert clock.now_s() == pytest.approx(4.0 / speed, rel=1e-9)
    assert pacer.overruns == 0


def test_a_speed_the_machine_cannot_keep_is_slipped_in_bounded_steps_not_a_runaway_lag():
    clock = RecordingClock()
    pacer = DeadlinePacer(clock, speed=10.0, spin_s=0.0, max_lag_s=0.01)
    _fly(pacer, clock, [0.001] * 1000)  # 1 ms a step for a 0.4 ms wall period
    # THEN the plant runs as fast as it can (1 ms a step, never sleeping) and the lag never
    # exceeds max_lag_s: it is given up in overruns, each slipping a little over 10 ms
    assert clock.now_s() == pytest.approx(1.0)
    assert clock.sleeps == []
    assert pacer.overruns > 50
    assert 0.01 < pacer.slipped_s / pacer.overruns <= 0.0106
    assert pacer.slipped_s == pytest.approx(0.6, abs=0.011)


def test_the_wait_is_a_sleep_to_shortly_before_the_deadline_then_a_busy_wait_to_it():
    clock = RecordingClock(tick_s=1 * US)  # every reading of the clock takes 1 us
    pacer = DeadlinePacer(clock, speed=1.0, spin_s=0.0003)
    released = _fly(pacer, clock, [0.001] * 50)
    # THEN each wait sleeps until 0.3 ms before the deadline (never past it) ...
    assert len(clock.sleeps) == 50
    assert all(s == pytest.approx(PERIOD_S - 0.001 - 0.0003, abs=5 * US) for s in clock.sleeps)
    # ... and the busy wait releases the step within a clock reading of its deadline
    for k, r in enumerate(released):
        assert 0.0 <= r - (k + 1) * PERIOD_S <= 3 * US


def test_a_step_due_within_the_spin_time_is_not_slept_for():
    clock = RecordingClock(tick_s=1 * US)
    pacer = DeadlinePacer(clock, speed=1.0, spin_s=0.0003)
    _fly(pacer, clock, [PERIOD_S - 0.0002])  # 0.2 ms left: less than the spin time
    assert clock.sleeps == []
    assert clock.t_s >= PERIOD_S


def test_restart_anchors_the_schedule_at_the_restart():
    clock = RecordingClock()
    pacer = DeadlinePacer(clock, speed=1.0, spin_s=0.0)
    clock.advance(5.0)  # e.g. waiting for the autopilot to appear
    pacer.restart()
    released = _fly(pacer, clock, [0.001] * 3)
    assert released == pytest.approx([5.0 + (k + 1) * PERIOD_S for k in range(3)], abs=1e-9)
    assert pacer.overruns == 0


@pytest.mark.parametrize("speed", [0.0, -1.0, float("nan"), float("inf")])
def test_a_speed_factor_must_be_a_positive_number(speed):
    with pytest.raises(ValueError):
        DeadlinePacer(FakeClock(), speed=speed)

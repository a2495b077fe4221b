"""The control loop's statistics (the node keeps one ``LoopStats``; pure: the node measures and
records): ticks, simulated period, compute time per tick (wall time, which on a busy machine
includes the time others ran, and the loop's own CPU time), overruns, and the counts of what
the loop refused or survived. ``heli-sitl`` prints ``summary()`` at exit; ``named_values`` are
sent once per simulated second as NAMED_VALUE_FLOAT."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class LoopStats:
    """Control-loop statistics: ticks, simulated period, compute time per tick (wall time,
    which on a busy machine includes the time others ran, and the loop's own CPU time) and
    overruns."""

    ticks: int = 0
    period_us: int = 0
    compute_s_max: float = 0.0
    compute_s_sum: float = 0.0
    cpu_s_sum: float = 0.0
    cpu_ticks: int = 0  # the ticks whose CPU time was measured (a sample: see ``record``)
    work_s_sum: float = 0.0  # wall time of the loop's passes but their waits: per tick, all
    # the loop does for it (decode, tick, answer, telemetry, failsafes, ground links)
    overruns: int = 0  # ticks whose compute took longer than the wall period (period/speed)
    bad_frames: int = 0
    handler_errors: int = 0
    foreign_hil: int = 0  # datagrams on the HIL socket from anyone but the plant: dropped
    warnings_suppressed: int = 0  # repeated refusal STATUSTEXTs not sent (rate limit)

    def record(self, compute_s: float, period_s: float, cpu_s: float | None = None) -> None:
        """One tick: its wall compute time, the wall period it must fit in, and its CPU time
        when measured (the node samples it: reading a thread's CPU clock is a system call)."""
        self.ticks += 1
        self.compute_s_sum += compute_s
        if cpu_s is not None:
            self.cpu_s_sum += cpu_s
            self.cpu_ticks += 1
        self.compute_s_max = max(self.compute_s_max, compute_s)
        if compute_s > period_s:
            self.overruns += 1

    def summary(self) -> str:
        mean_us = 1e6 * self.compute_s_sum / max(self.ticks, 1)
        cpu_us = 1e6 * self.cpu_s_sum / max(self.cpu_ticks, 1)
        return (f"loop: {self.ticks} ticks at {1e6 / max(self.period_us, 1):.0f} Hz, compute "
                f"mean {mean_us:.0f} us max {1e6 * self.compute_s_max:.0f} us (CPU mean "
                f"{cpu_us:.0f} us), loop work per tick mean "
                f"{1e6 * self.work_s_sum / max(self.ticks, 1):.0f} us, "
                f"{self.overruns} overruns, {self.bad_frames} bad frames, "
                f"{self.handler_errors} handler errors, {self.foreign_hil} foreign HIL "
                f"datagrams, {self.warnings_suppressed} repeated warnings suppressed")

    def named_values(self, controller_errors: int) -> dict[str, float]:
        """NAMED_VALUE_FLOAT names (at most 10 characters; MAVProxy, QGC and scripts show
        these) and values: CTL_HZ the control rate, CTL_MEANUS / CTL_MAXUS the compute time per
        tick [us], CTL_OVERRN ticks whose compute exceeded the period, CTL_ERRORS handler and
        controller errors."""
        return {"CTL_HZ": 1e6 / max(self.period_us, 1),
                "CTL_MEANUS": 1e6 * self.compute_s_sum / max(self.ticks, 1),
                "CTL_MAXUS": 1e6 * self.compute_s_max, "CTL_OVERRN": float(self.overruns),
                "CTL_ERRORS": float(self.handler_errors + controller_errors)}

"""Reference trajectories and time-varying state bounds for the guidance and controllers:
scenario channels (sums of smooth signals of time, ``autopilot.mavlink.signals``) evaluated into
the controllers' ``Reference`` and ``Bounds``, with their derivatives.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autopilot.control.base import Bounds, Reference
from autopilot.mavlink.signals import (BOUND_CHANNELS, REF_CHANNELS, SignalSum,
                                       bounds_from_spec, channels_from_spec)


@dataclass(frozen=True)
class Trajectory:
    """Named reference channels (missing ones are zero) and optional bounds per state."""

    channels: dict[str, SignalSum]
    bounds: dict[str, tuple[SignalSum, SignalSum]]

    def __post_init__(self):
        for name in self.channels:
            if name not in REF_CHANNELS:
                raise ValueError(f"unknown reference channel {name!r}; known: {REF_CHANNELS}")
        for name in self.bounds:
            if name not in BOUND_CHANNELS:
                raise ValueError(f"unknown bound channel {name!r}; known: {BOUND_CHANNELS}")
        zero = SignalSum(())
        object.__setattr__(self, "_ordered", tuple(self.channels.get(n, zero) for n in REF_CHANNELS))
        object.__setattr__(self, "_bound_names", tuple(self.bounds))

    def at(self, t_s: float) -> Reference:
        """The reference and (if any) the bounds at ``t_s``."""
        # (3, 6): value, rate, accel; contiguous rows, as every other reference the
        # controllers see (a strided view is another type to their compiled kernels: a
        # compile of seconds at the first such reference, mid-flight)
        vals = np.ascontiguousarray(np.array([s.eval(t_s) for s in self._ordered]).T)
        return Reference(pos_ned_m=vals[0, :3], vel_ned_mps=vals[1, :3],
                         acc_ned_mps2=vals[2, :3], euler_rad=vals[0, 3:],
                         euler_rate_radps=vals[1, 3:], euler_acc_radps2=vals[2, 3:],
                         bounds=self.bounds_at(t_s))

    def bounds_at(self, t_s: float) -> Bounds | None:
        if not self.bounds:
            return None
        rows = [lo.eval(t_s)[:2] + hi.eval(t_s)[:2] for lo, hi in self.bounds.values()]
        b = np.array(rows).T  # (4, nb): lo, lo rate, hi, hi rate
        return Bounds(names=self._bound_names, lo=b[0], hi=b[2], lo_rate=b[1], hi_rate=b[3])


def trajectory_from_spec(reference: dict, constraints: dict, where: str) -> Trajectory:
    """Build a Trajectory from the data of a scenario's ``[reference]`` and ``[constraints]``."""
    return Trajectory(channels=channels_from_spec(reference, where),
                      bounds=bounds_from_spec(constraints, where))

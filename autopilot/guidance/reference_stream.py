"""A reference streamed ahead by a ground station (HELI_REFERENCE), flown as it is: the buffer
that OFFBOARD (and ALT_ATT on the altitude/attitude model) read it from. Pure: no clock, no
socket; the node feeds it samples and the vehicle asks it for the reference of each control
instant.

What it implements (OURS; the papers' controllers take a reference with its first two
derivatives, spec cja2018 Assumption 1, spec ma2023 section 10):

* A sample is the whole ``Reference`` of one control instant ``t_us``: position, velocity and
  acceleration (NED), Euler angles and their two derivatives. Samples come in increasing time;
  one at or before the newest is a repeat and is ignored (counted), and the buffer holds at most
  ``max_samples`` ahead (more are refused, counted).
* ``reference_at(t_us)``: the newest sample at or before ``t_us``, extrapolated to ``t_us`` by
  its derivatives (second order: ``p + v dt + a dt^2 / 2``, ``v + a dt``, ``a``), so a sample
  for ``t_us`` itself is flown exactly; older samples are dropped. None before the first sample
  and after the stream ended.
* ``waiting_for(t_us)``: the stream is running (a sample came, the END sample's instant is not
  passed) and holds nothing at or after ``t_us`` yet. The node then holds its answer to the
  plant, which waits in every pacing mode but free running: a stream sent ahead of the
  vehicle's clock is the same reference at every control instant as the in-process loop's,
  however the ground station is scheduled. ``lose()`` (the node's wall-clock timeout) stops the
  waiting: the modes then fall back as when setpoints stop.
* A sample flagged END is the last: after its instant the stream is over (``ended``) until a
  newer sample continues it.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from autopilot.control.base import Reference

MAX_SAMPLES = 100_000
"""Samples held ahead at most (400 s at 250 Hz): a flood cannot grow the buffer further."""


@dataclass(frozen=True)
class ReferenceSample:
    """One streamed sample: the reference of control instant ``t_us`` (its bounds are the
    vehicle's own, added when flown); ``end``: the stream's last sample."""

    t_us: int
    reference: Reference
    end: bool = False


class ReferenceStream:
    """The streamed reference (see the module docstring)."""

    def __init__(self, max_samples: int = MAX_SAMPLES):
        self.max_samples = int(max_samples)
        self._samples: deque[ReferenceSample] = deque()
        self._newest_t_us: int | None = None
        self._end_t_us: int | None = None  # instant of the END sample, once received
        self.lost = False
        self.received = 0
        self.repeated = 0  # at or before the newest: ignored
        self.refused = 0  # beyond max_samples ahead
        self.extrapolated = 0  # instants flown from an earlier sample

    # ---- feeding
    def push(self, sample: ReferenceSample) -> bool:
        """Add a sample; False (counted) if it is not newer than the newest or the buffer is
        full. A sample after an END or a loss continues the stream from there."""
        t = int(sample.t_us)
        if self._newest_t_us is not None and t <= self._newest_t_us:
            self.repeated += 1
            return False
        if len(self._samples) >= self.max_samples:
            self.refused += 1
            return False
        self._samples.append(sample)
        self._newest_t_us = t
        self._end_t_us = t if sample.end else None
        self.lost = False
        self.received += 1
        return True

    def lose(self) -> None:
        """The ground station stopped sending (the node's timeout): drop what is left."""
        self._samples.clear()
        self.lost = True

    # ---- reading
    @property
    def running(self) -> bool:
        """A stream has started and is neither over nor lost (samples may still be due)."""
        return self._newest_t_us is not None and self._end_t_us is None and not self.lost

    def ended(self, t_us: int) -> bool:
        """The stream's END sample was for an instant before ``t_us``."""
        return self._end_t_us is not None and int(t_us) > self._end_t_us

    @property
    def newest_t_us(self) -> int | None:
        return self._newest_t_us

    def waiting_for(self, t_us: int) -> bool:
        """Whether the reference of ``t_us`` is still to come (see the module docstring)."""
        return self.running and self._newest_t_us < int(t_us)

    def reference_at(self, t_us: int) -> Reference | None:
        """The reference of control instant ``t_us`` (see the module docstring), or None."""
        t = int(t_us)
        if self.lost or self.ended(t):
            return None
        s = self._samples
        while len(s) > 1 and s[1].t_us <= t:
            s.popleft()
        if not s or s[0].t_us > t:
            return None
        sample = s[0]
        if sample.t_us == t:
            return sample.reference
        self.extrapolated += 1
        return extrapolate(sample.reference, (t - sample.t_us) * 1e-6)


def extrapolate(ref: Reference, dt_s: float) -> Reference:
    """``ref`` carried ``dt_s`` ahead by its own derivatives (second order)."""
    h2 = 0.5 * dt_s * dt_s
    return Reference(pos_ned_m=ref.pos_ned_m + ref.vel_ned_mps * dt_s + ref.acc_ned_mps2 * h2,
                     vel_ned_mps=ref.vel_ned_mps + ref.acc_ned_mps2 * dt_s,
                     acc_ned_mps2=ref.acc_ned_mps2,
                     euler_rad=ref.euler_rad + ref.euler_rate_radps * dt_s
                     + ref.euler_acc_radps2 * h2,
                     euler_rate_radps=ref.euler_rate_radps + ref.euler_acc_radps2 * dt_s,
                     euler_acc_radps2=ref.euler_acc_radps2, bounds=ref.bounds)


def sample_from_fields(t_us: int, pos_ned_m, vel_ned_mps, acc_ned_mps2, euler_rad,
                       euler_rate_radps, euler_acc_radps2, end: bool = False
                       ) -> ReferenceSample:
    """A sample from a HELI_REFERENCE's fields (six 3-vectors); ValueError for a non-finite
    value. Plain floats until the arrays are built: this runs once per control period."""
    parts = (pos_ned_m, vel_ned_mps, acc_ned_mps2, euler_rad, euler_rate_radps,
             euler_acc_radps2)
    flat = [float(x) for p in parts for x in p]
    if len(flat) != 18:
        raise ValueError(f"reference sample for time_usec {t_us}: expected six 3-vectors")
    if not all(map(math.isfinite, flat)):
        raise ValueError(f"reference sample for time_usec {t_us} is not finite")
    a = np.array(flat).reshape(6, 3)
    return ReferenceSample(int(t_us), Reference(*a), bool(end))

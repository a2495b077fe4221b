"""Waiting for what a vehicle does, on its **simulated** clock (its ``time_boot_ms``), so a
script works the same at any speed factor or in lockstep; a wall-clock guard (``STALL_S``)
turns a silent vehicle into a ``VehicleTimeout`` instead of a hang. A mixin of ``Vehicle``:
it uses the connection's ``subscribe``, ``latest``, ``sim_time_s`` and its clock.
"""

from __future__ import annotations

import time
from typing import Callable, Iterable, Sequence

import numpy as np

from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.modes import Mode

from ..messages import parse_mode
from .results import VehicleTimeout

STALL_S = 10.0  # wall seconds without any message from the vehicle before a wait gives up


class Waits:
    """``wait_*``: the first message, or the first state, for which a condition holds."""

    def wait_message(self, types: Iterable[str] | str, predicate: Callable | None = None, *,
                     what: str | None = None, sim_timeout_s: float | None = None,
                     timeout_s: float | None = 30.0, sub=None):
        """The first message of ``types`` from this vehicle for which ``predicate`` holds.
        Gives up after ``sim_timeout_s`` of simulated time, ``timeout_s`` of wall time (None:
        no limit), or ``STALL_S`` wall seconds without any message from the vehicle."""
        own = sub is None
        if own:
            sub = self.subscribe(types)
        what = what or f"{types} from system {self.sysid}"
        start_sim = self.sim_time_s if self._time_boot_ms else None  # None: clock not seen yet
        wall0 = time.monotonic()
        try:
            while True:
                msg = sub.get(0.5)
                if msg is not None:
                    self._note(msg)
                    if predicate is None or predicate(msg):
                        return msg
                now = time.monotonic()
                heard = self.link.last_heard_s(self.sysid)
                if heard is None or now - max(heard, wall0) > STALL_S:
                    raise VehicleTimeout(f"waiting for {what}: no telemetry from system "
                                         f"{self.sysid} for {STALL_S:g} s")
                if start_sim is None and self._time_boot_ms:
                    start_sim = self.sim_time_s
                if (sim_timeout_s is not None and start_sim is not None
                        and self.sim_time_s - start_sim > sim_timeout_s):
                    raise VehicleTimeout(f"waiting for {what}: not within {sim_timeout_s:g} s "
                                         f"of simulated time")
                if timeout_s is not None and now - wall0 > timeout_s:
                    raise VehicleTimeout(f"waiting for {what}: not within {timeout_s:g} s")
        finally:
            if own:
                sub.close()

    def wait_until(self, predicate: Callable, what: str, *,
                   sim_timeout_s: float | None = 60.0, timeout_s: float | None = None):
        """Wait until ``predicate(self)`` holds, re-checked on every message."""
        if predicate(self):
            return
        self.wait_message(None, lambda m: predicate(self), what=what,
                          sim_timeout_s=sim_timeout_s, timeout_s=timeout_s)

    def wait_mode(self, mode: Mode | str, **timeouts) -> None:
        m = parse_mode(mode)
        self.wait_until(lambda v: v.mode is m, f"mode {m.value}", **timeouts)

    def wait_armed(self, **timeouts) -> None:
        self.wait_until(lambda v: v.armed, "armed", **timeouts)

    def wait_disarmed(self, **timeouts) -> None:
        self.wait_until(lambda v: not v.armed, "disarmed", **timeouts)

    def wait_landed(self, **timeouts) -> None:
        self.wait_until(lambda v: v.landed_state == d.MAV_LANDED_STATE_ON_GROUND,
                        "landed (EXTENDED_SYS_STATE on ground)", **timeouts)

    def _wait_local_position(self, near: Callable[[np.ndarray], bool], what: str,
                             **timeouts) -> None:
        def there(v) -> bool:
            p = v.latest("LOCAL_POSITION_NED")
            return p is not None and near(np.array([p.x, p.y, p.z]))
        self.wait_until(there, what, **timeouts)

    def wait_altitude(self, alt_m: float, tol_m: float = 0.5, **timeouts) -> None:
        """Until the height above home is within ``tol_m`` of ``alt_m``."""
        home_d = self.home().pos_ned_m[2]
        self._wait_local_position(lambda p: abs((home_d - p[2]) - alt_m) <= tol_m,
                                  f"altitude {alt_m:g} m above home (+/- {tol_m:g} m)",
                                  **timeouts)

    def wait_position(self, pos_ned_m: Sequence[float], tol_m: float = 1.0, **timeouts) -> None:
        target = np.asarray(pos_ned_m, dtype=float)
        self._wait_local_position(lambda p: float(np.linalg.norm(p - target)) <= tol_m,
                                  f"position NED {list(target)} (+/- {tol_m:g} m)", **timeouts)

    def wait_statustext(self, contains: str, **timeouts):
        return self.wait_message("STATUSTEXT", lambda m: contains in m.text,
                                 what=f"STATUSTEXT containing {contains!r}", **timeouts)

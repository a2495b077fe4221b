"""One vehicle seen on a ``gcs_tools.link.Link``: a tracker thread that keeps the vehicle's
newest message of each type and its clock, what those messages say (mode, armed, position,
attitude), and sending and subscribing bound to its system id. The link itself (socket, codec,
subscriptions, the GCS heartbeat, waiting for heartbeats) is ``gcs_tools.link``'s.
"""

from __future__ import annotations

import contextlib
import threading
import time
from typing import Iterable

import numpy as np

from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.frames import euler_from_quat_wxyz
from autopilot.mavlink.modes import Mode

from .. import messages
from ..link import Link
from .results import VehicleTimeout

CLOCK_HORIZON_S = 0.5  # how far ahead of the vehicle's last time stamp sim_time_now_s predicts


class Connection:
    """One vehicle (system id ``sysid``, autopilot component 1) seen on ``link``: its state
    and its clock. ``Vehicle`` (``vehicle.py``) adds the services (waits, commands, parameters,
    missions, offboard) to it and opens it (``Vehicle.connect``)."""

    def __init__(self, link: Link, sysid: int, *, owns_link: bool = False):
        self.link = link
        self.sysid = int(sysid)
        self.compid = d.MAV_COMP_ID_AUTOPILOT1
        self._owns_link = owns_link
        self._latest: dict[str, object] = {}
        self._named: dict[str, float] = {}
        self._time_boot_ms = 0
        self._clock_wall_s = 0.0  # wall time when _time_boot_ms last advanced
        self._clock_rate = 1.0  # simulated seconds per wall second, estimated
        self._state_lock = threading.Lock()
        self._state_sub = link.subscribe(None, self.sysid)
        self._tracker = threading.Thread(target=self._track, daemon=True,
                                         name=f"vehicle {sysid} state")
        self._tracker.start()

    def close(self) -> None:
        self._state_sub.close()
        if self._owns_link:
            self.link.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ state
    def _track(self) -> None:
        """Keep the newest message of every type and the vehicle's clock."""
        while not self._state_sub.closed and not self.link.closed:
            msg = self._state_sub.get(0.2)
            if msg is not None:
                self._note(msg)

    def _note(self, msg) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT" and msg.get_srcComponent() != self.compid:
            return  # another component of the same system (a camera, a companion)
        with self._state_lock:
            self._latest[kind] = msg
            if kind == "NAMED_VALUE_FLOAT":
                self._named[messages.text(msg.name)] = float(msg.value)
            t = getattr(msg, "time_boot_ms", None)
            if t is not None and t > self._time_boot_ms:
                now = time.monotonic()
                dt_wall = now - self._clock_wall_s
                if self._time_boot_ms and 0.005 < dt_wall < 1.0:
                    rate = (t - self._time_boot_ms) * 1e-3 / dt_wall
                    self._clock_rate += 0.2 * (rate - self._clock_rate)
                self._time_boot_ms, self._clock_wall_s = int(t), now

    def latest(self, kind: str):
        """The newest message of type ``kind`` from this vehicle, or None."""
        with self._state_lock:
            return self._latest.get(kind)

    def named_value(self, name: str) -> float | None:
        """The newest NAMED_VALUE_FLOAT ``name`` (e.g. the loop statistics CTL_HZ, CTL_MAXUS,
        CTL_OVERRN the autopilot sends each simulated second)."""
        with self._state_lock:
            return self._named.get(name)

    @property
    def sim_time_s(self) -> float:
        """The vehicle's simulated time since boot (its newest ``time_boot_ms``)."""
        return self._time_boot_ms * 1e-3

    def sim_time_now_s(self) -> float:
        """The vehicle's simulated time now, predicted from its newest ``time_boot_ms`` and its
        measured pace (simulated seconds per wall second: 1 in real time, the CPU's in
        lockstep), at most ``CLOCK_HORIZON_S`` ahead of what it reported. Setpoints computed
        from a trajectory use it, so that a vehicle running 5x faster than the wall does not
        get targets from a second ago."""
        with self._state_lock:
            if not self._time_boot_ms:
                return 0.0
            ahead = self._clock_rate * (time.monotonic() - self._clock_wall_s)
            return self._time_boot_ms * 1e-3 + min(max(ahead, 0.0), CLOCK_HORIZON_S)

    @property
    def identity(self) -> str:
        """``"ardupilot"`` or ``"px4"`` (the custom_mode layout its heartbeat uses)."""
        return messages.identity(self.latest("HEARTBEAT"))

    @property
    def armed(self) -> bool:
        return messages.armed(self.latest("HEARTBEAT"))

    @property
    def mode(self) -> Mode | None:
        return messages.mode(self.latest("HEARTBEAT"))

    @property
    def landed_state(self) -> int | None:
        """MAV_LANDED_STATE from EXTENDED_SYS_STATE."""
        ext = self.latest("EXTENDED_SYS_STATE")
        return None if ext is None else ext.landed_state

    def _newest(self, kind: str):
        msg = self.latest(kind)
        if msg is None:
            raise VehicleTimeout(f"no {kind} from system {self.sysid} yet")
        return msg

    def position_ned_m(self) -> np.ndarray:
        p = self._newest("LOCAL_POSITION_NED")
        return np.array([p.x, p.y, p.z])

    def euler_rad(self) -> np.ndarray:
        q = self._newest("ATTITUDE_QUATERNION")
        return euler_from_quat_wxyz(np.array([q.q1, q.q2, q.q3, q.q4]))

    @contextlib.contextmanager
    def untracked(self, types: Iterable[str]):
        """Leave ``types`` out of the vehicle's state tracking (``latest``, the clock) inside
        the block: a script that records a stream at the control rate itself spares the
        tracker thread a wake-up per message."""
        sub = self._state_sub
        before = sub.exclude
        sub.exclude = before | frozenset(types)
        try:
            yield
        finally:
            sub.exclude = before

    # ------------------------------------------------------------------ the link, bound to it
    def subscribe(self, types: Iterable[str] | str | None = None, maxlen: int = 100_000):
        """A ``gcs_tools.link.Subscription`` of this vehicle's messages."""
        return self.link.subscribe(types, self.sysid, maxlen)

    def send(self, msg) -> None:
        self.link.send(msg, self.sysid)

    @property
    def mav(self):
        """The codec, to build any message: ``v.send(v.mav.ping_encode(...))``."""
        return self.link.mav

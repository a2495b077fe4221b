"""The per-message telemetry rate scheduler of one link: default rates (checklist item 17),
changed by SET_MESSAGE_INTERVAL, reported by MESSAGE_INTERVAL, asked ``due(now_s)`` so that
telemetry is built only for what is due.

One scheduler per link (a GCS's SET_MESSAGE_INTERVAL changes its own link's rates, as PX4
does). The scheduler reads no clock: the node passes the time it wants rates in (wall time for
a GCS link, so a lockstep running 20x faster does not send 20x more telemetry). Due times
advance by whole periods from the previous due time, so the long-run rate is exact; after a
pause longer than a period the stream restarts from now instead of bursting to catch up.

SET_MESSAGE_INTERVAL interval: ``0`` = back to the default, ``-1`` = off, ``> 0`` = that
period [us], clamped to ``max_rate_hz``. A message that has no builder (``available``) is
refused. The legacy REQUEST_DATA_STREAM (MAVProxy sends it on connect) is accepted and
ignored: the defaults already carry what it asks for, and its stream groups would overwrite
rates a GCS set by message.
"""

from __future__ import annotations

import math
from typing import Iterable

from ..mavlink.codec import dialect as d

DEFAULT_RATES_HZ: dict[int, float] = {
    d.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    d.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    d.MAVLINK_MSG_ID_ATTITUDE: 20.0,
    d.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 20.0,
    d.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 20.0,
    d.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 20.0,
    d.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    d.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    d.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0,
    d.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    d.MAVLINK_MSG_ID_HOME_POSITION: 0.5,  # plus on change and on request
    d.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,  # plus on change
    d.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    d.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 10.0,  # built only while there is a reference
    d.MAVLINK_MSG_ID_CURRENT_MODE: 1.0,
    d.MAVLINK_MSG_ID_HELI_ROTOR_STATE: 10.0,
    d.MAVLINK_MSG_ID_HELI_PPF_STATE: 10.0,  # diagnostics: built only for the controller
    d.MAVLINK_MSG_ID_HELI_SAFETY_STATE: 10.0,  # that produces them
    d.MAVLINK_MSG_ID_HELI_DIST_ESTIMATE: 10.0,
}
"""Default rate [Hz] of every stream a link starts with (checklist item 17)."""

OFF = -1  # interval_us of a stream that is off
MAX_RATE_HZ = 1000.0  # the fastest control rate a scenario runs (the 2018 paper's 1 kHz): a
# figure that needs every control period streams at the control rate, one message per tick
DUE_SLACK_S = 1e-7  # ticks fall on whole microseconds: a due time that rounding put a hair
# after a tick is that tick's (at the control rate every tick is due, none skipped)


class StreamScheduler:
    """Which messages are due on one link, at what rates.

    Parameters
    ----------
    defaults : message id -> default rate [Hz]
    available : message ids a GCS may turn on (those with a builder); default: ``defaults``
    max_rate_hz : fastest rate granted; faster requests are clamped (MESSAGE_INTERVAL says so)
    """

    def __init__(self, defaults: dict[int, float] | None = None,
                 available: Iterable[int] | None = None, max_rate_hz: float = MAX_RATE_HZ):
        self.defaults = dict(DEFAULT_RATES_HZ if defaults is None else defaults)
        self.available = set(self.defaults if available is None else available) | set(
            self.defaults)
        self.max_rate_hz = float(max_rate_hz)
        self._period_s: dict[int, float] = {m: 1.0 / hz for m, hz in self.defaults.items()
                                            if hz > 0}
        self._next_s: dict[int, float] = {}
        self._earliest_s = -math.inf  # no stream is due before this (due() is per tick)
        self.legacy_requests = 0

    # -- rates --------------------------------------------------------------------------------
    def set_interval(self, message_id: int, interval_us: float) -> tuple[bool, str]:
        """Apply SET_MESSAGE_INTERVAL; returns (accepted, reason if not)."""
        if not math.isfinite(interval_us):
            return False, f"interval {interval_us} for message {message_id} is not finite"
        mid = int(message_id)
        if mid not in self.available:
            return False, f"message {mid} cannot be streamed"
        us = int(round(interval_us))
        if us < -1:
            return False, f"interval {us} us for message {mid}: use -1 (off), 0 (default) or > 0"
        if us == 0:
            hz = self.defaults.get(mid, 0.0)
            if hz > 0:
                self._set_period(mid, 1.0 / hz)
            else:
                self._stop(mid)
        elif us == OFF:
            self._stop(mid)
        else:
            self._set_period(mid, max(us * 1e-6, 1.0 / self.max_rate_hz))
        return True, ""

    def interval_us(self, message_id: int) -> int:
        """The interval in force [us], or -1 (off), as MESSAGE_INTERVAL reports it."""
        p = self._period_s.get(int(message_id))
        return OFF if p is None else int(round(p * 1e6))

    def rate_hz(self, message_id: int) -> float:
        p = self._period_s.get(int(message_id))
        return 0.0 if p is None else 1.0 / p

    def message_interval(self, message_id: int):
        """The MESSAGE_INTERVAL reply for ``message_id``."""
        return d.MAVLink_message_interval_message(message_id=int(message_id) & 0xFFFF,
                                                  interval_us=self.interval_us(message_id))

    def on_request_data_stream(self, msg) -> bool:
        """REQUEST_DATA_STREAM: accepted and ignored (module docstring)."""
        self.legacy_requests += 1
        return True

    # -- schedule -----------------------------------------------------------------------------
    def due(self, now_s: float) -> list[int]:
        """The message ids due at ``now_s``, in id order; each is then scheduled one period on.
        A stream just turned on (or seen for the first time) is due at once."""
        if now_s < self._earliest_s:
            return []
        out = []
        for mid, period in self._period_s.items():
            nxt = self._next_s.get(mid)
            if nxt is None or now_s + DUE_SLACK_S >= nxt:
                out.append(mid)
                nxt = now_s + period if nxt is None else nxt + period
                if nxt <= now_s + DUE_SLACK_S:  # a pause of more than a period: restart
                    nxt = now_s + period
                self._next_s[mid] = nxt
        self._earliest_s = min((self._next_s[m] for m in self._period_s),
                               default=math.inf) - DUE_SLACK_S
        return sorted(out)

    def trigger(self, message_id: int) -> None:
        """Make ``message_id`` due at the next ``due`` call (on change: home, mission item)."""
        if int(message_id) in self._period_s:
            self._next_s[int(message_id)] = self._earliest_s = -math.inf

    def _set_period(self, mid: int, period_s: float) -> None:
        self._period_s[mid] = period_s
        self._next_s.pop(mid, None)  # due at once at the new rate
        self._earliest_s = -math.inf

    def _stop(self, mid: int) -> None:
        self._period_s.pop(mid, None)
        self._next_s.pop(mid, None)

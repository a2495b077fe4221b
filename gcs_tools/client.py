"""A scripting client for one vehicle, on pymavlink's codec over a ``gcs_tools.link.Link``.

    from gcs_tools.client import Vehicle
    with Vehicle.connect("udpin:0.0.0.0:14540") as v:      # instance 0's API link
        v.arm(); v.takeoff(10.0); v.wait_altitude(10.0, tol_m=0.5, sim_timeout_s=60)
        v.goto_local(20.0, 0.0, -10.0); v.wait_position([20, 0, -10], tol_m=1.0)
        v.return_to_launch(); v.wait_disarmed(sim_timeout_s=180)

Every call is a method of a ``Vehicle`` (no module-level state, so several vehicles can be
flown at once, on one shared link or on one each). Results are typed (``CommandAck``,
``MissionItem`` lists, parameter dicts); failures raise:

* ``CommandRefused``: the autopilot answered a command with a MAV_RESULT other than
  ACCEPTED; carries ``result`` (the MAV_RESULT), its name and the STATUSTEXT reason if one came;
* ``VehicleTimeout`` (a ``TimeoutError``): says what it waited for and for how long;
* ``ParamError`` and ``MissionError``: the parameter or mission protocol refused (with the
  MAV_PARAM_ERROR / MAV_MISSION_RESULT code).

Time: waits on vehicle behaviour count **simulated** time (the vehicle's ``time_boot_ms``), so a
script works the same at any speed factor or in lockstep; a wall-clock guard turns a silent
vehicle into a ``VehicleTimeout`` ("no telemetry for 10 s") instead of a hang. Protocol retries
(command resend, mission and parameter re-requests) run on wall time, as MAVLink's services
define them.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from dataclasses import dataclass
from typing import Callable, Iterable, Sequence

import numpy as np

from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.conventions import ARM_FORCE_MAGIC
from autopilot.mavlink.frames import euler_from_quat_wxyz, geodetic_from_ned, quat_wxyz_from_euler
from autopilot.mavlink.modes import (MODE_TABLE, Mode, custom_mode, mode_from_custom)

from .link import Link, wait_vehicles
from .missions import MissionItem, PlanError, item_from_wire, items_to_wire

STALL_S = 10.0  # wall seconds without any message from the vehicle before a wait gives up
CLOCK_WAIT_S = 2.0  # how long connect waits for the vehicle's first time stamp
QUIET_CLOCK_WAIT_S = 1.0  # ... on a quiet link (a running vehicle streams at 20 Hz at once)
CLOCK_HORIZON_S = 0.5  # how far ahead of the vehicle's last time stamp sim_time_now_s predicts
_MODE_ALIASES = {  # names users of other stacks type, to our modes
    "LOITER": Mode.HOLD, "POSHOLD": Mode.HOLD, "BRAKE": Mode.HOLD, "POSCTL": Mode.HOLD,
    "ALT_HOLD": Mode.ALT_ATT, "ALTCTL": Mode.ALT_ATT, "AUTO": Mode.MISSION,
    "GUIDED": Mode.OFFBOARD, "RETURN": Mode.RTL}
_PARAM_RETRIES = 5
_MISSION_RETRY_S = 1.0
_MISSION_RETRIES = 5


class GcsError(Exception):
    """Base class of the client's errors."""


class VehicleTimeout(GcsError, TimeoutError):
    def __init__(self, what: str):
        super().__init__(what)
        self.what = what


class CommandRefused(GcsError):
    def __init__(self, command: int, result: int, reason: str = ""):
        self.command, self.result, self.reason = command, result, reason
        self.command_name = _enum_name("MAV_CMD", command)
        self.result_name = _enum_name("MAV_RESULT", result)
        super().__init__(f"{self.command_name} refused: {self.result_name} ({result})"
                         + (f": {reason}" if reason else ""))


class ParamError(GcsError):
    def __init__(self, name: str, message: str, error: int | None = None):
        self.name, self.error = name, error
        super().__init__(f"parameter {name}: {message}")


class MissionError(GcsError):
    def __init__(self, message: str, result: int | None = None):
        self.result = result
        self.result_name = None if result is None else _enum_name("MAV_MISSION_RESULT", result)
        super().__init__(message + (f" ({self.result_name})" if result is not None else ""))


def _enum_name(enum: str, value: int) -> str:
    entry = d.enums.get(enum, {}).get(int(value))
    return entry.name if entry is not None else f"{enum} {value}"


@dataclass(frozen=True)
class CommandAck:
    command: int
    result: int
    progress: int
    result_param2: int


@dataclass(frozen=True)
class Home:
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    pos_ned_m: tuple[float, float, float]  # home in the vehicle's local frame

    def origin(self) -> tuple[float, float, float]:
        """Latitude, longitude, AMSL altitude of the local frame's origin."""
        lat, lon, alt = geodetic_from_ned(-np.asarray(self.pos_ned_m), self.lat_deg,
                                          self.lon_deg, self.alt_amsl_m)
        return float(lat), float(lon), float(alt)


def parse_mode(mode: Mode | str) -> Mode:
    """A ``Mode`` from itself or a name (ours, or what PX4/ArduPilot users type)."""
    if isinstance(mode, Mode):
        return mode
    name = str(mode).strip().upper()
    if name in Mode.__members__:
        return Mode[name]
    if name in _MODE_ALIASES:
        return _MODE_ALIASES[name]
    raise ValueError(f"unknown mode {mode!r}: one of "
                     f"{', '.join(r.mode.value for r in MODE_TABLE)} "
                     f"(or {', '.join(sorted(_MODE_ALIASES))})")


class Vehicle:
    """One vehicle (system id ``sysid``, autopilot component 1) seen on ``link``."""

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

    @classmethod
    def connect(cls, url: str, *, sysid: int | None = None, timeout_s: float = 30.0,
                **link_options) -> "Vehicle":
        """Open a link on ``url``, wait for an autopilot's heartbeat (``sysid``'s, or the
        first heard) and return its Vehicle, which closes the link when closed.
        ``link_options`` go to ``Link``: e.g. ``quiet=True`` (PING, not HEARTBEAT, until
        ``link.start_heartbeat()``: a SITL started with ``--wait-gcs`` keeps its clock at 0),
        ``signing_key=autopilot.mavlink.signing
        .load_key(path)`` signs everything sent (a vehicle with MAV_SIGN_REQ 1 needs it)."""
        link = Link(url, **link_options)
        try:
            heartbeat = wait_vehicles(link, 1, timeout_s, sysid)[0]
            vehicle = cls(link, heartbeat.get_srcSystem(), owns_link=True)
            vehicle._note(heartbeat)
            # and, briefly, its clock (sim_time_s is meaningful once a time-stamped message
            # came; an autopilot whose plant is not running yet sends none, and is still there)
            try:  # (a quiet link's script asks for less: the clock of a SITL that waits
                # for its ground station does not start before the script says so)
                vehicle.wait_message(None, lambda m: getattr(m, "time_boot_ms", None)
                                     is not None, what="the first time-stamped message",
                                     timeout_s=QUIET_CLOCK_WAIT_S if link.quiet
                                     else CLOCK_WAIT_S)
            except VehicleTimeout:
                pass
            return vehicle
        except BaseException:
            link.close()
            raise

    def close(self) -> None:
        self._state_sub.close()
        if self._owns_link:
            self.link.close()

    def __enter__(self) -> "Vehicle":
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
                self._named[_text(msg.name)] = float(msg.value)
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
        hb = self.latest("HEARTBEAT")
        return ("ardupilot" if hb is not None and hb.autopilot == d.MAV_AUTOPILOT_ARDUPILOTMEGA
                else "px4")

    @property
    def armed(self) -> bool:
        hb = self.latest("HEARTBEAT")
        return bool(hb is not None and hb.base_mode & d.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode(self) -> Mode | None:
        hb = self.latest("HEARTBEAT")
        return None if hb is None else mode_from_custom(hb.custom_mode, self.identity)

    @property
    def landed_state(self) -> int | None:
        """MAV_LANDED_STATE from EXTENDED_SYS_STATE."""
        ext = self.latest("EXTENDED_SYS_STATE")
        return None if ext is None else ext.landed_state

    def position_ned_m(self) -> np.ndarray:
        p = self.latest("LOCAL_POSITION_NED")
        if p is None:
            raise VehicleTimeout(f"no LOCAL_POSITION_NED from system {self.sysid} yet")
        return np.array([p.x, p.y, p.z])

    def euler_rad(self) -> np.ndarray:
        q = self.latest("ATTITUDE_QUATERNION")
        if q is None:
            raise VehicleTimeout(f"no ATTITUDE_QUATERNION from system {self.sysid} yet")
        return euler_from_quat_wxyz(np.array([q.q1, q.q2, q.q3, q.q4]))

    def home(self, timeout_s: float = 10.0) -> Home:
        """HOME_POSITION (asked for with MAV_CMD_GET_HOME_POSITION if none came yet)."""
        h = self.latest("HOME_POSITION")
        if h is None:
            with self.link.subscribe("HOME_POSITION", self.sysid) as sub:
                self.request_message(d.MAVLINK_MSG_ID_HOME_POSITION)
                h = sub.get(timeout_s)
            if h is None:
                raise VehicleTimeout(f"no HOME_POSITION from system {self.sysid} within "
                                     f"{timeout_s:g} s")
        return Home(h.latitude * 1e-7, h.longitude * 1e-7, h.altitude * 1e-3, (h.x, h.y, h.z))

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

    def subscribe(self, types: Iterable[str] | str | None = None, maxlen: int = 100_000):
        """A ``gcs_tools.link.Subscription`` of this vehicle's messages."""
        return self.link.subscribe(types, self.sysid, maxlen)

    def send(self, msg) -> None:
        self.link.send(msg, self.sysid)

    @property
    def mav(self):
        """The codec, to build any message: ``v.send(v.mav.ping_encode(...))``."""
        return self.link.mav

    # ------------------------------------------------------------------ waits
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

    def wait_until(self, predicate: Callable[["Vehicle"], bool], what: str, *,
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

    def wait_altitude(self, alt_m: float, tol_m: float = 0.5, **timeouts) -> None:
        """Until the height above home is within ``tol_m`` of ``alt_m``."""
        home_d = self.home().pos_ned_m[2]

        def there(v: "Vehicle") -> bool:
            p = v.latest("LOCAL_POSITION_NED")
            return p is not None and abs((home_d - p.z) - alt_m) <= tol_m
        self.wait_until(there, f"altitude {alt_m:g} m above home (+/- {tol_m:g} m)", **timeouts)

    def wait_position(self, pos_ned_m: Sequence[float], tol_m: float = 1.0, **timeouts) -> None:
        target = np.asarray(pos_ned_m, dtype=float)

        def there(v: "Vehicle") -> bool:
            p = v.latest("LOCAL_POSITION_NED")
            return p is not None and float(np.linalg.norm(
                np.array([p.x, p.y, p.z]) - target)) <= tol_m
        self.wait_until(there, f"position NED {list(target)} (+/- {tol_m:g} m)", **timeouts)

    def wait_statustext(self, contains: str, **timeouts):
        return self.wait_message("STATUSTEXT", lambda m: contains in m.text,
                                 what=f"STATUSTEXT containing {contains!r}", **timeouts)

    # ------------------------------------------------------------------ commands
    def command_long(self, command: int, *params: float, timeout_s: float = 10.0,
                     resend_s: float = 1.0, check: bool = True) -> CommandAck:
        """COMMAND_LONG and its COMMAND_ACK, resent with a growing ``confirmation`` until
        answered (MAVLink's command service). Raises ``CommandRefused`` unless ACCEPTED
        (with ``check``); IN_PROGRESS keeps waiting for the final ACK."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        return self._command(command, lambda conf: self.mav.command_long_encode(
            self.sysid, self.compid, command, conf, *p), timeout_s, resend_s, check)

    def command_int(self, command: int, frame: int, *, params: Sequence[float] = (),
                    x: int = 0, y: int = 0, z: float = 0.0, timeout_s: float = 10.0,
                    check: bool = True) -> CommandAck:
        """COMMAND_INT (no confirmation field: resent as is) and its COMMAND_ACK."""
        p = [float(v) for v in params] + [0.0] * (4 - len(params))
        return self._command(command, lambda conf: self.mav.command_int_encode(
            self.sysid, self.compid, frame, command, 0, 0, *p, int(x), int(y), float(z)),
            timeout_s, 1.0, check)

    def _command(self, command, build, timeout_s, resend_s, check) -> CommandAck:
        with self.subscribe(["COMMAND_ACK", "STATUSTEXT"]) as sub:
            deadline = time.monotonic() + timeout_s
            confirmation, reasons = 0, []
            while time.monotonic() < deadline:
                self.send(build(confirmation))
                resend_at = min(time.monotonic() + resend_s, deadline)
                while time.monotonic() < resend_at:
                    msg = sub.get(resend_at - time.monotonic())
                    if msg is None:
                        continue
                    if msg.get_type() == "STATUSTEXT":
                        reasons.append(msg)
                        continue
                    if msg.command != command:
                        continue
                    if msg.result == d.MAV_RESULT_IN_PROGRESS:
                        resend_at = deadline  # the final ACK follows; do not resend
                        continue
                    ack = CommandAck(command, msg.result, msg.progress, msg.result_param2)
                    if check and msg.result != d.MAV_RESULT_ACCEPTED:
                        # the reason is sent right with the ACK; give it a moment to arrive
                        late = sub.get(0.3)
                        while late is not None:
                            if late.get_type() == "STATUSTEXT":
                                reasons.append(late)
                            late = sub.get(0.05)
                        raise CommandRefused(command, msg.result, join_statustext(reasons))
                    return ack
                confirmation = min(confirmation + 1, 255)
        raise VehicleTimeout(f"no COMMAND_ACK for {_enum_name('MAV_CMD', command)} from system "
                             f"{self.sysid} within {timeout_s:g} s")

    def request_message(self, message_id: int, *params: float) -> CommandAck:
        return self.command_long(d.MAV_CMD_REQUEST_MESSAGE, message_id, *params)

    def set_message_interval(self, message_id: int, rate_hz: float) -> CommandAck:
        """Stream ``message_id`` at ``rate_hz`` (0: off; negative: back to the default)."""
        interval = -1.0 if rate_hz == 0 else (0.0 if rate_hz < 0 else 1e6 / rate_hz)
        return self.command_long(d.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, interval)

    def arm(self, force: bool = False) -> CommandAck:
        return self.command_long(d.MAV_CMD_COMPONENT_ARM_DISARM, 1,
                                 ARM_FORCE_MAGIC if force else 0)

    def disarm(self, force: bool = False) -> CommandAck:
        return self.command_long(d.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                 ARM_FORCE_MAGIC if force else 0)

    def set_mode(self, mode: Mode | str, wait: bool = True) -> CommandAck:
        """MAV_CMD_DO_SET_MODE in the vehicle's custom_mode layout; with ``wait``, until the
        heartbeat shows the mode."""
        m = parse_mode(mode)
        custom = custom_mode(m, self.identity)
        if self.identity == "ardupilot":
            ack = self.command_long(d.MAV_CMD_DO_SET_MODE, d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                    custom)
        else:
            ack = self.command_long(d.MAV_CMD_DO_SET_MODE, d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                    (custom >> 16) & 0xFF, (custom >> 24) & 0xFF)
        if wait:
            self.wait_mode(m, sim_timeout_s=None, timeout_s=10.0)
        return ack

    def takeoff(self, alt_m: float | None = None) -> CommandAck:
        """MAV_CMD_NAV_TAKEOFF to ``alt_m`` above home (None: the vehicle's MIS_TAKEOFF_ALT)."""
        return self.command_long(d.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 6,
                                 math.nan if alt_m is None else alt_m)

    def land(self) -> CommandAck:
        return self.command_long(d.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan,
                                 math.nan)

    def return_to_launch(self) -> CommandAck:
        return self.command_long(d.MAV_CMD_NAV_RETURN_TO_LAUNCH)

    def hold(self) -> CommandAck:
        return self.set_mode(Mode.HOLD)

    def goto_global(self, lat_deg: float, lon_deg: float, alt_rel_m: float,
                    yaw_deg: float | None = None, speed_mps: float | None = None) -> CommandAck:
        """MAV_CMD_DO_REPOSITION (COMMAND_INT, altitude relative to home)."""
        return self.command_int(
            d.MAV_CMD_DO_REPOSITION, d.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            params=[-1.0 if speed_mps is None else speed_mps,
                    d.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0.0,
                    math.nan if yaw_deg is None else yaw_deg],
            x=int(round(lat_deg * 1e7)), y=int(round(lon_deg * 1e7)), z=alt_rel_m)

    def goto_local(self, north_m: float, east_m: float, down_m: float,
                   yaw_deg: float | None = None, speed_mps: float | None = None) -> CommandAck:
        """Go to a point of the local NED frame: converted to latitude/longitude around the
        frame's origin (from HOME_POSITION) and sent as DO_REPOSITION."""
        home = self.home()
        lat0, lon0, alt0 = home.origin()
        lat, lon, _ = geodetic_from_ned(np.array([north_m, east_m, down_m]), lat0, lon0, alt0)
        return self.goto_global(float(lat), float(lon), home.pos_ned_m[2] - down_m,
                                yaw_deg, speed_mps)

    # ------------------------------------------------------------------ parameters
    def params(self, progress: Callable[[int, int], None] | None = None,
               timeout_s: float = 60.0) -> dict[str, float]:
        """Every parameter (PARAM_REQUEST_LIST; missing indices re-read by index)."""
        values: dict[int, tuple[str, float]] = {}
        count = None
        deadline = time.monotonic() + timeout_s
        with self.subscribe("PARAM_VALUE") as sub:
            self.send(self.mav.param_request_list_encode(self.sysid, self.compid))
            last_rx = time.monotonic()
            while count is None or len(values) < count:
                if time.monotonic() > deadline:
                    got = f"{len(values)} of {count}" if count else "none"
                    raise VehicleTimeout(f"parameter list from system {self.sysid}: {got} "
                                         f"received within {timeout_s:g} s")
                msg = sub.get(0.3)
                if msg is None:
                    if time.monotonic() - last_rx < 1.0:
                        continue
                    last_rx = time.monotonic()
                    if count is None:
                        self.send(self.mav.param_request_list_encode(self.sysid, self.compid))
                    else:
                        for i in [i for i in range(count) if i not in values][:20]:
                            self.send(self.mav.param_request_read_encode(
                                self.sysid, self.compid, b"", i))
                    continue
                last_rx = time.monotonic()
                count = msg.param_count
                if 0 <= msg.param_index < count and msg.param_index not in values:
                    values[msg.param_index] = (_param_name(msg), float(msg.param_value))
                    if progress is not None:
                        progress(len(values), count)
        return dict(sorted(values.values()))

    def get_param(self, name: str, timeout_s: float = 3.0) -> float:
        """PARAM_REQUEST_READ by name; ``ParamError`` if the vehicle has no such parameter."""
        for _ in range(_PARAM_RETRIES):
            with self.subscribe(["PARAM_VALUE", "PARAM_ERROR"]) as sub:
                self.send(self.mav.param_request_read_encode(self.sysid, self.compid,
                                                             name.encode(), -1))
                msg = self._param_reply(sub, name, timeout_s / _PARAM_RETRIES)
            if msg is not None:
                return float(msg.param_value)
        raise VehicleTimeout(f"no PARAM_VALUE for {name} from system {self.sysid} within "
                             f"{timeout_s:g} s")

    def set_param(self, name: str, value: float, timeout_s: float = 3.0,
                  notes: list[str] | None = None) -> float:
        """PARAM_SET; returns the value the vehicle echoes. ``ParamError`` if refused (the
        reason from its STATUSTEXT). ``notes`` gets the vehicle's STATUSTEXTs about an
        accepted value that name the parameter (such as "<NAME>: reboot required to apply",
        sent before the PARAM_VALUE)."""
        if not math.isfinite(value):
            raise ParamError(name, f"value {value} is not finite")
        for _ in range(_PARAM_RETRIES):
            with self.subscribe(["PARAM_VALUE", "PARAM_ERROR", "STATUSTEXT"]) as sub:
                self.send(self.mav.param_set_encode(self.sysid, self.compid, name.encode(),
                                                    float(value), d.MAV_PARAM_TYPE_REAL32))
                reasons: list[str] = []
                msg = self._param_reply(sub, name, timeout_s / _PARAM_RETRIES, reasons)
                if msg is None:
                    continue
                if not math.isclose(msg.param_value, np.float32(value), rel_tol=1e-6,
                                    abs_tol=1e-9):
                    reasons += [m for m in sub.drain() if m.get_type() == "STATUSTEXT"]
                    why = join_statustext(reasons)
                    raise ParamError(name, f"{value:g} refused, value stays "
                                           f"{msg.param_value:g}" + (f": {why}" if why else ""))
                if notes is not None:
                    notes += [t for t in (_text(m.text) for m in reasons) if name in t]
                return float(msg.param_value)
        raise VehicleTimeout(f"no PARAM_VALUE for {name} from system {self.sysid} within "
                             f"{timeout_s:g} s")

    def _param_reply(self, sub, name: str, timeout_s: float, reasons: list | None = None):
        """The PARAM_VALUE for ``name`` (None on timeout); a PARAM_ERROR raises ``ParamError``
        unless a PARAM_VALUE with the unchanged value follows (the set path reports it).
        STATUSTEXTs seen on the way go to ``reasons``."""
        deadline = time.monotonic() + timeout_s
        error = None
        while time.monotonic() < deadline:
            msg = sub.get(deadline - time.monotonic())
            if msg is None:
                continue
            if msg.get_type() == "STATUSTEXT":
                if reasons is not None:
                    reasons.append(msg)
                continue
            if _param_name(msg) != name:
                continue
            if msg.get_type() == "PARAM_VALUE":
                return msg
            error = msg.error
            if error == d.MAV_PARAM_ERROR_DOES_NOT_EXIST:
                raise ParamError(name, "the vehicle has no such parameter", error)
            deadline = min(deadline, time.monotonic() + 0.3)  # the unchanged value follows
        if error is not None:
            why = f": {join_statustext(reasons)}" if reasons else ""
            raise ParamError(name, f"refused ({_enum_name('MAV_PARAM_ERROR', error)}){why}",
                             error)
        return None

    # ------------------------------------------------------------------ missions
    def upload_mission(self, items: Sequence[MissionItem],
                       mission_type: int = d.MAV_MISSION_TYPE_MISSION,
                       progress: Callable[[int, int], None] | None = None,
                       timeout_s: float = 30.0) -> None:
        """Upload ``items`` (seq 0 = first item) with the MISSION_*_INT handshake. The vehicle
        keeps its previous plan unless the upload completes; ``MissionError`` carries its
        MAV_MISSION_RESULT when it refuses, or before anything is sent when the plan breaks the
        autopilot's plan rules (``mission_plan``; the same result and reason)."""
        try:
            wire = items_to_wire(list(items), mission_type)  # all checked before anything is sent
        except PlanError as e:
            raise MissionError(f"upload of {len(items)} items refused before sending: {e}",
                               e.problem.result) from None
        n = len(wire)
        with self.subscribe(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"]) as sub:
            count_msg = self.mav.mission_count_encode(self.sysid, self.compid, n, mission_type)
            self.send(count_msg)
            deadline = time.monotonic() + timeout_s
            sent, retries, last_rx = set(), 0, time.monotonic()
            while time.monotonic() < deadline:
                msg = sub.get(0.2)
                if msg is None:
                    if time.monotonic() - last_rx > _MISSION_RETRY_S:
                        retries += 1
                        if retries > _MISSION_RETRIES:
                            break
                        last_rx = time.monotonic()
                        if not sent:
                            self.send(count_msg)  # the count (or its first request) was lost
                    continue
                if getattr(msg, "mission_type", mission_type) != mission_type:
                    continue
                last_rx, retries = time.monotonic(), 0
                if msg.get_type() == "MISSION_ACK":
                    if msg.type != d.MAV_MISSION_ACCEPTED:
                        raise MissionError(f"upload of {n} items refused by system "
                                           f"{self.sysid}", msg.type)
                    return
                if not 0 <= msg.seq < n:
                    continue
                self.send(self.mav.mission_item_int_encode(self.sysid, self.compid,
                                                           **wire[msg.seq]))
                if msg.seq not in sent:
                    sent.add(msg.seq)
                    if progress is not None:
                        progress(len(sent), n)
        raise VehicleTimeout(f"mission upload to system {self.sysid}: no MISSION_ACK "
                             f"({len(sent)} of {n} items requested)")

    def download_mission(self, mission_type: int = d.MAV_MISSION_TYPE_MISSION,
                         progress: Callable[[int, int], None] | None = None,
                         timeout_s: float = 30.0) -> list[MissionItem]:
        """The vehicle's plan of ``mission_type`` (MISSION_REQUEST_LIST, then each item)."""
        deadline = time.monotonic() + timeout_s
        with self.subscribe(["MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ACK"]) as sub:
            request = self.mav.mission_request_list_encode(self.sysid, self.compid,
                                                           mission_type)
            count = self._mission_exchange(sub, request, lambda m: m.get_type() == "MISSION_COUNT"
                                           and m.mission_type == mission_type, deadline,
                                           "MISSION_COUNT").count
            items: list[MissionItem] = []
            for seq in range(count):
                req = self.mav.mission_request_int_encode(self.sysid, self.compid, seq,
                                                          mission_type)
                msg = self._mission_exchange(
                    sub, req, lambda m, s=seq: m.get_type() == "MISSION_ITEM_INT"
                    and m.seq == s and m.mission_type == mission_type, deadline,
                    f"MISSION_ITEM_INT {seq}")
                items.append(item_from_wire(msg))
                if progress is not None:
                    progress(seq + 1, count)
            self.send(self.mav.mission_ack_encode(self.sysid, self.compid,
                                                  d.MAV_MISSION_ACCEPTED, mission_type))
        return items

    def _mission_exchange(self, sub, request, wanted, deadline, what):
        for _ in range(_MISSION_RETRIES + 1):
            self.send(request)
            until = min(time.monotonic() + _MISSION_RETRY_S, deadline)
            while time.monotonic() < until:
                msg = sub.get(until - time.monotonic())
                if msg is None:
                    continue
                if msg.get_type() == "MISSION_ACK" and msg.type != d.MAV_MISSION_ACCEPTED:
                    raise MissionError(f"download from system {self.sysid} refused", msg.type)
                if wanted(msg):
                    return msg
        raise VehicleTimeout(f"mission download from system {self.sysid}: no {what}")

    def clear_mission(self, mission_type: int = d.MAV_MISSION_TYPE_MISSION,
                      timeout_s: float = 10.0) -> None:
        with self.subscribe("MISSION_ACK") as sub:
            msg = self._mission_exchange(
                sub, self.mav.mission_clear_all_encode(self.sysid, self.compid, mission_type),
                lambda m: m.mission_type == mission_type, time.monotonic() + timeout_s,
                "MISSION_ACK")
        if msg.type != d.MAV_MISSION_ACCEPTED:
            raise MissionError(f"clear refused by system {self.sysid}", msg.type)

    def start_mission(self, first: int = 0, last: int = -1) -> CommandAck:
        """MAV_CMD_MISSION_START (switches to MISSION; the vehicle must be armed)."""
        return self.command_long(d.MAV_CMD_MISSION_START, first, last)

    def follow_mission(self, count: int, on_reached: Callable[[int], None] | None = None,
                       sim_timeout_s: float = 600.0) -> list[int]:
        """Wait until item ``count - 1`` is reached (MISSION_ITEM_REACHED); return the seqs
        reached, in order. ``on_reached(seq)`` is called for each."""
        reached: list[int] = []
        with self.subscribe("MISSION_ITEM_REACHED") as sub:
            while not reached or reached[-1] < count - 1:
                msg = self.wait_message("MISSION_ITEM_REACHED", sub=sub,
                                        what=f"mission item {len(reached)} of {count} reached",
                                        sim_timeout_s=sim_timeout_s, timeout_s=None)
                if msg.seq not in reached:
                    reached.append(msg.seq)
                    if on_reached is not None:
                        on_reached(msg.seq)
        return reached

    # ------------------------------------------------------------------ offboard
    def send_position_target(self, pos_ned_m: Sequence[float] | None = None,
                             vel_ned_mps: Sequence[float] | None = None,
                             acc_ned_mps2: Sequence[float] | None = None,
                             yaw_rad: float | None = None) -> None:
        """One SET_POSITION_TARGET_LOCAL_NED; what is None is masked out (type_mask)."""
        self.send(position_target(self.mav, self.sysid, self.compid,
                                  int(self.sim_time_now_s() * 1e3),
                                  pos_ned_m, vel_ned_mps, acc_ned_mps2, yaw_rad))

    def send_attitude_target(self, euler_rad: Sequence[float], thrust: float | None = None
                             ) -> None:
        """One SET_ATTITUDE_TARGET (ZYX Euler angles; body rates ignored; thrust 0..1 or
        None: ignored)."""
        self.send(attitude_target(self.mav, self.sysid, self.compid,
                                  int(self.sim_time_now_s() * 1e3),
                                  euler_rad, thrust))

    def offboard(self, rate_hz: float = 20.0) -> "OffboardStream":
        """A stream of setpoints at ``rate_hz`` wall time; ``stream.set(...)`` changes what it
        sends, ``stream.follow(fn)`` sends ``fn(sim_time_s)``. Use as a context manager;
        ``stream.start_mode()`` switches to OFFBOARD once setpoints flow (PX4's rule)."""
        return OffboardStream(self, rate_hz)


def join_statustext(msgs) -> str:
    """The texts of STATUSTEXT messages, chunks of one long text (same non-zero ``id``,
    MAVLink 2's chunking) joined back together, separate texts separated by "; "."""
    texts: list[str] = []
    last_id = None
    for m in msgs:
        text = _text(m.text)
        if m.id and m.id == last_id and texts:
            texts[-1] += text
        else:
            texts.append(text)
        last_id = m.id or None
    return "; ".join(texts)


def _text(value) -> str:
    """A char[] field as text (pymavlink gives str or bytes, NUL-padded)."""
    if isinstance(value, bytes):
        value = value.decode("utf-8", "replace")
    return value.rstrip("\x00")


def _param_name(msg) -> str:
    return _text(msg.param_id)


def position_target(mav, sysid: int, compid: int, time_boot_ms: int, pos_ned_m=None,
                    vel_ned_mps=None, acc_ned_mps2=None, yaw_rad=None):
    """A SET_POSITION_TARGET_LOCAL_NED with the type_mask of what is given."""
    mask = 0
    nan3 = [0.0, 0.0, 0.0]
    if pos_ned_m is None:
        mask |= 0b111
    if vel_ned_mps is None:
        mask |= 0b111 << 3
    if acc_ned_mps2 is None:
        mask |= 0b111 << 6
    if yaw_rad is None:
        mask |= d.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    mask |= d.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
    p = nan3 if pos_ned_m is None else [float(x) for x in pos_ned_m]
    v = nan3 if vel_ned_mps is None else [float(x) for x in vel_ned_mps]
    a = nan3 if acc_ned_mps2 is None else [float(x) for x in acc_ned_mps2]
    return mav.set_position_target_local_ned_encode(
        time_boot_ms, sysid, compid, d.MAV_FRAME_LOCAL_NED, mask, *p, *v, *a,
        0.0 if yaw_rad is None else float(yaw_rad), 0.0)


def attitude_target(mav, sysid: int, compid: int, time_boot_ms: int, euler_rad,
                    thrust: float | None = None):
    """A SET_ATTITUDE_TARGET of ZYX Euler angles, body rates ignored."""
    q = quat_wxyz_from_euler(np.asarray(euler_rad, dtype=float))
    mask = (d.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
            | d.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
            | d.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)
    if thrust is None:
        mask |= d.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
    fields = dict(time_boot_ms=time_boot_ms, target_system=sysid, target_component=compid,
                  type_mask=mask, q=[float(x) for x in q], body_roll_rate=0.0,
                  body_pitch_rate=0.0, body_yaw_rate=0.0,
                  thrust=0.5 if thrust is None else float(thrust))
    return mav.set_attitude_target_encode(**fields, **zero_extensions(
        d.MAVLink_set_attitude_target_message, fields))


def zero_extensions(cls, given: dict) -> dict:
    """Zeros for the fields of message class ``cls`` that ``given`` lacks: the extension fields
    that differ between pymavlink releases, since the dialect is generated from the installed
    one's XML (SET_ATTITUDE_TARGET's ``thrust_body``, float[3], is in some MAVLink versions and
    in none of pymavlink 2.4.40 .. 2.4.50). A zero extension is what a receiver that lacks the
    field sees anyway (MAVLink 2 trims trailing zeros)."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    types = dict(zip(cls.fieldnames, cls.fieldtypes))
    out = {}
    for name in cls.fieldnames:
        if name not in given:
            zero = 0.0 if types[name] in ("float", "double") else 0
            out[name] = [zero] * lengths[name] if lengths[name] else zero
    return out


class OffboardStream:
    """Sends setpoints at a fixed wall rate from a thread until closed: a constant one
    (``set``, position-target keywords) or one computed from the vehicle's simulated time
    (``follow(fn)``; ``fn(sim_time_s)``, called with ``Vehicle.sim_time_now_s()``, returns
    position-target keywords, or
    ``{"euler_rad": ..., "thrust": ...}`` for an attitude target)."""

    def __init__(self, vehicle: Vehicle, rate_hz: float):
        if not 0 < rate_hz <= 250:
            raise ValueError(f"offboard rate {rate_hz} Hz: expected 0 < rate <= 250")
        self.vehicle = vehicle
        self.period_s = 1.0 / rate_hz
        self._source: Callable[[float], dict] | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.sent = 0
        self.errors: list[str] = []
        self._thread = threading.Thread(target=self._run, daemon=True, name="offboard")

    def set(self, pos_ned_m=None, vel_ned_mps=None, acc_ned_mps2=None, yaw_rad=None) -> None:
        target = dict(pos_ned_m=pos_ned_m, vel_ned_mps=vel_ned_mps, acc_ned_mps2=acc_ned_mps2,
                      yaw_rad=yaw_rad)
        self.follow(lambda t_s: target)

    def follow(self, source: Callable[[float], dict]) -> None:
        with self._lock:
            self._source = source

    def start_mode(self) -> CommandAck:
        """Switch to OFFBOARD after the first setpoints went out."""
        deadline = time.monotonic() + 2.0
        while self.sent < 3 and time.monotonic() < deadline:
            time.sleep(self.period_s)
        return self.vehicle.set_mode(Mode.OFFBOARD)

    def _run(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            with self._lock:
                source = self._source
            if source is not None:
                try:
                    target = source(self.vehicle.sim_time_now_s())
                    if "euler_rad" in target:
                        self.vehicle.send_attitude_target(**target)
                    else:
                        self.vehicle.send_position_target(**target)
                    self.sent += 1
                except Exception as exc:  # a bad source stops the stream, visibly
                    self.errors.append(f"{type(exc).__name__}: {exc}")
                    return
            next_t += self.period_s
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def __enter__(self) -> "OffboardStream":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

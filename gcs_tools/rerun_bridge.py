"""Decoded MAVLink telemetry into an explicit Rerun recording (``heli-gcs record``, and importable).

``open_recording(...)`` makes a ``rr.RecordingStream`` with the sinks asked for (an ``.rrd`` file
with the blueprint inside, a spawned viewer, a viewer at a gRPC URL, or ``web=WebViewer()``:
Rerun's own gRPC server holding the live recording plus the web viewer shipped in rerun-sdk
served over HTTP, for a browser on this or another machine; ``WebViewer.url`` is the page).
``RerunBridge(rec)`` takes one decoded pymavlink message at a time (``handle``), from any number
of vehicles told apart by system id, and logs it under ``vehicle<sysid>/...`` (entity paths in
``rerun_layout``) on the ``sim_time`` timeline: a message's ``time_boot_ms`` (or ``time_usec``,
the dialect's messages), else the latest sim time seen from that vehicle.

High-rate rows are buffered per entity and sent with ``send_columns``; the buffers are sent and
the recording flushed every ``flush_interval_s`` of wall time (or when they grow large), so a
bridge killed without warning leaves a file readable up to its last flush. Text (STATUSTEXT,
mode and arm changes, landed state) and the seldom-changing 3D items (trail, home, mission) go
straight through ``rec.log``. A malformed message is counted in ``errors`` and never
raises out of ``handle``; a type the bridge does not log is counted in ``ignored``.

Not thread-safe: call it from the one thread that receives the messages.

One file (about 550 lines): one handler per MAVLink message into one recording; the layout is
``rerun_layout``.
"""

from __future__ import annotations

import math
import re
import socket
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable
from urllib.parse import quote

import numpy as np
import rerun as rr

from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.frames import euler_from_quat_wxyz

from . import rerun_layout as lay
from . import messages
from .link import LinkError
from .rerun_layout import ATTITUDE_AXES, FLAP_AXES, POSITION_AXES

TIMELINE = "sim_time"
OPEN_AXIS_HALF_M = 25.0  # the corridor box's half extent around the vehicle on unbounded axes
TRAIL_PERIOD_NS = 500_000_000  # the trail strip is re-logged every 0.5 s of sim time
MAX_BUFFERED_ROWS = 5000

# STATUSTEXT severity (MAV_SEVERITY 0..7) -> Rerun level
_LEVELS = [rr.TextLogLevel.CRITICAL] * 3 + [rr.TextLogLevel.ERROR, rr.TextLogLevel.WARN,
                                            rr.TextLogLevel.INFO, rr.TextLogLevel.INFO,
                                            rr.TextLogLevel.DEBUG]
_NAME_RE = re.compile(r"[^A-Za-z0-9_]")


@dataclass(frozen=True)
class WebViewer:
    """Rerun in a browser (rerun-sdk 0.41: ``rr.GrpcServerSink`` and ``rr.serve_web_viewer``):
    the recording is served live by a gRPC server on ``bind_ip:grpc_port`` (it keeps what was
    logged, up to ``memory_limit``, for viewers that connect late), and the web viewer's page
    over HTTP on ``web_port`` (all interfaces: rerun-sdk offers no other). ``host`` is the name
    a browser reaches this machine by (``localhost`` through an SSH tunnel of both ports);
    another name is also allowed as a CORS origin by the gRPC server."""

    web_port: int = 9090
    grpc_port: int = 9876
    host: str = "localhost"
    bind_ip: str = "0.0.0.0"
    memory_limit: str = "25%"

    @property
    def grpc_url(self) -> str:
        return f"rerun+http://{self.host}:{self.grpc_port}/proxy"

    @property
    def url(self) -> str:
        """The page to open: the web viewer, connecting to the recording's gRPC server."""
        return f"http://{self.host}:{self.web_port}/?url={quote(self.grpc_url, safe='')}"

    def origins(self) -> list[str]:
        """Extra CORS origins for the gRPC server (Rerun allows localhost already)."""
        local = self.host in ("localhost", "127.0.0.1", "::1")
        return [] if local else [f"http://{self.host}:{self.web_port}"]

    def check_ports(self) -> None:
        """LinkError naming the port when either is taken (the gRPC sink itself would only log
        it and drop every message)."""
        for port, what, ip in ((self.grpc_port, "gRPC server (--grpc-port)", self.bind_ip),
                               (self.web_port, "web viewer (--web-port)", "0.0.0.0")):
            if not 0 < port < 65536:
                raise ValueError(f"the Rerun {what} port must be 1..65535, got {port}")
            probe = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            try:
                probe.bind((ip, port))
            except OSError as exc:
                raise LinkError(f"TCP port {port} for the Rerun {what} is in use ({exc}): "
                                f"another viewer or heli-gcs record --web? pick another "
                                f"port") from exc
            finally:
                probe.close()


def open_recording(*, save: Path | str | None = None, spawn: bool = False,
                   connect: str | None = None, web: WebViewer | None = None,
                   application_id: str = "heli_sitl", recording_id: str | None = None,
                   sysids: Iterable[int] = ()) -> rr.RecordingStream:
    """A new recording (never the global one) streaming to: the file ``save`` (parents
    created), a viewer spawned here (``spawn``), the viewer at the gRPC URL ``connect``
    (e.g. ``rerun+http://127.0.0.1:9876/proxy``), and/or a browser (``web``, see
    ``WebViewer``: the page is ``web.url``, served until this process ends). The default
    blueprint covers ``sysids``; the bridge sends a new one when another vehicle appears. The
    file is written in place, not atomically: a live recording must be readable up to the
    moment the process dies."""
    if save is None and not spawn and connect is None and web is None:
        raise ValueError("open_recording needs a sink: save=<file.rrd>, spawn=True, "
                         "connect=<rerun+http://host:port/proxy> or web=WebViewer()")
    if web is not None:
        web.check_ports()
    rec = rr.RecordingStream(application_id, recording_id=recording_id)
    sinks = []
    if save is not None:
        path = Path(save)
        path.parent.mkdir(parents=True, exist_ok=True)
        sinks.append(rr.FileSink(str(path)))
    if spawn:
        rec.spawn(connect=False)  # the spawned viewer listens on GrpcSink's default URL
        sinks.append(rr.GrpcSink())
    if connect is not None:
        sinks.append(rr.GrpcSink(connect))
    if web is not None:
        sinks.append(rr.GrpcServerSink(bind_ip=web.bind_ip, port=web.grpc_port,
                                       server_memory_limit=web.memory_limit,
                                       cors_allow_origin=web.origins() or None))
    sysids = list(sysids)
    rec.set_sinks(*sinks, default_blueprint=lay.blueprint(sysids) if sysids else None)
    if web is not None:
        try:
            rr.serve_web_viewer(web_port=web.web_port, open_browser=False,
                                connect_to=web.grpc_url)
        except RuntimeError as exc:
            rec.disconnect()
            raise LinkError(f"the Rerun web viewer could not be served on port "
                            f"{web.web_port}: {exc}") from exc
    return rec


@dataclass
class _Rows:
    """Buffered rows of one entity: ``kind`` is scalar, pose (xyz + quaternion xyzw), point or
    box (center + half sizes, or None for "no box at this time")."""
    kind: str
    t_ns: list = field(default_factory=list)
    rows: list = field(default_factory=list)


@dataclass
class _Vehicle:
    sysid: int
    root: str
    t_ns: int = 0  # latest sim time seen
    pos_ned_m: np.ndarray | None = None
    q_xyzw: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))
    trail: deque = field(default_factory=deque)
    trail_logged_ns: int | None = None
    mode: object = "unset"
    armed: bool | None = None
    landed_state: int | None = None
    mission_ned_m: np.ndarray | None = None
    mission_seq: int | None = None
    home_ned_m: np.ndarray | None = None
    text_chunks: dict = field(default_factory=dict)  # STATUSTEXT id -> (severity, [chunks])


def _f(x) -> float:
    return float(x)


def _vec(values, n: int) -> np.ndarray:
    a = np.asarray(values, dtype=float).reshape(-1)
    if a.shape != (n,):
        raise ValueError(f"expected {n} values, got {a.size}")
    return a


class RerunBridge:
    """Logs decoded MAVLink messages from one or more vehicles into ``recording``."""

    def __init__(self, recording: rr.RecordingStream, *, flush_interval_s: float = 0.5,
                 trail_points: int = 600, sysids: Iterable[int] = ()):
        """``trail_points``: how many LOCAL_POSITION_NED samples the trail keeps (600 is 30 s
        at 20 Hz). ``sysids``: vehicles the recording's default blueprint already shows."""
        if flush_interval_s <= 0 or trail_points < 2:
            raise ValueError("flush_interval_s must be > 0 and trail_points >= 2")
        self.recording = recording
        self.flush_interval_s = float(flush_interval_s)
        self.trail_points = int(trail_points)
        self.handled = 0
        self.ignored = 0
        self.errors = 0
        self.flush_timeouts = 0
        self.last_error = ""
        self._vehicles: dict[int, _Vehicle] = {}
        self._blueprint_sysids = set(int(s) for s in sysids)
        self._buffers: dict[str, _Rows] = {}
        self._buffered = 0
        self._oldest_wall = 0.0
        self._styled: set[str] = set()
        self._started: set[str] = set()  # scalar entities that have had a finite value
        self._handlers = {
            "HEARTBEAT": self._heartbeat, "ATTITUDE": self._attitude,
            "ATTITUDE_QUATERNION": self._attitude_quaternion,
            "LOCAL_POSITION_NED": self._local_position,
            "POSITION_TARGET_LOCAL_NED": self._position_target,
            "ATTITUDE_TARGET": self._attitude_target, "HOME_POSITION": self._home_position,
            "MISSION_CURRENT": self._mission_current, "EXTENDED_SYS_STATE": self._ext_sys_state,
            "STATUSTEXT": self._statustext, "NAMED_VALUE_FLOAT": self._named_value_float,
            "HELI_ROTOR_STATE": self._rotor_state, "HELI_PPF_STATE": self._ppf_state,
            "HELI_SAFETY_STATE": self._safety_state, "HELI_DIST_ESTIMATE": self._dist_estimate,
        }
        # streamed by default but not plotted: they still advance the vehicle's sim time
        for name in ("SYS_STATUS", "GLOBAL_POSITION_INT", "GPS_RAW_INT", "VFR_HUD",
                     "BATTERY_STATUS", "SYSTEM_TIME", "CURRENT_MODE"):
            self._handlers[name] = lambda v, msg: None

    # -- entry points ---------------------------------------------------------------------
    def handle(self, msg) -> None:
        """Log one decoded message. Never raises for a bad message (see ``errors``)."""
        v = t_before = None
        try:
            kind = msg.get_type()
            handler = self._handlers.get(kind)
            if handler is None or (kind == "HEARTBEAT" and msg.get_srcComponent()
                                   != d.MAV_COMP_ID_AUTOPILOT1):
                if kind == "BAD_DATA":
                    self.errors += 1
                    self.last_error = f"BAD_DATA: {getattr(msg, 'reason', 'undecodable bytes')}"
                else:
                    self.ignored += 1
                return
            v = self._vehicle(msg.get_srcSystem())
            t_before = v.t_ns
            t_ns = _msg_time_ns(msg)
            if t_ns is not None:
                v.t_ns = t_ns
            handler(v, msg)
            self.handled += 1
        except Exception as exc:  # a malformed message: count it, keep the rest of the stream
            if v is not None:
                v.t_ns = t_before  # its time is not to be trusted either
            self.errors += 1
            self.last_error = f"{_type_of(msg)}: {exc!r}"
        self.maybe_flush()

    def maybe_flush(self) -> None:
        """Flush if the oldest buffered row is older than ``flush_interval_s`` (call it while
        no messages arrive, so the file keeps up). A viewer too slow to take the data within
        a second is counted in ``flush_timeouts``; the data stays queued in the SDK."""
        if self._buffered and (self._buffered >= MAX_BUFFERED_ROWS or time.monotonic()
                               - self._oldest_wall >= self.flush_interval_s):
            try:
                self.flush(timeout_s=1.0)
            except RuntimeError:  # rerun's "Flush timed out"
                self.flush_timeouts += 1

    def flush(self, timeout_s: float = 10.0) -> None:
        """Send every buffered row and wait (at most ``timeout_s``) until the sinks have it."""
        self._send_buffers()
        self.recording.flush(timeout_sec=timeout_s)

    def close(self) -> None:
        """Log pending STATUSTEXT chunks and flush. The recording stays open (its owner calls
        ``recording.disconnect()``, which also writes the file's footer)."""
        for v in self._vehicles.values():
            for chunk_id in list(v.text_chunks):
                self._emit_statustext(v, chunk_id)
        self.flush()

    def set_mission(self, sysid: int, waypoints_ned_m) -> None:
        """Show vehicle ``sysid``'s mission (waypoints in its local NED frame [m], shape (n, 3);
        n = 0 clears it), from the vehicle's latest sim time on."""
        wp = np.asarray(waypoints_ned_m, dtype=float)
        if wp.size == 0:
            wp = np.zeros((0, 3))
        if wp.ndim != 2 or wp.shape[1] != 3 or not np.all(np.isfinite(wp)):
            raise ValueError(f"set_mission: waypoints_ned_m must be a finite (n, 3) array, "
                             f"got shape {wp.shape}")
        v = self._vehicle(sysid)
        v.mission_ned_m = wp
        self._log(v, "world/mission", rr.Points3D(wp), rr.LineStrips3D([wp] if len(wp) else []))
        self._log_mission_current(v)

    def set_home(self, sysid: int, home_ned_m) -> None:
        """Show vehicle ``sysid``'s home (local NED [m]); HOME_POSITION does this too."""
        home = np.asarray(home_ned_m, dtype=float).reshape(-1)
        if home.shape != (3,) or not np.all(np.isfinite(home)):
            raise ValueError(f"set_home: home_ned_m must be 3 finite numbers, got {home}")
        v = self._vehicle(sysid)
        if v.home_ned_m is None or not np.array_equal(home, v.home_ned_m):
            v.home_ned_m = home
            self._log(v, "world/home", rr.Points3D([home]))

    @property
    def sysids(self) -> list[int]:
        return sorted(self._vehicles)

    # -- plumbing -------------------------------------------------------------------------
    def _vehicle(self, sysid: int) -> _Vehicle:
        sysid = int(sysid)
        v = self._vehicles.get(sysid)
        if v is None:
            v = self._vehicles[sysid] = _Vehicle(sysid, lay.root(sysid),
                                                 trail=deque(maxlen=self.trail_points))
            for path, archetypes in lay.world_styles(sysid).items():
                archetypes = archetypes if isinstance(archetypes, list) else [archetypes]
                self.recording.log(path, *archetypes, static=True)
            if sysid not in self._blueprint_sysids:  # a new vehicle: a layout with its tab
                self._blueprint_sysids.add(sysid)
                self.recording.send_blueprint(lay.blueprint(sorted(self._blueprint_sysids)),
                                              make_active=True, make_default=True)
        return v

    def _row(self, v: _Vehicle, path: str, kind: str, row) -> None:
        full = f"{v.root}/{path}"
        buf = self._buffers.get(full)
        if buf is None:
            buf = self._buffers[full] = _Rows(kind)
        if not self._buffered:
            self._oldest_wall = time.monotonic()
        buf.t_ns.append(v.t_ns)
        buf.rows.append(row)
        self._buffered += 1

    def _scalar(self, v: _Vehicle, path: str, value) -> None:
        """One sample of a series. NaN means "not available": skipped until the series has
        had a finite value, logged after that (so the plot shows the gap)."""
        x = _f(value)
        full = f"{v.root}/{path}"
        if math.isfinite(x):
            self._started.add(full)
        elif full not in self._started:
            return
        if full not in self._styled:
            self._styled.add(full)
            self.recording.log(full, lay.series_style(full), static=True)
        self._row(v, path, "scalar", x)

    def _log(self, v: _Vehicle, path: str, *archetypes) -> None:
        """Log now (not buffered) at the vehicle's latest sim time."""
        self.recording.set_time(TIMELINE, duration=np.timedelta64(v.t_ns, "ns"))
        self.recording.log(f"{v.root}/{path}", *archetypes)

    def _text(self, v: _Vehicle, text: str, level=rr.TextLogLevel.INFO) -> None:
        self._log(v, "log", rr.TextLog(text, level=level))

    def _send_buffers(self) -> None:
        buffers, self._buffers, self._buffered = self._buffers, {}, 0
        for path, buf in buffers.items():
            times = [rr.TimeColumn(TIMELINE, duration=np.array(buf.t_ns, dtype="timedelta64[ns]"))]
            self.recording.send_columns(path, indexes=times, columns=_columns(buf))

    # -- standard messages ----------------------------------------------------------------
    def _heartbeat(self, v: _Vehicle, msg) -> None:
        mode, armed = messages.mode(msg), messages.armed(msg)
        if mode != v.mode:
            name = mode.value if mode is not None else f"unknown (custom_mode {msg.custom_mode})"
            self._text(v, f"mode {name}")
            v.mode = mode
        if armed != v.armed:
            self._text(v, "armed" if armed else "disarmed")
            v.armed = armed

    def _attitude(self, v: _Vehicle, msg) -> None:
        for axis, x in zip(ATTITUDE_AXES, (msg.roll, msg.pitch, msg.yaw)):
            self._scalar(v, f"attitude/{axis}/value", x)

    def _attitude_quaternion(self, v: _Vehicle, msg) -> None:
        q = np.array([_f(msg.q2), _f(msg.q3), _f(msg.q4), _f(msg.q1)])  # MAVLink w,x,y,z
        norm = np.linalg.norm(q)
        if not (np.isfinite(norm) and norm > 0.0):
            raise ValueError(f"quaternion {q} is not a rotation")
        v.q_xyzw = q / norm
        self._pose(v)

    def _local_position(self, v: _Vehicle, msg) -> None:
        p = np.array([_f(msg.x), _f(msg.y), _f(msg.z)])
        for axis, x in zip(POSITION_AXES, p):
            self._scalar(v, f"position/{axis}/value", x)
        if not np.all(np.isfinite(p)):
            return
        v.pos_ned_m = p
        self._pose(v)
        v.trail.append(p)
        if v.trail_logged_ns is None or abs(v.t_ns - v.trail_logged_ns) >= TRAIL_PERIOD_NS:
            v.trail_logged_ns = v.t_ns
            self._log(v, "world/trail", rr.LineStrips3D([np.array(v.trail)]))

    def _pose(self, v: _Vehicle) -> None:
        if v.pos_ned_m is not None:
            self._row(v, "world/heli", "pose", np.concatenate([v.pos_ned_m, v.q_xyzw]))

    def _position_target(self, v: _Vehicle, msg) -> None:
        mask = int(msg.type_mask)
        p = [_f(msg.x), _f(msg.y), _f(msg.z)]
        for i, axis in enumerate(POSITION_AXES):
            if not mask & (1 << i):  # POSITION_TARGET_TYPEMASK_{X,Y,Z}_IGNORE
                self._scalar(v, f"position/{axis}/setpoint", p[i])
        if not mask & 0b111 and all(math.isfinite(x) for x in p):
            self._row(v, "world/setpoint", "point", p)
        if not mask & d.POSITION_TARGET_TYPEMASK_YAW_IGNORE:
            self._scalar(v, "attitude/yaw/reference", msg.yaw)

    def _attitude_target(self, v: _Vehicle, msg) -> None:
        if int(msg.type_mask) & d.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE:
            return
        euler = euler_from_quat_wxyz(_vec(msg.q, 4))
        for axis, x in zip(ATTITUDE_AXES, euler):
            self._scalar(v, f"attitude/{axis}/reference", x)

    def _home_position(self, v: _Vehicle, msg) -> None:
        self.set_home(v.sysid, [_f(msg.x), _f(msg.y), _f(msg.z)])

    def _mission_current(self, v: _Vehicle, msg) -> None:
        seq = int(msg.seq)
        if seq != v.mission_seq:
            v.mission_seq = seq
            self._log_mission_current(v)

    def _log_mission_current(self, v: _Vehicle) -> None:
        wp, seq = v.mission_ned_m, v.mission_seq
        if wp is not None and seq is not None:
            self._log(v, "world/mission_current", rr.Points3D(wp[seq:seq + 1]))

    def _ext_sys_state(self, v: _Vehicle, msg) -> None:
        state = int(msg.landed_state)
        if state != v.landed_state:
            v.landed_state = state
            self._text(v, f"landed state {messages.enum_short('MAV_LANDED_STATE', state)}",
                       rr.TextLogLevel.DEBUG)

    def _statustext(self, v: _Vehicle, msg) -> None:
        """Long texts come in 50-character chunks sharing a nonzero id; the last is shorter."""
        text, chunk_id = str(msg.text), int(msg.id)
        if chunk_id == 0:
            self._text(v, text, _level(msg.severity))
            return
        for other in [c for c in v.text_chunks if c != chunk_id]:  # an unfinished older text
            self._emit_statustext(v, other)
        v.text_chunks.setdefault(chunk_id, (int(msg.severity), []))[1].append(text)
        if len(text) < 50:
            self._emit_statustext(v, chunk_id)

    def _emit_statustext(self, v: _Vehicle, chunk_id: int) -> None:
        severity, parts = v.text_chunks.pop(chunk_id)
        self._text(v, "".join(parts), _level(severity))

    def _named_value_float(self, v: _Vehicle, msg) -> None:
        name = _NAME_RE.sub("_", str(msg.name)) or "unnamed"
        group = "loop" if name.startswith("CTL_") else "named"
        self._scalar(v, f"{group}/{name}", msg.value)

    # -- dialect messages -----------------------------------------------------------------
    def _rotor_state(self, v: _Vehicle, msg) -> None:
        self._scalar(v, "flapping/a/value", msg.flap_a)
        self._scalar(v, "flapping/b/value", msg.flap_b)
        for i, u in enumerate(_vec(msg.actuator, 4)):
            self._scalar(v, f"inputs/u{i}", u)

    def _ppf_state(self, v: _Vehicle, msg) -> None:
        error, bound = _vec(msg.error, 4), _vec(msg.bound, 4)
        for c, e, rho in zip(lay.ERROR_CHANNELS, error, bound):
            self._scalar(v, f"errors/{c}/error", e)
            self._scalar(v, f"errors/{c}/bound_lo", -rho)
            self._scalar(v, f"errors/{c}/bound_hi", rho)
        for axis, x in zip(FLAP_AXES, _vec(msg.flap_d, 2)):
            self._scalar(v, f"flapping/{axis}/reference", x)
        for axis, x in zip(FLAP_AXES, _vec(msg.blf_margin, 2)):
            self._scalar(v, f"margins/blf_{axis}", x)
        for loop, x in zip(lay.NN_LOOPS, _vec(msg.nn_norm, 3)):
            self._scalar(v, f"controller/nn_norm/{loop}", x)

    def _safety_state(self, v: _Vehicle, msg) -> None:
        safe, lower, upper = _vec(msg.safe_ref, 8), _vec(msg.lower, 8), _vec(msg.upper, 8)
        margin, case = _vec(msg.margin, 8), _vec(msg.spa_case, 8)
        for i, (group, axis, name) in enumerate(lay.CONSTRAINED_CHANNELS):
            self._scalar(v, f"{group}/{axis}/safe_ref", safe[i])
            self._scalar(v, f"{group}/{axis}/lower", lower[i])
            self._scalar(v, f"{group}/{axis}/upper", upper[i])
            self._scalar(v, f"margins/{name}", margin[i])
            # case 0 = "not protected": shown as a gap once the channel has been protected
            self._scalar(v, f"controller/spa_case/{name}", case[i] if case[i] else math.nan)
        self._row(v, "world/corridor", "box", self._corridor(v, lower[:3], upper[:3]))

    def _corridor(self, v: _Vehicle, lo: np.ndarray, hi: np.ndarray):
        """The position box lower..upper; an unbounded side reaches OPEN_AXIS_HALF_M beyond
        the vehicle (or the other bound). None if no position channel is bounded."""
        if not (np.isfinite(lo).any() or np.isfinite(hi).any()):
            return None
        p = v.pos_ned_m if v.pos_ned_m is not None else np.zeros(3)
        lo_f = np.where(np.isfinite(lo), lo,
                        np.where(np.isfinite(hi), np.minimum(p, hi), p) - OPEN_AXIS_HALF_M)
        hi_f = np.where(np.isfinite(hi), hi,
                        np.where(np.isfinite(lo), np.maximum(p, lo), p) + OPEN_AXIS_HALF_M)
        return np.concatenate([(lo_f + hi_f) / 2.0, np.abs(hi_f - lo_f) / 2.0])

    def _dist_estimate(self, v: _Vehicle, msg) -> None:
        loop = int(msg.loop)
        name, components = lay.DIST_LOOPS.get(loop, (f"loop{loop}", ("x", "y", "z")))
        for c, x, rate in zip(components, _vec(msg.estimate, 3), _vec(msg.estimate_rate, 3)):
            self._scalar(v, f"disturbance/{name}/{c}", x)
            self._scalar(v, f"disturbance_rate/{name}/{c}", rate)


def _columns(buf: _Rows):
    """The component columns of one entity's buffered rows."""
    if buf.kind == "scalar":
        return rr.Scalars.columns(scalars=np.array(buf.rows, dtype=float))
    if buf.kind == "pose":
        a = np.array(buf.rows, dtype=float)
        return rr.Transform3D.columns(translation=a[:, :3], quaternion=a[:, 3:])
    if buf.kind == "point":
        return rr.Points3D.columns(positions=np.array(buf.rows, dtype=float))
    boxes = np.array([r for r in buf.rows if r is not None], dtype=float).reshape(-1, 6)
    return rr.Boxes3D.columns(centers=boxes[:, :3], half_sizes=boxes[:, 3:]).partition(
        [0 if r is None else 1 for r in buf.rows])


def _msg_time_ns(msg) -> int | None:
    """Sim time [ns] of a message: ``time_boot_ms``, else a nonzero ``time_usec``."""
    ms = getattr(msg, "time_boot_ms", None)
    if ms is not None:
        return int(ms) * 1_000_000
    us = getattr(msg, "time_usec", None)
    if us:
        return int(us) * 1_000
    return None


def _level(severity) -> str:
    return _LEVELS[min(max(int(severity), 0), 7)]


def _type_of(msg) -> str:
    try:
        return str(msg.get_type())
    except Exception:
        return type(msg).__name__

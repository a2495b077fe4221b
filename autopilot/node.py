"""The autopilot process's node: the only code of ``autopilot`` that owns sockets and clocks.

It wires the sans-I/O pieces together:

* the HIL link (``protocol/hil.py``) to the plant on UDP 4560+N: every state the plant sends is
  the autopilot's clock; the vehicle core (``vehicle.py``) ticks once per control period of
  simulated time and its command answers that state (the plant waits for it in every mode
  but its free-running one: lockstep steps at once, real time on a wall-clock schedule);
* two GCS-facing links (``udp.py``): the GCS link (18570+N -> 14550) and the API link
  (14580+N -> 14540+N), each with its own parameter, command and mission machines and stream
  scheduler (``protocol/*``) over one shared parameter store and mission stores;
* a streamed reference (HELI_REFERENCE, ``guidance/reference_stream.py``) that the vehicle
  flies but that has no sample for a state's instant yet holds that state's tick and its
  answer until the sample comes (or REFERENCE_WAIT_S of wall time passed): the plant waits for
  the answer, so the stream is part of the lockstep;
* HEARTBEAT at 1 Hz of wall time on both GCS links (never behind the control loop: the loop
  waits in ``select`` with a timeout that ends at the next heartbeat), telemetry streams on
  simulated time (so a lockstep flight's telemetry is the same at any speed), STATUSTEXT for the
  vehicle's events.

A packet never ends the loop: undecodable frames are counted, a handler's exception is logged
and counted, and the loop goes on. Loop statistics (control period, jitter, overruns) are kept
in ``LoopStats`` (``loop_stats.py``) and sent as NAMED_VALUE_FLOAT once per simulated second
(``heli-sitl`` prints them at exit).

What is not here: the vehicle's commands (``protocol/vehicle_commands.py``: ARM_DISARM's force
magic, DO_SET_MODE in the identity's numbering, DO_REPOSITION's conversion, the mission
server's callbacks with ArduPilot's home at seq 0), the setpoints'
checks (``protocol/setpoints.py``), arming (``guidance/arming.py``). The node reads the vehicle
through its public methods only (tests/contract/test_vehicle_privacy.py).

Size (about 630 lines, over the ~500 of style.md): the sockets of three links, the two clocks
(wall time for heartbeats, link timers and pacing; simulated time for ticks and streams), the
loop with its lockstep hold for a streamed reference, the heartbeat watchdog thread and the
sending under one lock are one process edge; each piece is small and they share the sockets
and the lock.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from . import failsafe as fs
from .boot import BootBeacon
from .clock import Clock, MonotonicClock
from .loop_stats import LoopStats
from .mavlink.codec import dialect as d
from .mavlink.codec import make_codec, parse
from .mavlink import framing
from .mavlink.ports import Ports
from .mavlink.signing import UNSIGNED_ALLOWED, enable_signing
from .params import ParamStore, check
from .protocol import telemetry
from .protocol.commands import CommandDispatcher
from .protocol.hil import HilClient, HilFrame
from .protocol.mission_server import MissionServer, MissionStore
from .protocol.param_server import ParamServer
from .protocol.setpoints import frame_problem
from .protocol.streams import StreamScheduler
from .protocol.telemetry import TelemetryContext
from .protocol.vehicle_commands import plan_callbacks, register_vehicle_commands
from .mavlink.modes import MODE_TABLE, Mode
from .tlog import Tlog
from .udp import UdpLink, wait_readable
from .guidance.arming import idle_command
from .vehicle import Vehicle

log = logging.getLogger("autopilot")

HIL_DATAGRAMS_PER_PASS = 512  # from the plant's socket, up to its next state (a flood is bounded)
GCS_DATAGRAMS_PER_PASS = 16  # per link and loop pass: a flood waits in the kernel buffer
GCS_BUDGET_S = 0.001  # ... and at most this much wall time of ground traffic per pass, so a
# flood cannot slow the control loop (the kernel drops what overflows its buffer)
TELEMETRY_DATAGRAM_BYTES = 1200  # a tick's telemetry frames share datagrams up to this size
# (under any path MTU; a MAVLink 2 frame is at most 280 bytes)
HEARTBEAT_MIN_GAP_S = 0.05  # a change is sent at once, but not more often than this (a flag
# toggling at a constraint's edge must not become a heartbeat per tick)
LOCKSTEP_SPIN_S = 0.002  # after an answer, poll this long for the next state before sleeping
CPU_SAMPLE_EVERY = 16  # the loop statistics' CPU time per tick: measured on one tick in this
FAILSAFE_EVERY_S = 0.01  # wall time between failsafe evaluations (and at once on a change)
WARN_EVERY_S = 1.0  # the same refusal STATUSTEXT at most this often (a NaN setpoint stream)
HEARTBEAT_PERIOD_S = 1.0  # wall time between HEARTBEATs (MAVLink's 1 Hz)
WATCHDOG_POLL_S = 0.25  # the heartbeat watchdog looks this often ...
WATCHDOG_GAP_S = 1.5  # ... and beats when the loop sent none for this long (MAVSDK: 3 s)
HIL_PEER_TIMEOUT_S = 1e9  # the plant stays the HIL peer (it is fixed, never forgotten)
REFERENCE_WAIT_S = 3.0  # wall time a tick waits for a streamed reference sample (HELI_REFERENCE)
# before the stream counts as lost (a ground station that stopped without its END sample)


@dataclass
class GcsLink:
    """One GCS-facing link and its protocol machines."""

    name: str
    udp: UdpLink
    streams: StreamScheduler
    params: ParamServer = None
    commands: CommandDispatcher = None
    missions: MissionServer = None
    heard_gcs: bool = False


@dataclass
class NodeOptions:
    ports: Ports
    identity: str = "generic"
    speedup: float | None = None  # the plant's real-time pacing (None: lockstep): the wall
    # period the loop statistics count overruns against, and no polling for the next state
    epoch_at_boot_us: int = field(default_factory=lambda: int(time.time() * 1e6))
    signing_key: bytes | None = field(default=None, repr=False)  # never shown
    tlog: str | None = None  # path of the ground links' .tlog (autopilot/tlog.py), or None
    wait_gcs: bool = False  # no kick-off to the plant (simulated time stays at 0) until a
    # heartbeat is heard on the API link (a script or MAVSDK that flies on the vehicle's clock)
    boot: BootBeacon | None = None  # the boot beacon whose ground links and codec the
    # node takes over (bound before the process loaded its controllers), or None: bound here


class AutopilotNode:
    """Sockets and loop around one ``Vehicle`` (see the module docstring)."""

    def __init__(self, vehicle: Vehicle, store: ParamStore, options: NodeOptions,
                 clock: Clock | None = None):
        self.vehicle = vehicle
        self.store = store
        self.opt = options
        self.clock = clock or MonotonicClock()
        ports = options.ports
        self.sysid = ports.sysid
        self.codec = make_codec(self.sysid, d.MAV_COMP_ID_AUTOPILOT1)
        self.rx_codec = make_codec(self.sysid, d.MAV_COMP_ID_AUTOPILOT1)
        # the ground links have their own codecs: signed when a key is given (the HIL link,
        # a private loopback to the plant, is not)
        boot = options.boot
        self.gcs_codec = boot.codec if boot else make_codec(self.sysid, d.MAV_COMP_ID_AUTOPILOT1)
        self.gcs_rx_codec = make_codec(self.sysid, d.MAV_COMP_ID_AUTOPILOT1)
        if options.signing_key is not None:
            enable_signing(self.gcs_codec, options.signing_key)
            enable_signing(self.gcs_rx_codec, options.signing_key, sign_outgoing=False,
                           allow_unsigned=self._accept_unsigned)
        elif store.get("MAV_SIGN_REQ") == 1:
            log.warning("MAV_SIGN_REQ is 1 but no signing key was given (--signing-key-file): "
                        "unsigned messages are accepted")
        self.ctx = TelemetryContext(identity=options.identity, sysid=self.sysid,
                                    epoch_at_boot_us=options.epoch_at_boot_us,
                                    modes=tuple(r.mode for r in MODE_TABLE
                                                if vehicle.has_position or not r.needs_position))
        self.stats = LoopStats()
        self.hil_udp = UdpLink("HIL", (ports.host, 0), (ports.host, ports.hil),
                               peer_timeout_s=HIL_PEER_TIMEOUT_S)
        # the lockstep flag says "this autopilot answers every state", true in every mode
        self.hil = HilClient(send=self._send_hil, codec=self.codec, lockstep=True)
        self.mission_stores: dict[int, MissionStore] = {}
        gcs, api = boot.links if boot else (
            UdpLink("GCS", (ports.host, ports.gcs_local), (ports.host, ports.gcs_remote)),
            UdpLink("API", (ports.host, ports.api_local), (ports.host, ports.api_remote)))
        self.links = [self._make_link("GCS", gcs), self._make_link("API", api)]
        self.tlog = Tlog(options.tlog) if options.tlog else None
        self._fds = [self.hil_udp.fileno()] + [link.udp.fileno() for link in self.links]
        self._plant_addr = (ports.host, ports.hil)
        self._snapshot = vehicle.snapshot()
        self._snapshot_stale = False
        self._applied: np.ndarray | None = None  # the plant's applied actuators, latest state
        self._next_heartbeat_s = 0.0
        self._heartbeat_said: tuple = ()
        self._answered_at_s: float | None = None  # wall time of the last HIL answer
        self._last_tick_t_us: int | None = None
        self._period_at_version: int | None = None  # the store version period_us is of
        self._last_cmd = None
        # the heartbeat watchdog thread (see _heartbeat_watchdog) packs and sends too
        self._tx_lock = threading.Lock()
        self._last_heartbeat_s = -math.inf
        self._watchdog_stop = threading.Event()
        self.failsafe = fs.FailsafeState()
        self._failsafe_seen: tuple = ()
        self._next_failsafe_s = -math.inf
        self._gcs_heartbeat_s: float | None = None  # wall time of the last GCS heartbeat
        self.tick_errors = 0
        self._warned_s: dict[str, float] = {}
        # a state whose tick waits for the streamed reference (HELI_REFERENCE), and since when
        self._awaiting: tuple[HilFrame, float] | None = None
        self.reference_waits = 0  # ticks that waited for the stream

    # ------------------------------------------------------------------ wiring
    def _make_link(self, name: str, udp: UdpLink) -> GcsLink:
        link = GcsLink(name, udp, StreamScheduler(available=telemetry.BUILDERS))
        send = lambda msg, link=link: self._send_gcs(link, msg)  # noqa: E731
        link.params = ParamServer(self.store, send, self._broadcast, sysid=self.sysid,
                                  on_change=self._param_changed)
        link.commands = CommandDispatcher(
            send, sysid=self.sysid, compid=d.MAV_COMP_ID_AUTOPILOT1, streams=link.streams,
            message_builder=lambda mid, p: telemetry.build(mid, self.current_snapshot(), self.ctx,
                                                          p))
        link.missions = MissionServer(
            send, self.mission_stores, sysid=self.sysid, compid=d.MAV_COMP_ID_AUTOPILOT1,
            **plan_callbacks(self.vehicle, self.opt.identity,
                             lambda text: self._statustext(d.MAV_SEVERITY_WARNING, text)),
            mission_current=lambda: telemetry.mission_current(self.vehicle.snapshot(), self.ctx))
        register_vehicle_commands(link.commands, self.vehicle, self.opt.identity,
                                  link.missions.do_set_mission_current)
        return link


    # ------------------------------------------------------------------ params
    def _param_changed(self, name: str, value: float) -> None:
        for problem in check(self.store, self.vehicle.model_name):
            self._statustext(d.MAV_SEVERITY_WARNING, f"parameters: {problem}")

    def _accept_unsigned(self, _codec, msg_id: int) -> bool:
        """Signing: an unsigned or wrongly signed message is accepted unless MAV_SIGN_REQ is
        1; then only those MAVLink allows unsigned (RADIO_STATUS)."""
        return not self._signing_required() or msg_id in UNSIGNED_ALLOWED

    def _signing_required(self) -> bool:
        """MAV_SIGN_REQ 1 with a key: only correctly signed messages make their sender a peer
        (an unsigned RADIO_STATUS is read, but its sender gets nothing)."""
        return self.opt.signing_key is not None and self.store.get("MAV_SIGN_REQ") == 1

    @property
    def signing_rejected(self) -> int:
        return self.gcs_rx_codec.signing.reject_count

    # ------------------------------------------------------------------ sending
    def _pack(self, msg, codec=None) -> bytes:
        ground = codec is None
        codec = codec or self.gcs_codec
        with self._tx_lock:  # one sequence counter for the loop and the heartbeat watchdog
            data = framing.pack_next(msg, codec)
            if ground and self.tlog is not None:
                self.tlog.record(data)  # under the lock: the watchdog logs too
            return data

    def _send_hil(self, msg) -> None:
        self.hil_udp.send(self._pack(msg, self.codec), 0.0, to=self._plant_addr)

    def _send_gcs(self, link: GcsLink, msg) -> None:
        link.udp.send(self._pack(msg), self.clock.now_s())

    def _broadcast(self, msg) -> None:
        data = self._pack(msg)
        now = self.clock.now_s()
        for link in self.links:
            link.udp.send(data, now)

    def _warn_limited(self, key: str, text: str) -> None:
        """A refusal's STATUSTEXT, at most once per WARN_EVERY_S per ``key`` (others counted)."""
        now = self.clock.now_s()
        if now - self._warned_s.get(key, -math.inf) < WARN_EVERY_S:
            self.stats.warnings_suppressed += 1
            return
        self._warned_s[key] = now
        self._statustext(d.MAV_SEVERITY_WARNING, text)

    def _statustext(self, severity: int, text: str) -> None:
        log.info("%s", text)
        for msg in telemetry.statustext(text, severity):
            self._broadcast(msg)

    # ------------------------------------------------------------------ receiving
    def _on_hil_datagram(self, now_s: float, data: bytes) -> bool:
        """Handle one datagram from the plant; True when it held a new state."""
        msgs, bad = framing.parse(self.rx_codec, data, framing.HIL_STATE)
        self.stats.bad_frames += bad
        new_state = False
        for msg in msgs:
            frame = self.hil.on_message(now_s, msg)
            if frame is not None:
                new_state = True
                self._on_state(now_s, frame)
        return new_state

    def _period_us(self) -> int:
        """The control period of CTL_RATE_HZ [us], recomputed only after a parameter change
        (the store's ``version``)."""
        if self._period_at_version != self.store.version:
            self._period_at_version = self.store.version
            self.stats.period_us = int(round(1e6 / self.store.get("CTL_RATE_HZ")))
        return self.stats.period_us

    def _on_state(self, now_s: float, frame: HilFrame) -> None:
        period_us = self._period_us()
        due = (self._last_tick_t_us is None or frame.restarted
               or frame.t_us - self._last_tick_t_us >= period_us)
        if due and self._reference_pending(now_s, frame):
            return  # answered once the ground station's sample for this instant is in
        # the tick's CPU time is sampled (thread_time is a real system call, ~3 us quiet and
        # far more when the process is preempted in it): one tick in CPU_SAMPLE_EVERY
        sample_cpu = due and self.stats.ticks % CPU_SAMPLE_EVERY == 0
        t0 = time.perf_counter()
        cpu0 = time.thread_time() if sample_cpu else 0.0
        if due:
            self._last_tick_t_us = frame.t_us
            try:
                # (finite and within float32: the tick's guarantee, Vehicle's one check)
                self._last_cmd = self.vehicle.tick(frame.t_us, frame.state)
            except Exception as exc:  # noqa: BLE001 - the loop never dies from a tick
                self.stats.handler_errors += 1
                self.tick_errors += 1  # the controller failsafe (failsafe.py) lands
                log.exception("vehicle tick failed")
                self._statustext(d.MAV_SEVERITY_CRITICAL, f"control tick failed: {exc}; "
                                                          f"holding the last good command")
        cmd = self._last_cmd if self._last_cmd is not None else idle_command(
            self.vehicle.model_name)
        self.hil.answer(now_s, frame.t_us, cmd, self.vehicle.armed)
        self._answered_at_s = now_s
        if due:
            self.stats.record(time.perf_counter() - t0,
                              period_us * 1e-6 / (self.opt.speedup or 1.0),
                              time.thread_time() - cpu0 if sample_cpu else None)
            self._after_tick(frame)

    def _reference_pending(self, now_s: float, frame: HilFrame) -> bool:
        """Whether the tick of ``frame`` waits for the streamed reference (the vehicle flies a
        HELI_REFERENCE stream that has no sample for its instant yet): the state is kept and
        ticked from ``serve_once`` once a sample covers it, so the plant, which waits for the
        answer, steps on the same reference as the in-process loop whenever the ground station
        is scheduled. After REFERENCE_WAIT_S of wall time the stream counts as lost."""
        if not self.vehicle.awaits_reference(frame.t_us):
            self._awaiting = None
            return False
        if self._awaiting is None or self._awaiting[0].t_us != frame.t_us:
            self._awaiting = (frame, now_s)
            self.reference_waits += 1
            return True
        waited = now_s - self._awaiting[1]
        if waited < REFERENCE_WAIT_S:
            return True
        self._awaiting = None
        self.vehicle.reference_stream_lost(frame.t_us, waited)
        return False

    def _after_tick(self, frame: HilFrame) -> None:
        """What follows a tick once its answer is on the way: events, loop statistics, the
        telemetry due (the failsafes run once per loop pass, in ``serve_once``)."""
        t_us = frame.t_us
        self._applied = frame.actuators_applied
        self._snapshot_stale = True
        t_s = t_us * 1e-6
        self._drain_vehicle_events()
        for seq in self.vehicle.drain_reached():
            self._broadcast(telemetry.mission_item_reached(seq))
        for event in self.hil.take_events():
            self._statustext(d.MAV_SEVERITY_NOTICE, event)
        if t_us // 1_000_000 != (t_us - self.stats.period_us) // 1_000_000:
            self._send_loop_stats(t_us)  # once per simulated second
        packed: dict[int, list[bytes]] = {}  # a message due on both links is built once
        for link in self.links:
            frames = []
            for mid in link.streams.due(t_s):
                if mid == d.MAVLINK_MSG_ID_HEARTBEAT:
                    continue  # heartbeats run on wall time
                try:
                    if mid not in packed:
                        packed[mid] = [self._pack(msg) for msg in
                                       telemetry.build(mid, self.current_snapshot(), self.ctx)]
                    frames += packed[mid]
                except Exception:  # noqa: BLE001 - one bad message never ends the loop
                    packed[mid] = []
                    self.stats.handler_errors += 1
                    if self.stats.handler_errors <= 3:
                        log.exception("%s link: cannot send message %d", link.name, mid)
            if frames:
                self._send_frames(link, frames)

    def _send_frames(self, link: GcsLink, frames: list[bytes]) -> None:
        """A tick's telemetry frames on ``link``, several to a datagram of at most
        TELEMETRY_DATAGRAM_BYTES (as PX4 fills its UDP buffer): each datagram is one system
        call per target, and the 20 Hz streams fall due on the same ticks."""
        now = self.clock.now_s()
        chunk, size = [], 0
        for frame in frames:
            if chunk and size + len(frame) > TELEMETRY_DATAGRAM_BYTES:
                link.udp.send(b"".join(chunk), now)
                chunk, size = [], 0
            chunk.append(frame)
            size += len(frame)
        link.udp.send(b"".join(chunk), now)

    def current_snapshot(self):
        """The vehicle's snapshot after the latest tick, built only when something reads it
        (most ticks send no telemetry); the plant's applied actuator positions (from the HIL
        state) go into its diagnostics."""
        if self._snapshot_stale:
            snap = self.vehicle.snapshot()
            if self._applied is not None:
                snap.diag[telemetry.ACTUATOR_DIAG_KEY] = self._applied
            self._snapshot = snap  # the heartbeat watchdog reads this attribute
            self._snapshot_stale = False
        return self._snapshot

    def _drain_vehicle_events(self) -> None:
        for severity, text in self.vehicle.drain_events():
            self._statustext(severity, text)

    def _failsafe_inputs(self) -> tuple:
        """The vehicle's own failsafe conditions: a change is evaluated at once; the link
        silences (thresholds of a second or so) are evaluated every FAILSAFE_EVERY_S."""
        v = self.vehicle
        return (v.armed, v.mode, v.offboard_lost, v.fence_breach, v.constraint_breach,
                v.controller_errors + self.tick_errors)

    def _failsafe_tick(self, now_s: float) -> None:
        """Gather the health flags, let ``failsafe.evaluate`` decide, apply and publish."""
        v = self.vehicle
        # a real-time plant is silent between its states by design: only what goes beyond its
        # wall period (the control period over the speed factor) is a silence of the link
        hil_silence = self.hil.silent_for_s(now_s)
        if self.opt.speedup is not None:
            hil_silence = max(0.0, hil_silence - self.stats.period_us * 1e-6 / self.opt.speedup)
        health = fs.Health(
            armed=v.armed, airborne=v.airborne(),
            gcs_silence_s=None if self._gcs_heartbeat_s is None else now_s - self._gcs_heartbeat_s,
            hil_silence_s=None if math.isinf(hil_silence) else hil_silence,
            offboard_lost=v.offboard_lost and v.mode is Mode.HOLD,
            fence_breach=v.fence_breach, constraint_breach=v.constraint_breach,
            controller_errors=v.controller_errors + self.tick_errors)
        decision = fs.evaluate(self.failsafe, health, v.params.view(fs.FailsafeParams), now_s)
        self.failsafe = decision.state
        v.set_failsafe_flags(int(decision.active))
        for severity, text in decision.events:
            self._statustext(severity, text)
        if decision.enter is not None:
            v.failsafe_enter(decision.enter, decision.reason)

    def _send_loop_stats(self, t_us: int) -> None:
        """Loop statistics as NAMED_VALUE_FLOAT (``LoopStats.named_values``), time_boot_ms
        wrapped to its uint32."""
        for name, value in self.stats.named_values(self.vehicle.controller_errors).items():
            self._broadcast(d.MAVLink_named_value_float_message(
                t_us // 1000 % 2 ** 32, name.encode("ascii"), float(value)))

    def _on_gcs_datagram(self, now_s: float, link: GcsLink, data: bytes, addr) -> None:
        msgs, bad = parse(self.gcs_rx_codec, data)
        self.stats.bad_frames += bad
        if msgs and (not self._signing_required() or any(m._signed for m in msgs)):
            link.udp.heard(addr, now_s)  # a peer speaks (signed) MAVLink; see udp.py
        for msg in msgs:
            if self.tlog is not None:
                with self._tx_lock:
                    self.tlog.record(msg.get_msgbuf())
            try:
                self._on_gcs_message(now_s, link, msg)
            except Exception:  # noqa: BLE001 - a packet never ends the loop
                self.stats.handler_errors += 1
                log.exception("%s link: error handling %s", link.name, msg.get_type())

    def _on_gcs_message(self, now_s: float, link: GcsLink, msg) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            link.heard_gcs = True
            if msg.type == d.MAV_TYPE_GCS or msg.autopilot == d.MAV_AUTOPILOT_INVALID:
                self._gcs_heartbeat_s = now_s  # the data-link-loss failsafe's timer
            return
        if (link.params.on_message(now_s, msg) or link.commands.on_message(now_s, msg)
                or link.missions.on_message(now_s, msg)):
            return
        send = lambda m: self._send_gcs(link, m)  # noqa: E731
        if kind == "SET_POSITION_TARGET_LOCAL_NED":
            if msg.target_system in (0, self.sysid):
                self._position_target(msg)
        elif kind == "SET_ATTITUDE_TARGET":
            if msg.target_system in (0, self.sysid):
                result, reason = self.vehicle.offboard_attitude_target(
                    self.vehicle.t_s, msg.type_mask, list(msg.q),
                    [msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate], msg.thrust)
                if result != d.MAV_RESULT_ACCEPTED:
                    self._warn_limited("attitude", reason)
        elif kind == "HELI_REFERENCE":
            if msg.target_system in (0, self.sysid):
                result, reason = self.vehicle.offboard_reference(
                    msg.time_usec, msg.pos_ned, msg.vel_ned, msg.acc_ned, msg.euler,
                    msg.euler_rate, msg.euler_acc, bool(msg.flags & d.HELI_REFERENCE_FLAGS_END))
                if result != d.MAV_RESULT_ACCEPTED:
                    self._warn_limited("reference", reason)
        elif kind == "PING":
            reply = telemetry.ping_reply(msg)
            if reply is not None:
                send(reply)
        elif kind == "TIMESYNC":
            reply = telemetry.timesync_reply(msg, self.vehicle.t_us * 1000)
            if reply is not None:
                send(reply)
        elif kind == "FILE_TRANSFER_PROTOCOL":
            reply = telemetry.ftp_nak(msg, self.sysid)
            if reply is not None:
                send(reply)
        elif kind == "REQUEST_DATA_STREAM":
            link.streams.on_request_data_stream(msg)

    def _position_target(self, msg) -> None:
        problem = frame_problem(msg.coordinate_frame)
        if problem:
            self._warn_limited("setpoint", problem)
            return
        result, reason = self.vehicle.offboard_position_target(
            self.vehicle.t_s, msg.type_mask, [msg.x, msg.y, msg.z], [msg.vx, msg.vy, msg.vz],
            [msg.afx, msg.afy, msg.afz], msg.yaw, msg.yaw_rate)
        if result != d.MAV_RESULT_ACCEPTED:
            self._warn_limited("setpoint", reason)

    # ------------------------------------------------------------------ the loop
    def _heartbeat(self, now_s: float) -> None:
        snap = self.vehicle.snapshot()
        for link in self.links:
            self._send_gcs(link, telemetry.heartbeat(snap, self.ctx))
            if snap.failsafe_flags & fs.Flag.HIL_LOSS:
                # streams run on simulated time, which stops with the plant: status on wall time
                self._send_gcs(link, telemetry.sys_status(snap, self.ctx))
        self._last_heartbeat_s = now_s

    def _heartbeat_says(self) -> tuple:
        """What a HEARTBEAT reports (armed, mode, failsafes): a change is sent at once rather
        than at the next 1 Hz beat, which in lockstep can be many simulated seconds later
        (a ground station would show a takeoff finished before the arming)."""
        v = self.vehicle
        return v.armed, v.mode, v.failsafe_flags

    def _heartbeat_watchdog(self) -> None:
        """Heartbeats while the loop is held up (a controller's first update compiling its
        kernels held one tick for 4-9 s; any slow tick): MAVSDK drops a system after 3 s
        without one, so a slow tick must not look like a lost vehicle. Sends from the last
        published snapshot; the loop's own heartbeats make it idle otherwise."""
        while not self._watchdog_stop.wait(WATCHDOG_POLL_S):
            now = self.clock.now_s()
            if now - self._last_heartbeat_s < WATCHDOG_GAP_S:
                continue
            try:
                data = self._pack(telemetry.heartbeat(self._snapshot, self.ctx))
                for link in self.links:
                    link.udp.send(data, now)
                self._last_heartbeat_s = now
            except Exception:  # noqa: BLE001 - e.g. the peer table changed under us: next time
                log.debug("heartbeat watchdog: send failed", exc_info=True)

    def run(self, should_stop: Callable[[], bool]) -> None:
        """Serve until ``should_stop()``; never raises for anything a peer sends."""
        threading.Thread(target=self._heartbeat_watchdog, name="heartbeat-watchdog",
                         daemon=True).start()
        while not should_stop():
            self.serve_once()

    def serve_once(self, max_wait_s: float = 0.05) -> None:
        """One pass of the loop: wait (at most ``max_wait_s``, never past the next heartbeat)
        for datagrams, handle them (the plant first: its state is answered before anything
        else happens), then the timers: HIL silence, failsafes, protocol retries."""
        t_pass = time.perf_counter()
        now = self.clock.now_s()
        said = self._heartbeat_says()
        if now >= self._next_heartbeat_s or (said != self._heartbeat_said and now
                                             - self._last_heartbeat_s >= HEARTBEAT_MIN_GAP_S):
            self._heartbeat(now)
            self._heartbeat_said = said
            self._next_heartbeat_s = now + HEARTBEAT_PERIOD_S
        timeout = max(0.0, min(self._next_heartbeat_s - now, max_wait_s))
        # in lockstep the plant's next state follows our answer within a fraction of a ms
        spin = LOCKSTEP_SPIN_S if self.opt.speedup is None and self._answered_at_s is not None \
            and now - self._answered_at_s < LOCKSTEP_SPIN_S else 0.0
        t_wait = time.perf_counter()
        readable = wait_readable(self._fds, timeout, spin)
        t_woken = time.perf_counter()
        now = self.clock.now_s()
        hil_fd = self._fds[0]
        if hil_fd in readable:  # the plant first; the ground links then get a bounded share
            try:
                for _ in range(HIL_DATAGRAMS_PER_PASS):
                    got = self.hil_udp.receive(now, 1)
                    if not got:
                        break
                    data, addr = got[0]
                    if addr != self._plant_addr:  # only the plant may feed the control loop
                        self.stats.foreign_hil += 1
                        continue
                    if self._on_hil_datagram(now, data):
                        break  # answered: the plant's next state follows our answer, so the
                        # read that would find the queue empty (a system call) is not made
            except Exception:  # noqa: BLE001 - the last safety net: log, count, go on
                self.stats.handler_errors += 1
                log.exception("error in the HIL link's handling")
        budget_end = time.perf_counter() + GCS_BUDGET_S
        for link in self.links:
            if link.udp.fileno() not in readable:
                continue
            try:
                for _ in range(GCS_DATAGRAMS_PER_PASS):
                    got = link.udp.receive(now, 1)
                    if not got:
                        break
                    self._on_gcs_datagram(now, link, *got[0])
                    if time.perf_counter() > budget_end:
                        break  # the rest waits in the kernel buffer
            except Exception:  # noqa: BLE001
                self.stats.handler_errors += 1
                log.exception("error in the %s link's handling", link.name)
        if self._awaiting is not None:  # a tick waiting for the streamed reference
            try:
                self._on_state(now, self._awaiting[0])
            except Exception:  # noqa: BLE001
                self.stats.handler_errors += 1
                log.exception("error in a tick that waited for the reference stream")
        if not self.opt.wait_gcs or self.links[1].heard_gcs:
            self.hil.on_tick(now)  # (the kick-off, and resends after silence)
        try:
            inputs = self._failsafe_inputs()
            if now >= self._next_failsafe_s or inputs != self._failsafe_seen:
                self._failsafe_seen = inputs
                self._next_failsafe_s = now + FAILSAFE_EVERY_S
                self._failsafe_tick(now)
            self._drain_vehicle_events()
        except Exception:  # noqa: BLE001
            self.stats.handler_errors += 1
            log.exception("failsafe evaluation failed")
        for link in self.links:
            try:
                link.params.on_tick(now)
                link.missions.on_tick(now)
            except Exception:  # noqa: BLE001
                self.stats.handler_errors += 1
                log.exception("%s link: error in a protocol tick", link.name)
        self.stats.work_s_sum += t_wait - t_pass + time.perf_counter() - t_woken

    def close(self) -> None:
        self._watchdog_stop.set()
        if self.tlog is not None:
            with self._tx_lock:
                self.tlog.close()
        self.hil_udp.close()
        for link in self.links:
            link.udp.close()

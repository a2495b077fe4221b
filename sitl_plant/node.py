"""The plant process's node: the only code on the plant side that owns a socket, a wall clock
and the loop. Everything it wires is sans-I/O: the ``Plant``, the ``GroundContact``, the
``HilServer`` (codec and answer checks) and the pacers.

The HIL link is one UDP socket on ``127.0.0.1:4560+N``; the plant serves an autopilot (a
sender of MAVLink as component MAV_COMP_ID_AUTOPILOT1) at the address it last spoke from (an
autopilot that restarts on a new port is followed; any other component's datagrams, a ground
tool's say, are dropped and counted). Before the autopilot speaks, the plant holds its initial state and sends nothing.

The physics never depends on the wall clock: in every mode but ``free_running`` the plant steps
state k+1 only with the autopilot's answer to state k (a HIL_ACTUATOR_CONTROLS whose
``time_usec`` names state k), zero-order held over one control period, as PX4's lockstep and
ArduPilot's SITL do. The modes differ only in when a step is released:

* **Lockstep** (``speedup`` None): at once, as fast as the answers come. After
  ``resend_after_s`` of wall time without the answer the same state datagram is sent again,
  unchanged (a lost datagram, or a restarted autopilot rejoining); after ``stall_after_s`` a
  stall is reported on stderr, naming the missing message, the side and the state, repeated
  every ``report_every_s`` while it lasts.
* **Real time** (``speedup`` X): lockstep with a pacer. The answer is awaited exactly as in
  lockstep (with the same resends and stall reports); the next state is then sent at its
  absolute deadline on the wall-clock schedule of X (``DeadlinePacer``). A machine that cannot
  keep up (a slow answer, a busy core) slips: the step waits, a lag up to the pacer's
  ``max_lag_s`` is caught up, a longer one is given up; the achieved real-time factor and the
  lag are reported on stderr at most every ``report_every_s`` while it falls short, and in the
  summary. The same scenario, seed and ground commands at the same ticks give the same states,
  bit for bit, in lockstep and at any speed factor.
* **Free running** (``free_running``, real time only, off by default): hardware-like timing
  for studying control delay. Each step is taken at its deadline with the newest command
  accepted by then; a step whose command does not answer the state before it is counted and
  reported as a control delay.

Answers are checked by timestamp (``HilServer``): duplicates, late, unknown and non-finite ones
are counted and ignored (a non-finite one still lets a step go, on the held command, counted
as bad). ``state_log`` writes every state (``state_log.py``). Every count appears in the
summary printed on exit (SIGINT, SIGTERM).

One file (about 570 lines): the plant process's loop, its receiving and its reporting share the
node's state; the policies it wires (pacing, HIL answers, ground, state log) live in their own
modules.
"""

from __future__ import annotations

import errno
import math
import signal
import socket
import sys
from dataclasses import dataclass
from typing import TextIO

import numpy as np

from autopilot.clock import Clock, MonotonicClock, tighten_timer_slack
from autopilot.mavlink import framing
from autopilot.mavlink.codec import dialect, make_codec
from autopilot.mavlink.ports import Ports
from autopilot.protocol.hil import PLANT_COMPID
from autopilot.snapshot import GeoOrigin
from autopilot.udp import wait_readable

from .ground import GroundContact, GroundEvent
from .hil_server import HilServer, Verdict, statustext_message
from .pacing import DeadlinePacer, LockstepAction, LockstepPacer
from .scenario import Scenario, load_scenario
from .state_log import StateLog

DEFAULT_HOME = GeoOrigin(47.397742, 8.545594, 488.0)
LOCKSTEP_SPIN_S = 0.002  # lockstep: poll this long for an answer before sleeping (udp.py)
AUTOPILOT_COMPID = dialect.MAV_COMP_ID_AUTOPILOT1  # the only component the plant serves
SLIP_REPORT_FRACTION = 0.95  # real time: a window below this share of the speed is reported
HARD_TOUCHDOWN_MPS = 2.0  # a touchdown faster than this is reported as a warning
Address = tuple[str, int]


class NodeError(RuntimeError):
    """The plant process cannot start: inconsistent options."""


class LinkError(NodeError):
    """The HIL socket cannot be opened (port in use); the message names the port."""


@dataclass(frozen=True)
class NodeOptions:
    """What the plant process runs; see ``python -m sitl_plant --help``."""

    scenario: str = "sitl_six_dof"
    seed: int | None = None
    home: GeoOrigin = DEFAULT_HOME
    instance: int = 0
    speedup: float | None = None  # None: lockstep
    free_running: bool = False  # real time only: step on the deadline, answered or not
    control_rate_hz: float = 250.0
    host: str = "127.0.0.1"
    resend_after_s: float = 0.1  # a lost datagram stalls a step this long (wall time)
    stall_after_s: float = 2.0
    report_every_s: float = 5.0  # stall and slip reports at most this often (wall time)
    state_log: str | None = None  # path of the state log (state_log.py), or None

    @property
    def lockstep(self) -> bool:
        return self.speedup is None


def control_period_us(rate_hz: float, plant_dt_us: int) -> int:
    """The control period of ``rate_hz`` [us]: whole microseconds, a multiple of the plant
    step; raises NodeError otherwise."""
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise NodeError(f"control rate must be a positive number of Hz, got {rate_hz!r}")
    period = 1e6 / rate_hz
    if abs(period - round(period)) > 1e-6 or round(period) % plant_dt_us:
        raise NodeError(f"a control rate of {rate_hz:g} Hz ({period:g} us) is not a whole "
                        f"multiple of the scenario's plant step ({plant_dt_us} us)")
    return int(round(period))


class PlantNode:
    """The plant process: build with options, ``run()`` until ``stop()`` or a signal."""

    def __init__(self, opts: NodeOptions, scenario: Scenario | None = None,
                 clock: Clock | None = None, out: TextIO = sys.stdout, err: TextIO = sys.stderr):
        self.opts = opts
        self.clock = clock or MonotonicClock()
        self.out, self.err = out, err
        self.sc = scenario or load_scenario(opts.scenario, seed=opts.seed)
        self.period_us = control_period_us(opts.control_rate_hz, self.sc.plant_dt_us)
        if opts.free_running and opts.lockstep:
            raise NodeError("free running is a real-time mode: give a speed factor with it")
        self.ports = Ports(opts.instance, opts.host)
        self.sock = self._bind()  # first: a port in use is an error before any work
        try:
            self._build()
        except BaseException:
            self.sock.close()
            raise

    def _build(self) -> None:
        model, opts = self.sc.model, self.opts
        self.plant = self.sc.make_plant()
        self.ground = GroundContact.for_start(model, self.plant.kernel_params, self.sc.x0)
        in_flight = self.sc.starts_in_flight  # the in-process loop's start, exactly
        if not in_flight:
            # on the ground the rotor starts at rest: no thrust until the autopilot spools up
            lim = self.plant.limits
            self.plant.reset(self.sc.x0, np.clip(np.zeros(model.n_input), lim.lo, lim.hi))
        self.plant.x = self.ground.start(self.plant.x, self.plant.u_applied, in_flight)
        self._warm_up()
        self.u_hold = self.plant.u_applied.copy()
        self.tx = make_codec(self.ports.sysid, PLANT_COMPID)
        self.rx = make_codec(self.ports.sysid, PLANT_COMPID)
        self.server = HilServer(self.tx, model.n_input, opts.home, self.period_us,
                                lockstep=not opts.free_running)
        self.steps = 0
        self.resent = 0
        self.bad_frames = 0
        self.foreign = 0  # datagrams with valid MAVLink from anyone but our autopilot: dropped
        self.held_steps = 0  # free running: steps taken without the answer to the state before
        self.stalls = 0  # free running; the waiting modes count in their LockstepPacer
        self._stalled_since: float | None = None  # free running: wall time a stall began
        self._stall_reported_s = -math.inf
        self.peer: Address | None = None
        self._answered = False  # the answer to the latest state sent has been accepted
        self._pacer = LockstepPacer(self.clock, opts.resend_after_s, opts.stall_after_s,
                                    opts.report_every_s)
        self._last_answer_s: float | None = None
        self._t0_wall = self.clock.now_s()
        # real time, per step (the first 2**20, 70 min at 250 Hz): its release by the pacer and
        # its lateness (the state's send - its deadline) [s]; preallocated (pages are touched
        # only as they fill), so the loop allocates nothing to record
        self._release_s = np.empty(1 << 20)
        self._lateness_s = np.empty(1 << 20)
        self._rt_recorded = 0
        self._rt_pacer: DeadlinePacer | None = None
        self._rt_start: tuple[float, int] | None = None  # (wall s, sim us) the schedule began
        self._rt_window: tuple[float, int] | None = None  # the same, at the last slip check
        self._rt_short_windows = 0  # slip checks that found the speed not kept
        self._stop = False
        self.log: StateLog | None = None
        if opts.state_log:
            try:
                self.log = StateLog(opts.state_log, model.name, self.sc.name, self.period_us,
                                    model.state_names, model.input_names)
            except OSError as exc:
                raise NodeError(f"state log {opts.state_log}: cannot write ({exc.strerror})"
                                ) from None
            self.log.write(self.plant.t_us, self.plant.x, self.plant.u_applied)
        self._acc_ned = np.zeros(3)
        self._vel_prev: np.ndarray | None = None
        self._frame = self._encode_state()
        self._texts: list[tuple[str, int]] = []
        self._warned_mode = False

    # ---- set-up
    def _warm_up(self) -> None:
        """Compile the stepping kernels (numba, about 2 s: the stepper, the disturbance's, the
        ground's contact check) now rather than on the first answer, then put the plant back
        exactly as it was."""
        p = self.plant
        x, u, t = p.x.copy(), p.u_applied.copy(), p.t_us
        self.ground.can_lift(x, u)  # (pure: changes nothing)
        p.step(u, self.period_us)
        p.x, p.u_applied, p.t_us, p.last_disturbance = x, u, t, None

    def _bind(self) -> socket.socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        addr = (self.opts.host, self.ports.hil)
        try:
            sock.bind(addr)
        except OSError as exc:
            sock.close()
            if exc.errno == errno.EADDRINUSE:
                raise LinkError(
                    f"HIL link: UDP port {addr[1]} on {addr[0]} is already in use: another "
                    f"plant with -I {self.opts.instance} is probably running (or another program "
                    f"holds that port); stop it or choose another instance") from None
            raise LinkError(f"HIL link: cannot bind UDP {addr[0]}:{addr[1]}: {exc}") from None
        sock.setblocking(False)
        return sock

    def banner(self) -> str:
        h, sc = self.opts.home, self.sc
        pacing = ("lockstep" if self.opts.lockstep else f"real time x{self.opts.speedup:g}")
        return (f"sitl_plant: scenario {sc.name} (model {sc.model.name}), seed {sc.seed}, "
                f"home {h.lat_deg:.7f} {h.lon_deg:.7f} {h.alt_amsl_m:.2f} m, {pacing}, control "
                f"{1e6 / self.period_us:g} Hz ({self.period_us} us), plant step "
                f"{sc.plant_dt_us} us, ground at down {self.ground.ground_d_m:g} m\n"
                f"  HIL link udp {self.opts.host}:{self.ports.hil} (instance "
                f"{self.opts.instance}, system id {self.ports.sysid}): waiting for the autopilot")

    # ---- the loop
    def stop(self, *_args) -> None:
        self._stop = True

    def run(self) -> int:
        """Serve until stopped; returns the exit code (0, or 1 when the plant diverged)."""
        self._t0_wall = self.clock.now_s()
        self._print(self.out, self.banner())
        try:
            self._run()
            code = 0
        except _Diverged as exc:
            self._print(self.err, f"plant: error: {exc}; stopping")
            code = 1
        finally:
            self.sock.close()
            if self.log is not None:
                self.log.close()
        self._print(self.out, self.summary())
        return code

    def _run(self) -> None:
        """One loop for every mode (see the module docstring): wait for the answer to the
        latest state, step with it, release the new state (at once in lockstep, on its
        deadline in real time)."""
        opts, ls = self.opts, self._pacer
        rt = None if opts.lockstep else DeadlinePacer(self.clock, opts.speedup)
        if rt is not None:
            tighten_timer_slack()  # sleep to the deadline rather than spin (pacing.py)
        self._rt_pacer = rt
        period_s = self.period_us * 1e-6
        fds = [self.sock.fileno()]
        # lockstep: the answer to a state just sent comes within a fraction of a millisecond;
        # real time leaves the core to others while it waits
        spin_s = LOCKSTEP_SPIN_S if opts.lockstep else 0.0
        waiting_since = self.clock.now_s()
        while not self._stop:
            if self.peer is None:
                if wait_readable(fds, 0.2):
                    self._drain()
                if self.peer is None:
                    if self.clock.now_s() - waiting_since >= opts.report_every_s:
                        waiting_since = self.clock.now_s()
                        self._report_waiting()
                elif rt is not None:  # the schedule starts with the first state sent
                    rt.restart()
                    self._rt_start = self._rt_window = (rt.due_s, self.plant.t_us)
                continue
            if not self._answered:
                if opts.free_running:
                    if self.clock.now_s() < rt.next_due_s(period_s):
                        self._wait_for_answer(fds, rt.next_due_s(period_s) - self.clock.now_s(),
                                              0.0)
                        continue
                    self.held_steps += 1  # a control delay: stepping on the held command
                else:
                    self._wait_for_answer(fds, ls.timeout_s(), spin_s)
                    continue
            self._answered = False
            self._step(self.u_hold)
            if rt is not None:
                rt.pace(period_s)
                self._record_release(rt)
            self._send(self._frame)
            self._flush_texts()
            ls.sent()
            if rt is not None:
                self._check_slip(rt)

    # ---- receiving
    def _wait_for_answer(self, fds: list[int], timeout_s: float, spin_s: float) -> None:
        """Wait up to ``timeout_s`` for datagrams and handle them; a silent autopilot gets the
        awaited state again after ``resend_after_s`` and a stall report after
        ``stall_after_s`` (free running: its silence is reported, the steps go on)."""
        ls = self._pacer
        spin = spin_s if ls.silence_s() < spin_s else 0.0
        if wait_readable(fds, min(timeout_s, 0.2), spin):
            self._drain()
        if self._answered or self._stop:
            return
        if self.opts.free_running:
            self._check_silence()
            return
        action = ls.poll()
        if action is not LockstepAction.WAIT:
            self._resend()
        if action is LockstepAction.RESEND_AND_REPORT:
            self._print(self.err, self._stall_text(ls.silence_s()))

    def _check_silence(self) -> None:
        """Free running: a stall is a silence of ``stall_after_s`` since the last answer."""
        now = self.clock.now_s()
        silence = now - (self._last_answer_s if self._last_answer_s is not None
                         else self._t0_wall)
        if silence < self.opts.stall_after_s:
            self._stalled_since = None
            return
        if self._stalled_since is None:
            self._stalled_since = now
            self._stall_reported_s = -math.inf
            self.stalls += 1
        if now - self._stall_reported_s >= self.opts.report_every_s:
            self._stall_reported_s = now
            self._print(self.err, self._stall_text(silence))

    def _drain(self) -> None:
        for _ in range(512):  # bounded, so a flood cannot starve the loop
            try:
                data, addr = self.sock.recvfrom(4096)
            except (BlockingIOError, InterruptedError):
                return
            except ConnectionRefusedError:  # an ICMP error from an earlier send
                continue
            self._on_datagram(data, addr)
            if self._answered:
                return  # the autopilot's next answer follows our next state: the read that
                # would find the queue empty (a system call per step) is not made

    def _on_datagram(self, data: bytes, addr: Address) -> None:
        msgs, bad = framing.parse(self.rx, data, framing.ACTUATOR_CONTROLS)
        self.bad_frames += bad
        ours = [m for m in msgs if m.get_srcComponent() == AUTOPILOT_COMPID]
        if len(ours) < len(msgs):
            self.foreign += 1  # another program's MAVLink: never our peer, never our input
        if not ours:
            return
        new_peer = addr != self.peer
        if new_peer:
            was, self.peer = self.peer, addr
            self._print(self.err, f"plant: autopilot at {addr[0]}:{addr[1]}"
                        + (f" (was {was[0]}:{was[1]})" if was else "")
                        + f"; t = {self.plant.t_us * 1e-6:.3f} s")
        answered = False
        for msg in ours:
            if msg.get_type() == "HIL_ACTUATOR_CONTROLS":
                answered |= self._on_answer(msg)
        if new_peer and not answered:  # a newcomer gets the current state right away
            self._resend(count=False)
            self._pacer.sent()

    def _on_answer(self, msg) -> bool:
        """Handle one actuator answer; True when it is the answer to the latest state."""
        verdict, ans = self.server.on_actuator_controls(msg)
        if not ans.lockstep and not self.opts.free_running and not self._warned_mode:
            self._warned_mode = True
            self._print(self.err, "plant: warning: the autopilot's HIL_ACTUATOR_CONTROLS do "
                        "not set the lockstep flag; the plant waits for each answer anyway")
        if verdict is Verdict.BAD:
            c = self.server.counters.bad
            if c <= 3 or c % 1000 == 0:
                self._print(self.err, f"plant: HIL_ACTUATOR_CONTROLS for time_usec "
                            f"{ans.answers_t_us} has non-finite controls "
                            f"{list(msg.controls[:self.sc.model.n_input])}: holding the last "
                            f"command ({c} so far)")
        elif verdict is Verdict.ACCEPTED:
            self.u_hold = ans.u
        else:
            return False
        self._last_answer_s = self.clock.now_s()
        if ans.answers_t_us == self.server.latest_sent_t_us:
            self._answered = True
        return self._answered

    # ---- stepping and sending
    def _step(self, u: np.ndarray) -> None:
        self.plant.step(u, self.period_us)
        x, event = self.ground.apply(self.plant.t_us, self.plant.x, self.plant.u_applied)
        self.plant.x = x
        if not np.isfinite(x).all():
            raise _Diverged(f"the plant state is not finite at t = {self.plant.t_s:.3f} s "
                            f"(inputs {self.plant.u_applied.tolist()})")
        self.steps += 1
        if self.log is not None:
            self.log.write(self.plant.t_us, x, self.plant.u_applied)
        if event is not None:
            self._on_ground_event(event)
        self._frame = self._encode_state()

    def _encode_state(self) -> bytes:
        """The state datagram of now; the acceleration is the velocity change over the last
        period (zero at the start)."""
        vs = self.plant.vehicle_state()
        if self._vel_prev is not None:
            self._acc_ned = (vs.vel_ned_mps - self._vel_prev) * (1e6 / self.period_us)
        self._vel_prev = vs.vel_ned_mps
        return self.server.state_datagram(self.plant.t_us, vs, self.plant.u_applied,
                                          self._acc_ned)

    def _on_ground_event(self, ev: GroundEvent) -> None:
        hard = ev.kind == "touchdown" and ev.down_speed_mps > HARD_TOUCHDOWN_MPS
        sev = dialect.MAV_SEVERITY_WARNING if hard else dialect.MAV_SEVERITY_INFO
        self._texts.append((("hard " if hard else "") + ev.text, sev))
        self._print(self.err, f"plant: t = {ev.t_us * 1e-6:.3f} s: {('hard ' if hard else '')}"
                    f"{ev.text}")

    def _flush_texts(self) -> None:
        if self._texts:
            self._send(b"".join(framing.pack_next(statustext_message(self.tx, text, sev),
                                                  self.tx) for text, sev in self._texts))
            self._texts = []

    def _resend(self, count: bool = True) -> None:
        """The last state again, unchanged (with the home position first)."""
        if count:
            self.resent += 1
        self._send(self.server.origin_datagram())
        self._send(self._frame)

    def _send(self, data: bytes) -> None:
        if self.peer is None:
            return
        try:
            self.sock.sendto(data, self.peer)
        except OSError:  # a full buffer or a vanished peer never stops the loop
            pass

    # ---- real-time pacing
    def _record_release(self, rt: DeadlinePacer) -> None:
        """The state just released: its wall time and lateness (release - its deadline)."""
        n = self._rt_recorded
        if n < len(self._release_s):
            now = self.clock.now_s()
            self._release_s[n], self._lateness_s[n] = now, now - rt.due_s
            self._rt_recorded = n + 1

    def _check_slip(self, rt: DeadlinePacer) -> None:
        """Every ``report_every_s`` of wall time: if simulated time ran slower than the speed
        factor over that window (by more than SLIP_REPORT_FRACTION), say so on stderr."""
        now = self.clock.now_s()
        wall0, sim0_us = self._rt_window
        if now - wall0 < self.opts.report_every_s:
            return
        self._rt_window = (now, self.plant.t_us)
        achieved = (self.plant.t_us - sim0_us) * 1e-6 / (now - wall0)
        if achieved >= SLIP_REPORT_FRACTION * self.opts.speedup:
            return
        self._rt_short_windows += 1
        self._print(self.err, f"plant: real time x{self.opts.speedup:g} not kept: "
                    f"x{achieved:.2f} over the last {now - wall0:.1f} s of wall time, "
                    f"{self._lag_s(now):.3f} s behind the schedule in all (t = "
                    f"{self.plant.t_s:.3f} s); the simulation slows, each step still waits "
                    f"for its answer")

    def _lag_s(self, now_s: float) -> float:
        """Wall time the simulation is behind the schedule it started on (>= 0) [s]."""
        wall0, sim0_us = self._rt_start
        return max(0.0, (now_s - wall0) - (self.plant.t_us - sim0_us) * 1e-6
                   / self.opts.speedup)

    # ---- reporting
    def _stall_text(self, silence_s: float) -> str:
        t = self.server.latest_sent_t_us
        if self.opts.free_running:
            what = (f"for {silence_s:.1f} s wall; free running: stepping on with the last "
                    f"command held (t = {t * 1e-6:.3f} s)")
        else:
            what = (f"answering the state time_usec {t} (t = {t * 1e-6:.3f} s) for "
                    f"{silence_s:.1f} s; simulated time waits; resending that state every "
                    f"{self.opts.resend_after_s:g} s")
        return (f"plant: stall: no HIL_ACTUATOR_CONTROLS from the autopilot at "
                f"{self.peer[0]}:{self.peer[1]} {what}")

    def _report_waiting(self) -> None:
        self._print(self.err, f"plant: waiting for the autopilot: nothing received on udp "
                    f"{self.opts.host}:{self.ports.hil} yet (expecting HEARTBEAT or "
                    f"HIL_ACTUATOR_CONTROLS from an autopilot, component {AUTOPILOT_COMPID}); "
                    f"holding the initial state")

    @property
    def stall_count(self) -> int:
        return self.stalls if self.opts.free_running else self._pacer.stalls

    def summary(self) -> str:
        c = self.server.counters
        wall = self.clock.now_s() - self._t0_wall
        sim = self.plant.t_s
        return (f"plant summary: {self.steps} steps, sim {sim:.3f} s in {wall:.2f} s wall "
                f"({sim / max(wall, 1e-9):.1f}x); answers accepted {c.accepted}, lost {c.lost}, "
                f"duplicated {c.duplicated}, late {c.late}, unknown {c.unknown}, bad {c.bad}; "
                f"states resent {self.resent}, stalls {self.stall_count}, bad frames "
                f"{self.bad_frames}, foreign datagrams {self.foreign}"
                + self.realtime_text() + self._jitter_text())

    def realtime_text(self) -> str:
        """Real time: the speed achieved since the first state, whether it kept up (behind
        the schedule by no more than the pacer catches up), and, free running, the steps
        taken with a held command."""
        rt = self._rt_pacer
        if rt is None or self._rt_start is None:
            return ""
        now = self.clock.now_s()
        wall_s = now - self._rt_start[0]
        sim_s = (self.plant.t_us - self._rt_start[1]) * 1e-6
        lag_s = self._lag_s(now)
        speed = self.opts.speedup
        kept = lag_s <= rt.max_lag_s + self.period_us * 1e-6 / speed
        text = (f"; real time x{speed:g}: achieved x{sim_s / max(wall_s, 1e-9):.3f} (sim "
                f"{sim_s:.3f} s in {wall_s:.2f} s wall since the first state), "
                + ("kept up" if kept else
                   f"could not keep up: {lag_s:.3f} s behind the schedule (slipped "
                   f"{rt.slipped_s:.3f} s in {rt.overruns} overruns, "
                   f"{self._rt_short_windows} slow reports)"))
        if self.opts.free_running:
            text += (f"; free running: control delay on {self.held_steps} of {self.steps} steps "
                     f"(stepped with a held command: the answer to the state before was late)")
        return text

    def _jitter_text(self) -> str:
        """Real-time pacing, over the recorded steps. The figure a real-time user cares about
        is each step's lateness: the wall time at which its state is released minus its
        deadline on the pacer's absolute schedule, p50/p99/max (a wait for a late answer, a
        slow step, a late wake-up and the catch-up after any of them all show); overruns are
        steps later than the pacer's ``max_lag_s``, whose lag was slipped rather than caught up
        (the total is given). The period jitter, |wall time between two releases - target
        period|, is the older figure, kept for comparison: it counts a late step twice (its
        long period and the short catch-up one after it) and misses a lag that builds up
        slowly."""
        n = self._rt_recorded
        if n < 2 or self._rt_pacer is None:
            return ""
        target_s = self.period_us * 1e-6 / self.opts.speedup
        late_ms = 1e3 * np.maximum(self._lateness_s[:n], 0.0)
        dev_ms = 1e3 * np.abs(np.diff(self._release_s[:n]) - target_s)
        p = self._rt_pacer
        return (f"; step lateness p50 {np.percentile(late_ms, 50):.3f} ms, p99 "
                f"{np.percentile(late_ms, 99):.3f} ms, max {late_ms.max():.3f} ms over {n} "
                f"steps; period jitter p50 {np.percentile(dev_ms, 50):.3f} ms, p99 "
                f"{np.percentile(dev_ms, 99):.3f} ms, max {dev_ms.max():.3f} ms over "
                f"{len(dev_ms)} steps, pacer overruns {p.overruns} (slipped "
                f"{1e3 * p.slipped_s:.1f} ms)")

    @staticmethod
    def _print(stream: TextIO, text: str) -> None:
        print(text, file=stream, flush=True)


class _Diverged(RuntimeError):
    pass


def serve(node: PlantNode) -> int:
    """Run the node with SIGINT/SIGTERM stopping it cleanly; the exit code."""
    signal.signal(signal.SIGINT, node.stop)
    signal.signal(signal.SIGTERM, node.stop)
    return node.run()

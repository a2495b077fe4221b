"""The plant process's node: the only code on the plant side that owns a socket, a wall clock
and the loop. Everything it wires is sans-I/O: the ``Plant``, the ``GroundContact``, the
``HilServer`` (codec and answer checks) and the pacers.

The HIL link is one UDP socket on ``127.0.0.1:4560+N``; the plant serves whoever sent to it
last (an autopilot that restarts on a new port is followed). Before any autopilot speaks, the
plant holds its initial state and sends nothing.

* **Lockstep** (default): send the state of ``t``, wait for the HIL_ACTUATOR_CONTROLS whose
  ``time_usec`` is ``t``, step one control period with it held (zero-order hold), send the next
  state. After ``resend_after_s`` of wall time without that answer the same state datagram is
  sent again, unchanged, so a restarted autopilot can rejoin; after ``stall_after_s`` a stall is
  reported on stderr, naming the missing message, the side and the state, repeated every
  ``report_every_s`` while it lasts. Deterministic: the same scenario, seed and commands give
  bit-identical states.
* **Real time** (``speedup``): steps are released on absolute deadlines (``DeadlinePacer``) at
  ``speedup`` times wall time with the latest accepted command held; after each state the
  plant waits for its answer in the slack before the next deadline, and up to
  ``answer_wait_s`` past it while the autopilot keeps up (so the command applied does not
  depend on the speed factor); a silent autopilot is reported the same way. Each step's
  lateness (its start minus its deadline) is the real-time jitter reported at exit.

Answers are checked by timestamp (``HilServer``): duplicates, late, unknown and non-finite ones
are counted and ignored (a non-finite one still lets lockstep advance, on the held command).
Every count appears in the summary printed on exit (SIGINT, SIGTERM).
"""

from __future__ import annotations

import errno
import math
import select
import signal
import socket
import sys
from dataclasses import dataclass
from typing import TextIO

import numpy as np

from autopilot.clock import Clock, MonotonicClock
from autopilot.mavlink.codec import dialect, make_codec, parse
from autopilot.mavlink.ports import Ports
from autopilot.protocol.hil import PLANT_COMPID
from autopilot.snapshot import GeoOrigin
from autopilot.udp import wait_readable

from .ground import GroundContact, GroundEvent
from .hil_server import HilServer, Verdict
from .pacing import DeadlinePacer, LockstepAction, LockstepPacer
from .scenario import Scenario, load_scenario

DEFAULT_HOME = GeoOrigin(47.397742, 8.545594, 488.0)
LOCKSTEP_SPIN_S = 0.002  # lockstep: poll this long for an answer before sleeping (udp.py)
SILENT_AFTER_S = 0.25  # real time: an autopilot silent this long is not waited for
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
    control_rate_hz: float = 250.0
    host: str = "127.0.0.1"
    resend_after_s: float = 0.1  # a lost datagram stalls lockstep this long (wall time)
    stall_after_s: float = 2.0
    report_every_s: float = 5.0
    answer_wait_s: float = 0.02  # real time: the longest wait for the answer to a state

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
        if self.sc.x0[model.state_names.index("pos_d_m")] >= self.ground.ground_d_m:
            # on the ground the rotor starts at rest: no thrust until the autopilot spools up
            lim = self.plant.limits
            self.plant.reset(self.sc.x0, np.clip(np.zeros(model.n_input), lim.lo, lim.hi))
        self.plant.x = self.ground.start(self.plant.x, self.plant.u_applied)
        self._warm_up()
        self.u_hold = self.plant.u_applied.copy()
        self.tx = make_codec(self.ports.sysid, PLANT_COMPID)
        self.rx = make_codec(self.ports.sysid, PLANT_COMPID)
        self.server = HilServer(self.tx, model.n_input, opts.home, self.period_us,
                                lockstep=opts.lockstep)
        self.steps = 0
        self.resent = 0
        self.bad_frames = 0
        self.stalls = 0  # real-time mode; lockstep counts in its pacer
        self.peer: Address | None = None
        self._pacer: LockstepPacer | None = None
        self._last_answer_s: float | None = None
        self._t0_wall = self.clock.now_s()
        # real time, per step (the first 2**20, 70 min at 250 Hz): its release by the pacer and
        # its lateness (start of the step - its deadline) [s]; preallocated (pages are touched
        # only as they fill), so the loop allocates nothing to record
        self._release_s = np.empty(1 << 20)
        self._lateness_s = np.empty(1 << 20)
        self._rt_recorded = 0
        self._rt_pacer: DeadlinePacer | None = None
        self._rx_socks = [self.sock]
        self._stop = False
        self._acc_ned = np.zeros(3)
        self._vel_prev: np.ndarray | None = None
        self._frame = self._encode_state()
        self._texts: list[tuple[str, int]] = []
        self._warned_mode = False

    # ---- set-up
    def _warm_up(self) -> None:
        """Compile the stepping kernel now (numba, about 2 s) rather than on the first answer,
        then put the plant back exactly as it was."""
        p = self.plant
        x, u, t = p.x.copy(), p.u_applied.copy(), p.t_us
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
            if self.opts.lockstep:
                self._run_lockstep()
            else:
                self._run_realtime()
            code = 0
        except _Diverged as exc:
            self._print(self.err, f"plant: error: {exc}; stopping")
            code = 1
        finally:
            self.sock.close()
        self._print(self.out, self.summary())
        return code

    def _run_lockstep(self) -> None:
        pacer = LockstepPacer(self.clock, self.opts.resend_after_s, self.opts.stall_after_s,
                              self.opts.report_every_s)
        self._pacer = pacer
        waiting_since = self.clock.now_s()
        while not self._stop:
            timeout = pacer.timeout_s() if self.peer else self.opts.report_every_s
            # the answer to a state just sent comes within a fraction of a millisecond
            spin = LOCKSTEP_SPIN_S if self.peer and pacer.silence_s() < LOCKSTEP_SPIN_S else 0.0
            if wait_readable([self.sock.fileno()], min(timeout, 0.2), spin):
                self._drain()
            if self.peer is None:
                if self.clock.now_s() - waiting_since >= self.opts.report_every_s:
                    waiting_since = self.clock.now_s()
                    self._report_waiting()
                continue
            action = pacer.poll()
            if action is not LockstepAction.WAIT:
                self._resend()
            if action is LockstepAction.RESEND_AND_REPORT:
                self._print(self.err, self._stall_text(pacer.silence_s()))

    def _run_realtime(self) -> None:
        pacer = DeadlinePacer(self.clock, self.opts.speedup)
        self._rt_pacer = pacer
        period_s = self.period_us * 1e-6
        waiting_since = self.clock.now_s()
        stalled = False
        reported_s = -math.inf
        release, lateness = self._release_s, self._lateness_s
        while not self._stop:
            if self.peer is None:
                if select.select(self._rx_socks, [], [], 0.2)[0]:
                    self._drain()
                if self.peer is None:
                    if self.clock.now_s() - waiting_since >= self.opts.report_every_s:
                        waiting_since = self.clock.now_s()
                        self._report_waiting()
                    continue
                self._last_answer_s = self.clock.now_s()
                pacer.restart()
            now = self.clock.now_s()  # the step starts (released by the pacer)
            n = self._rt_recorded
            if n < len(release):
                release[n], lateness[n] = now, now - pacer.due_s
                self._rt_recorded = n + 1
            self._step(self.u_hold)
            self._send(self._frame)
            self._flush_texts()
            self._await_answer(pacer.next_due_s(period_s))
            now = self.clock.now_s()
            silence = now - self._last_answer_s
            if silence >= self.opts.stall_after_s:
                if not stalled:
                    stalled = True
                    self.stalls += 1
                if now - reported_s >= self.opts.report_every_s:
                    reported_s = now
                    self._print(self.err, self._stall_text(silence))
            else:
                stalled = False
            pacer.pace(period_s)

    # ---- receiving
    def _await_answer(self, next_due_s: float) -> None:
        """Real time, after a state went out: wait for its answer, so that the next step (due
        at ``next_due_s``) applies it. The wait fills the slack before that deadline, and may
        run ``answer_wait_s`` past it (that step is then late) while the autopilot answers at
        all: one silent for ``SILENT_AFTER_S`` (stopped, or stalled) is not waited for, and
        the plant steps on time with the command held, as a real plant would. Why wait past
        the deadline: without it a step whose answer is a little late (above speed 1 the wall
        period is close to the round trip; on a loaded machine any answer may be) would hold
        the previous command, a control delay that grows with the speed factor and the load
        (without it the same script flown at x1 and x3 differed by 0.08 rad in attitude, and
        x3 flights on a loaded machine lost control, two SITLs at once among them; with it
        they agree to 1e-4)."""
        s = self.server
        silent = (self._last_answer_s is not None
                  and self.clock.now_s() - self._last_answer_s > SILENT_AFTER_S)
        until_s = next_due_s + (0.0 if silent else self.opts.answer_wait_s)
        self._drain()
        while s.latest_sent_t_us is not None and s.last_accepted_t_us != s.latest_sent_t_us:
            left = until_s - self.clock.now_s()
            if left <= 0 or not select.select(self._rx_socks, [], [], left)[0]:
                return
            self._drain()

    def _drain(self) -> None:
        for _ in range(512):  # bounded, so a flood cannot starve the loop
            try:
                data, addr = self.sock.recvfrom(4096)
            except (BlockingIOError, InterruptedError):
                return
            except ConnectionRefusedError:  # an ICMP error from an earlier send
                continue
            self._on_datagram(data, addr)

    def _on_datagram(self, data: bytes, addr: Address) -> None:
        msgs, bad = parse(self.rx, data)
        self.bad_frames += bad
        if not msgs:
            return
        new_peer = addr != self.peer
        if new_peer:
            was, self.peer = self.peer, addr
            self._print(self.err, f"plant: autopilot at {addr[0]}:{addr[1]}"
                        + (f" (was {was[0]}:{was[1]})" if was else "")
                        + f"; t = {self.plant.t_us * 1e-6:.3f} s")
        stepped = False
        for msg in msgs:
            if msg.get_type() == "HIL_ACTUATOR_CONTROLS":
                stepped |= self._on_answer(msg)
        if new_peer and not stepped:  # a newcomer gets the current state right away
            self._resend(count=False)
            if self.opts.lockstep:
                self._pacer.sent()

    def _on_answer(self, msg) -> bool:
        """Handle one actuator answer; True when lockstep advanced."""
        verdict, ans = self.server.on_actuator_controls(msg)
        if ans.lockstep != self.opts.lockstep and not self._warned_mode:
            self._warned_mode = True
            self._print(self.err, f"plant: warning: the autopilot's HIL_ACTUATOR_CONTROLS say "
                        f"lockstep={ans.lockstep}, the plant runs "
                        f"{'lockstep' if self.opts.lockstep else 'in real time'}")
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
        if not self.opts.lockstep:
            self._last_answer_s = self.clock.now_s()
            return False
        self._step(self.u_hold)
        self._send(self._frame)
        self._flush_texts()
        self._pacer.sent()
        return True

    # ---- stepping and sending
    def _step(self, u: np.ndarray) -> None:
        self.plant.step(u, self.period_us)
        x, event = self.ground.apply(self.plant.t_us, self.plant.x, self.plant.u_applied)
        self.plant.x = x
        if not np.isfinite(x).all():
            raise _Diverged(f"the plant state is not finite at t = {self.plant.t_s:.3f} s "
                            f"(inputs {self.plant.u_applied.tolist()})")
        self.steps += 1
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
            self._send(b"".join(self.tx.statustext_encode(sev, text[:50].encode()).pack(self.tx)
                                for text, sev in self._texts))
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

    # ---- reporting
    def _stall_text(self, silence_s: float) -> str:
        t = self.server.latest_sent_t_us
        if self.opts.lockstep:
            what = (f"answering the state time_usec {t} (t = {t * 1e-6:.3f} s) for "
                    f"{silence_s:.1f} s; resending that state every "
                    f"{self.opts.resend_after_s:g} s")
        else:
            what = (f"for {silence_s:.1f} s wall; stepping on with the last command held "
                    f"(t = {t * 1e-6:.3f} s)")
        return (f"plant: stall: no HIL_ACTUATOR_CONTROLS from the autopilot at "
                f"{self.peer[0]}:{self.peer[1]} {what}")

    def _report_waiting(self) -> None:
        self._print(self.err, f"plant: waiting for the autopilot: nothing received on udp "
                    f"{self.opts.host}:{self.ports.hil} yet (expecting HEARTBEAT or "
                    f"HIL_ACTUATOR_CONTROLS); holding the initial state")

    @property
    def stall_count(self) -> int:
        return self._pacer.stalls if self._pacer is not None else self.stalls

    def summary(self) -> str:
        c = self.server.counters
        wall = self.clock.now_s() - self._t0_wall
        sim = self.plant.t_s
        return (f"plant summary: {self.steps} steps, sim {sim:.3f} s in {wall:.2f} s wall "
                f"({sim / max(wall, 1e-9):.1f}x); answers accepted {c.accepted}, lost {c.lost}, "
                f"duplicated {c.duplicated}, late {c.late}, unknown {c.unknown}, bad {c.bad}; "
                f"states resent {self.resent}, stalls {self.stall_count}, bad frames "
                f"{self.bad_frames}" + self._jitter_text())

    def _jitter_text(self) -> str:
        """Real-time pacing, over the recorded steps. The figure a real-time user cares about
        is each step's lateness: the wall time at which it starts minus its deadline on the
        pacer's absolute schedule, p50/p99/max (a wait for a late answer, a slow step, a late
        wake-up and the catch-up after any of them all show); overruns are steps later than the
        pacer's ``max_lag_s``, whose lag was slipped rather than caught up (the total is given).
        The period jitter, |wall time between two step starts - target period|, is the older
        figure, kept for comparison: it counts a late step twice (its long period and the short
        catch-up one after it) and misses a lag that builds up slowly."""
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

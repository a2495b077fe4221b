"""Determinism of the SITL, end to end (real processes, real UDP on loopback, pymavlink).

* Lockstep: the same scripted flight (arm, take off to 10 m, reposition 10 m north) flown twice
  gives bit-identical LOCAL_POSITION_NED and ATTITUDE messages, keyed by ``time_boot_ms``, over
  the simulated window [0, 16] s (the two flights run at once, on instances 80 and 82). For
  the commands to reach the vehicle at the same simulated times in both flights, the test sits
  on the HIL link between the two processes (a UDP relay:
  the autopilot of instance N talks to the relay on 4560+N, the relay to the plant on another
  port) and, at each scripted simulated time, holds the plant's state datagram until the
  command has been ACKed. In lockstep the plant waits for the autopilot's answer, so holding a
  state pauses simulated time: this is the "breakpoint" a GCS script cannot have over MAVLink.
* Real time: the same flight at ``--speedup 1`` and ``--speedup 3`` (commands sent when the
  telemetry's ``time_boot_ms`` passes the scripted times, so they land a few tens of ms of
  simulated time apart) agrees at the same simulated times (linear interpolation) within
  0.5 m in position and 0.05 rad in roll/pitch.
"""

from __future__ import annotations

import argparse
import math
import os
import select
import signal
import socket
import subprocess
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as c

from autopilot.mavlink.codec import make_codec, parse
from autopilot.mavlink.frames import geodetic_from_ned
from autopilot.mavlink.ports import Ports
from sitl_plant.launcher import build_commands
from sitl_plant.scenario import load_scenario

from .sitl import mavutil, sitl

HOME = (47.397742, 8.545594, 488.0)
WINDOW_MS = 16_000
ARM_S, TAKEOFF_S, REPOSITION_S = 1.0, 1.5, 9.0
FIELDS = {"LOCAL_POSITION_NED": ("x", "y", "z", "vx", "vy", "vz"),
          "ATTITUDE": ("roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed")}


class HilGate:
    """A UDP relay on the HIL link that can hold the plant's state at given simulated times."""

    def __init__(self, listen_port: int, plant_port: int, breakpoints_us: list[int]):
        self.to_autopilot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.to_autopilot.bind(("127.0.0.1", listen_port))
        self.to_plant = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.to_plant.bind(("127.0.0.1", 0))
        self.plant_addr = ("127.0.0.1", plant_port)
        self.autopilot_addr = None
        self.breakpoints_us = sorted(breakpoints_us)
        self.paused = threading.Event()
        self._held: bytes | None = None
        self._held_t_us: int | None = None
        self._lock = threading.Lock()
        self._stop = False
        self._codec = make_codec(250, 1)
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _time_us(self, data: bytes) -> int | None:
        msgs, _ = parse(self._codec, data)
        for m in msgs:
            if hasattr(m, "time_usec"):
                return int(m.time_usec)
        return None

    def _run(self) -> None:
        while not self._stop:
            readable, _, _ = select.select([self.to_autopilot, self.to_plant], [], [], 0.05)
            for sock in readable:
                data, addr = sock.recvfrom(65535)
                if sock is self.to_autopilot:
                    self.autopilot_addr = addr
                    self.to_plant.sendto(data, self.plant_addr)
                    continue
                t_us = self._time_us(data)
                with self._lock:
                    if self._held is not None:
                        continue  # the plant's resends of the held state while paused
                    if (t_us is not None and self.breakpoints_us
                            and t_us >= self.breakpoints_us[0]):
                        self._held, self._held_t_us = data, t_us
                        self.breakpoints_us.pop(0)
                        self.paused.set()
                        continue
                if self.autopilot_addr is not None:
                    self.to_autopilot.sendto(data, self.autopilot_addr)

    def release(self) -> None:
        with self._lock:
            data, self._held = self._held, None
            self.paused.clear()
            self.to_autopilot.sendto(data, self.autopilot_addr)

    def close(self) -> None:
        self._stop = True
        self.thread.join(timeout=5)
        self.to_autopilot.close()
        self.to_plant.close()


class Recorder:
    """Reads the API link, keeping the telemetry of ``FIELDS`` keyed by (type, time_boot_ms)."""

    def __init__(self, conn):
        self.conn = conn
        self.samples: dict[tuple[str, int], tuple[float, ...]] = {}
        self.t_boot_ms = 0

    def pump_once(self, timeout_s: float = 0.05):
        msg = self.conn.recv_match(blocking=True, timeout=timeout_s)
        if msg is None:
            return None
        kind = msg.get_type()
        if kind in FIELDS:
            self.samples[(kind, msg.time_boot_ms)] = tuple(getattr(msg, f) for f in FIELDS[kind])
            self.t_boot_ms = max(self.t_boot_ms, msg.time_boot_ms)
        return msg

    def until(self, predicate, what: str, wall_timeout_s: float = 90.0):
        deadline = time.monotonic() + wall_timeout_s
        while time.monotonic() < deadline:
            msg = self.pump_once()
            if predicate(msg):
                return msg
        raise AssertionError(f"{what}: not within {wall_timeout_s} s of wall time")

    def command(self, command: int, *params: float):
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(self.conn.target_system, 1, command, 0, *p)
        ack = self.until(lambda m: m is not None and m.get_type() == "COMMAND_ACK"
                         and m.command == command, f"COMMAND_ACK for {command}", 20.0)
        assert ack.result == c.MAV_RESULT_ACCEPTED, ack
        return ack

    def reposition_north(self, north_m: float):
        lat, lon, _ = geodetic_from_ned(np.array([north_m, 0.0, 0.0]), *HOME)
        self.conn.mav.command_int_send(
            self.conn.target_system, 1, c.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            c.MAV_CMD_DO_REPOSITION, 0, 0, -1, 1, 0, math.nan, int(round(float(lat) * 1e7)),
            int(round(float(lon) * 1e7)), 10.0)
        ack = self.until(lambda m: m is not None and m.get_type() == "COMMAND_ACK"
                         and m.command == c.MAV_CMD_DO_REPOSITION, "reposition ACK", 20.0)
        assert ack.result == c.MAV_RESULT_ACCEPTED, ack

    def series(self, kind: str) -> tuple[np.ndarray, np.ndarray]:
        keys = sorted(t for k, t in self.samples if k == kind)
        return (np.array(keys, dtype=float) * 1e-3,
                np.array([self.samples[(kind, t)] for t in keys], dtype=float))


SCRIPT = [(ARM_S, lambda r: r.command(c.MAV_CMD_COMPONENT_ARM_DISARM, 1)),
          (TAKEOFF_S, lambda r: r.command(c.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan,
                                          math.nan, 10.0)),
          (REPOSITION_S, lambda r: r.reposition_north(10.0))]


def _lockstep_flight(instance: int, tmp_path: Path) -> Recorder:
    """One flight of SCRIPT, each command at its exact simulated time (see the docstring)."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    ports, plant_ports = Ports(instance), Ports(instance + 1)
    sc = load_scenario("sitl_six_dof")
    args = argparse.Namespace(lockstep=True, speedup=1.0, instance=instance, seed=None,
                              home=list(HOME), identity="generic", controller=None)
    cmds = build_commands(args, str(Path(sc.source).resolve()), sc.model.name)
    plant_cmd = list(cmds["plant"])
    plant_cmd[plant_cmd.index("-I") + 1] = str(instance + 1)  # the plant behind the relay
    env = dict(os.environ, HELI_SITL_STATE=str(tmp_path / "state"), MAVLINK20="1")
    gate = HilGate(ports.hil, plant_ports.hil,
                   [int(round(t * 1e6)) for t, _ in SCRIPT] + [WINDOW_MS * 1000 + 500_000])
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{ports.api_remote}",
                                      source_system=245, source_component=190)
    procs = []
    logs = [open(tmp_path / f"{name}.log", "w") for name in ("plant", "autopilot")]
    try:
        for cmd, log in zip((plant_cmd, cmds["autopilot"]), logs):
            procs.append(subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env))
        assert conn.wait_heartbeat(timeout=60) is not None, f"no heartbeat; see {tmp_path}"
        rec = Recorder(conn)
        for t_s, action in SCRIPT:
            rec.until(lambda m: gate.paused.is_set(), f"simulated time {t_s} s")
            action(rec)
            gate.release()
        rec.until(lambda m: gate.paused.is_set(), "the end of the window")
        # telemetry already sent is on its way; read until the socket is quiet
        while rec.pump_once(0.5) is not None:
            pass
        return rec
    finally:
        conn.close()
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        gate.close()
        for log in logs:
            log.close()


def _window(rec: Recorder) -> dict:
    return {k: v for k, v in rec.samples.items() if k[1] <= WINDOW_MS}


def test_the_same_lockstep_flight_twice_gives_identical_telemetry(tmp_path):
    # GIVEN the same scripted flight, commands at the same simulated times, flown twice (at
    # once, on instances 80 and 82: lockstep makes the load irrelevant)
    with ThreadPoolExecutor(2) as pool:
        runs = [pool.submit(_lockstep_flight, n, tmp_path / name) for n, name in ((80, "a"),
                                                                                 (82, "b"))]
        first, second = (_window(r.result()) for r in runs)
    # THEN it flew (climbed to 10 m and set off north) ...
    final = max(k for k in first if k[0] == "LOCAL_POSITION_NED")
    x, _, z = first[final][:3]
    assert z < -9.0 and x > 2.0, first[final]
    # ... and every message both received is identical, bit for bit; UDP on loopback may drop
    # a datagram under load, so the two sets of keys need only overlap almost fully
    common = set(first) & set(second)
    for kind, rate_hz in (("LOCAL_POSITION_NED", 20), ("ATTITUDE", 20)):
        n = sum(1 for k in common if k[0] == kind)
        assert n >= 0.95 * rate_hz * WINDOW_MS * 1e-3, (kind, n)
    diffs = [(k, first[k], second[k]) for k in sorted(common) if first[k] != second[k]]
    assert not diffs, f"{len(diffs)} of {len(common)} messages differ, first: {diffs[:3]}"


def _realtime_flight(instance: int, tmp_path: Path, speedup: float) -> Recorder:
    tmp_path.mkdir(parents=True, exist_ok=True)
    with sitl(instance, tmp_path, "--speedup", str(speedup)) as conn:
        rec = Recorder(conn)
        # the sim time starts when the plant and the autopilot meet: wait for telemetry
        rec.until(lambda m: rec.t_boot_ms > 0, "telemetry")
        for t_s, action in SCRIPT:
            rec.until(lambda m: rec.t_boot_ms >= t_s * 1e3, f"simulated time {t_s} s")
            action(rec)
        rec.until(lambda m: rec.t_boot_ms > WINDOW_MS, "the end of the window")
        return rec


def test_real_time_at_two_speed_factors_flies_the_same_trajectory(tmp_path, busy_machine):
    # GIVEN the same script at speed 1 and speed 3 (real-time pacing)
    slow = _realtime_flight(84, tmp_path / "x1", 1.0)
    fast = _realtime_flight(85, tmp_path / "x3", 3.0)
    # THEN at the same simulated times the trajectories agree within the stated tolerance
    t = np.arange(0.5, WINDOW_MS * 1e-3, 0.05)
    for kind, cols, tol in (("LOCAL_POSITION_NED", slice(0, 3), 0.5),
                            ("ATTITUDE", slice(0, 2), 0.05)):
        ts, vs = slow.series(kind)
        tf, vf = fast.series(kind)
        a = np.column_stack([np.interp(t, ts, vs[:, i]) for i in range(vs.shape[1])])[:, cols]
        b = np.column_stack([np.interp(t, tf, vf[:, i]) for i in range(vf.shape[1])])[:, cols]
        err = float(np.max(np.abs(a - b)))
        i = int(np.argmax(np.max(np.abs(a - b), axis=1)))
        assert err < tol, (f"{kind}: max difference {err:.3f} (tolerance {tol}) at "
                           f"t = {t[i]:.2f} s: {a[i]} at x1, {b[i]} at x3")
    # AND both flew the script (the comparison is not of two vehicles sitting still)
    ts, vs = slow.series("LOCAL_POSITION_NED")
    assert vs[-1, 2] < -9.0 and vs[-1, 0] > 2.0, vs[-1]

"""The SITL over UDP: lockstep real-time factor per controller, the split of one lockstep step,
real-time step lateness at speed 1, the COMMAND_LONG -> COMMAND_ACK round trip in flight, and
each process's peak memory.

Each case launches ``heli-sitl`` (two processes) on its own instance, arms and takes off from a
pymavlink script on the API link, then measures:

* lockstep: simulated seconds (SYSTEM_TIME.time_boot_ms) per wall second while hovering;
* the step split, in-process on the same messages: plant integration per control period,
  MAVLink encode + decode of one state (HELI_HIL_STATE) and one
  HIL_ACTUATOR_CONTROLS, the controller update; transport and loop overhead = the rest;
* real time at speed 1 for ``--realtime-s``: the plant's own report, printed at exit, of each
  step's lateness (its start minus its deadline, p50/p99/max), the older period jitter
  (|wall period - target|) and pacer overruns; beside it, the machine's floor: the same pacer
  in another process waiting for 250 Hz deadlines with nothing to do, its lateness;
* command round trip: REQUEST_MESSAGE(AUTOPILOT_VERSION) answered by COMMAND_ACK, median/p99;
* peak memory: the resident-set high-water mark (VmHWM) of the plant and autopilot processes,
  read just before each launch is stopped;
* the floor of a lockstep step, measured here: one UDP round trip between two processes on
  loopback of one pymavlink message each way (a HELI_HIL_STATE packed, sent, parsed by an echo
  process that answers with a packed HIL_ACTUATOR_CONTROLS, parsed here), plus the plant and
  controller arithmetic of the case; each case's step is reported as a multiple of its floor.
  Measured twice: both ends sleeping in ``select`` (the floor as defined), and both ends
  polling first as the SITL's lockstep waits do (``autopilot.udp.wait_readable``), which skips
  the process wake-ups and is the stricter reference for the SITL's step.

* the scripted flight (lockstep six_dof safe_sodo): arm, take off to 10 m, 20 m north, land
  and auto-disarm, as heli-gcs's four commands do it (``gcs_tools.client``); its real-time
  factor is simulated over wall time from the arming to the disarming, its step and floors as
  the hovering cases';
* the autopilot's loop work per tick, from its own report at exit (every pass of its loop but
  the wait: decode, tick, answer, telemetry, failsafes, ground links), and of it what is
  outside the controller (minus the controller's in-process cost); in real time the same
  figure beside lockstep's;
* idle CPU: real time x1, disarmed on the ground, each process's share of one core over
  ``--idle-s`` (from /proc, user + system).

    python benchmarks/sitl_speed.py [--seconds 10] [--realtime-s 60] [--cases N]
        [--instance N] [--json f]
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import time

os.environ.setdefault("MAVLINK20", "1")
import numpy as np  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from autopilot.control.registry import make_controller  # noqa: E402
from autopilot.mavlink.codec import make_codec, parse  # noqa: E402
from autopilot.mavlink.ports import Ports  # noqa: E402
from autopilot.protocol.hil import actuator_controls_message  # noqa: E402
from autopilot.udp import wait_readable  # noqa: E402
from sitl_plant.hil_server import hil_state_message  # noqa: E402
from sitl_plant.scenario import load_scenario  # noqa: E402

try:
    from .procmem import sitl_children, sitl_children_mb
    from .report import print_table, write_json
except ImportError:  # run as a script
    from procmem import sitl_children, sitl_children_mb
    from report import print_table, write_json

CASES = [("six_dof", "safe_sodo", None),
         ("flapping_attitude", "ppc_nn", "cja2018_flapping"),  # the 2018 paper's case, 1 kHz
         ("six_dof", "hover", None), ("flapping_attitude", "ppc_nn", None),
         ("flapping_attitude", "backstepping", None)]  # (issue 17's cases first: --cases 2)
SCENARIO = {"six_dof": "sitl_six_dof", "flapping_attitude": "sitl_flapping"}
INSTANCE = 38  # (--instance; below the tests' 40-99, beside realtime_load's 39)
LOOP_RE = re.compile(r"autopilot: loop: \d+ ticks at (\d+) Hz, compute mean (\d+) us .*?"
                     r"loop work per tick mean (\d+) us")


def _launch(model, controller, *pacing, scenario=None):
    state = tempfile.mkdtemp(prefix="heli-bench-")
    env = dict(os.environ, HELI_SITL_STATE=state)
    extra = ["--scenario", scenario] if scenario else []
    proc = subprocess.Popen([sys.executable, "-m", "sitl_plant.launcher", "-I", str(INSTANCE),
                             "--model", model, "--controller", controller, *extra, *pacing],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=env)
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{Ports(INSTANCE).api_remote}",
                                      source_system=245, source_component=190)
    if conn.wait_heartbeat(timeout=60) is None:
        raise RuntimeError("no heartbeat from the SITL")
    return proc, conn


def _peak_rss_mb(launcher_pid: int) -> dict[str, float]:
    """Peak resident memory (VmHWM) of the launcher's plant and autopilot processes [MB]."""
    return {name: mem["hwm"] for name, mem in sitl_children_mb(launcher_pid).items()
            if "hwm" in mem}


def _cpu_s(pid: int) -> float:
    """User + system CPU time of ``pid`` so far [s]."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _idle_cpu_percent(launcher_pid: int, seconds: float) -> dict[str, float]:
    """Each process's share of one core [%] over ``seconds`` of wall time, the vehicle
    disarmed on the ground."""
    pids = sitl_children(launcher_pid)
    before = {name: _cpu_s(pid) for name, pid in pids.items()}
    t0 = time.monotonic()
    time.sleep(seconds)
    wall = time.monotonic() - t0
    return {name: 100.0 * (_cpu_s(pid) - before[name]) / wall for name, pid in pids.items()}


def _loop_report(out: str) -> dict[str, float]:
    """The autopilot's loop summary (printed at exit): rate, the tick's compute (vehicle tick
    and answer) and the loop's whole work per tick [us]."""
    m = LOOP_RE.search(out)
    if m is None:
        return {"ap_rate_hz": float("nan"), "ap_compute_us": float("nan"),
                "ap_work_us": float("nan")}
    return {"ap_rate_hz": float(m.group(1)), "ap_compute_us": float(m.group(2)),
            "ap_work_us": float(m.group(3))}


def _stop(proc, conn) -> str:
    conn.close()
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=30)
    return out


def _armable(conn) -> None:
    """Until SYS_STATUS says the pre-arm checks pass (at most 60 s)."""
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        s = conn.recv_match(type="SYS_STATUS", blocking=True, timeout=5)
        if s and s.onboard_control_sensors_health & mavutil.mavlink.MAV_SYS_STATUS_PREARM_CHECK:
            break


def _armed_and_up(conn, model):
    _armable(conn)
    conn.mav.command_long_send(conn.target_system, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=10)
    conn.mav.command_long_send(conn.target_system, 1, 22, 0, 0, 0, 0, float("nan"),
                               float("nan"), float("nan"), 10.0)
    conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=10)


def _rtf(conn, seconds: float) -> float:
    """Simulated seconds per wall second over ``seconds``, by SYSTEM_TIME.time_boot_ms at the
    start and the end. In between the script sleeps and its socket's backlog is discarded
    unread: a Python script decoding every telemetry message of a 20x run would take half a
    core from the two processes it measures."""
    first = _next_system_time(conn)
    t0 = time.monotonic()
    time.sleep(seconds)
    try:  # (mavutil's UDP socket is non-blocking)
        while True:
            conn.port.recv(65536)
    except (BlockingIOError, InterruptedError):
        pass
    conn.mav.buf = bytearray()  # nothing half-parsed from before the discard
    conn.mav.buf_index = 0
    last = _next_system_time(conn)
    return (last.time_boot_ms - first.time_boot_ms) * 1e-3 / (time.monotonic() - t0)


def _scripted_flight() -> tuple[float, float]:
    """What heli-gcs does in four commands: arm, take off to 10 m, 20 m north, land and
    auto-disarm, waiting for each; (simulated s, wall s) from the arming to the disarming."""
    from gcs_tools.client import Vehicle
    from gcs_tools.link import instance_url
    v = Vehicle.connect(instance_url(INSTANCE, "api", "udpout"), timeout_s=30.0, quiet=True)
    try:
        t0, sim0 = time.monotonic(), v.sim_time_s
        v.arm()
        v.wait_armed(sim_timeout_s=None, timeout_s=30.0)
        v.takeoff(10.0)
        v.wait_altitude(10.0, sim_timeout_s=120.0)
        v.goto_local(20.0, 0.0, -10.0)
        v.wait_position((20.0, 0.0, -10.0), sim_timeout_s=120.0)
        v.land()
        v.wait_disarmed(sim_timeout_s=120.0)
        return v.sim_time_s - sim0, time.monotonic() - t0
    finally:
        v.close()


def _next_system_time(conn):
    m = conn.recv_match(type="SYSTEM_TIME", blocking=True, timeout=10)
    if m is None:
        raise RuntimeError("no SYSTEM_TIME from the SITL")
    return m


def _command_rtt(conn, n: int = 200) -> tuple[float, float]:
    rtts = []
    for _ in range(n):
        t0 = time.perf_counter()
        conn.mav.command_long_send(conn.target_system, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)
        while True:
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
            if ack is None or ack.command == 512:
                break
        rtts.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(rtts), 1e3 * float(np.percentile(rtts, 99))


def _wait(sock, spin_s: float) -> bool:
    """Wait up to 10 s for a datagram: blocking in select, or polling first (the SITL's own
    lockstep wait, ``autopilot.udp.wait_readable``)."""
    return bool(wait_readable([sock.fileno()], 10.0, spin_s))


def _echo_server(port: int, spin_s: float) -> None:
    """The floor's far end: answer every state with one HIL_ACTUATOR_CONTROLS."""
    import socket
    codec = make_codec(1, 1)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    u = np.zeros(4)
    while _wait(sock, spin_s):
        data, addr = sock.recvfrom(2048)
        if data == b"stop":
            return
        for msg in parse(codec, data)[0]:
            sock.sendto(actuator_controls_message(codec, msg.time_usec, u).pack(codec), addr)


def _udp_round_trip_us(spin_s: float = 0.0, n: int = 3000) -> float:
    """Median round trip of one message each way between two processes (see the docstring);
    both ends wait as ``spin_s`` says (0: blocking)."""
    import socket
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    echo = subprocess.Popen([sys.executable, "-c", f"import sys; sys.path.insert(0, {root!r}); "
                             f"from benchmarks.sitl_speed import _echo_server; "
                             f"_echo_server({port}, {spin_s!r})"])
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx, rx = make_codec(1, 25), make_codec(1, 25)
    sc = load_scenario(SCENARIO["six_dof"])
    plant = sc.make_plant()
    vs, u0, acc = plant.vehicle_state(), plant.u_applied, np.zeros(3)
    rtts = []
    try:
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:  # until the echo process answers
            sock.sendto(hil_state_message(tx, 0, vs, u0, acc).pack(tx), ("127.0.0.1", port))
            if wait_readable([sock.fileno()], 0.2):
                sock.recvfrom(2048)
                break
        for i in range(n):
            t0 = time.perf_counter()
            sock.sendto(hil_state_message(tx, i, vs, u0, acc).pack(tx), ("127.0.0.1", port))
            if not _wait(sock, spin_s):
                raise RuntimeError("the echo process stopped answering")
            data, _ = sock.recvfrom(2048)
            parse(rx, data)
            rtts.append(time.perf_counter() - t0)
    finally:
        sock.sendto(b"stop", ("127.0.0.1", port))
        echo.wait(timeout=10)
    return 1e6 * statistics.median(rtts)


def _deadline_floor(seconds: float, period_s: float = 0.004) -> None:
    """The real-time floor of this machine: the plant's own pacer, waiting for the deadlines
    of a 250 Hz loop that does nothing; prints its lateness (run beside the SITL)."""
    from autopilot.clock import MonotonicClock
    from sitl_plant.pacing import DeadlinePacer
    clock = MonotonicClock()
    pacer = DeadlinePacer(clock)
    late = []
    for _ in range(int(seconds / period_s)):
        pacer.pace(period_s)
        late.append(max(clock.now_s() - pacer.due_s, 0.0))
    ms = 1e3 * np.array(late)
    print(f"lateness p50 {np.percentile(ms, 50):.3f} ms, p99 {np.percentile(ms, 99):.3f} ms, "
          f"max {ms.max():.3f} ms")


def _start_deadline_floor(seconds: float, period_s: float = 0.004) -> subprocess.Popen:
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    return subprocess.Popen([sys.executable, "-c", f"import sys; sys.path.insert(0, {root!r}); "
                             f"from benchmarks.sitl_speed import _deadline_floor; "
                             f"_deadline_floor({seconds!r}, {period_s!r})"],
                            stdout=subprocess.PIPE, text=True)


def _split_us(model, controller, scenario=None) -> dict[str, float]:
    """In-process costs of one lockstep step's parts, median of repeats [us]."""
    sc = load_scenario(scenario or SCENARIO[model])
    plant = sc.make_plant()
    x0, u0 = sc.model.hover_trim(sc.params)
    plant.reset(x0, u0)
    tx, rx = make_codec(1, 25), make_codec(1, 1)
    ctrl = make_controller(controller, model)
    ctrl.reset(0.0, plant.vehicle_state())
    ref = sc.trajectory.at(0.0)

    def timed(fn, n=300):
        fn()
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        return 1e6 * (time.perf_counter() - t0) / n

    def codec_round():
        t_us, vs = plant.t_us, plant.vehicle_state()
        parse(rx, hil_state_message(tx, t_us, vs, plant.u_applied, np.zeros(3)).pack(tx))
        back = actuator_controls_message(rx, t_us, u0).pack(rx)
        parse(tx, back)

    return {"plant_us": timed(lambda: plant.step(u0, sc.control_period_us)),
            "codec_us": timed(codec_round),
            "controller_us": timed(lambda: ctrl.update(sc.control_period_us * 1e-6,
                                                       plant.vehicle_state(), ref)),
            "period_us": float(sc.control_period_us)}


def _lockstep_row(case: str, rtfs: list[float], split: dict, rtt_us: float, rtt_poll_us: float,
                  loop: dict) -> dict:
    """One lockstep case's figures: its step beside the two floors, and the autopilot's work
    per tick outside the controller (its own loop report minus the controller's in-process
    cost)."""
    rtf = statistics.median(rtfs)
    period_us = split["period_us"]
    step_us = period_us / rtf
    work = split["plant_us"] + split["codec_us"] + split["controller_us"]
    floor_us = rtt_us + split["plant_us"] + split["controller_us"]
    floor_poll_us = rtt_poll_us + split["plant_us"] + split["controller_us"]
    return {"case": case, "rtf": rtf, "rtf_min": min(rtfs), "rtf_max": max(rtfs),
            "step_us": step_us, **split, "transport_loop_us": step_us - work,
            "udp_rtt_us": rtt_us, "floor_us": floor_us, "step_over_floor": step_us / floor_us,
            "floor_rtf": period_us / floor_us, "udp_rtt_poll_us": rtt_poll_us,
            "floor_poll_us": floor_poll_us, "step_over_floor_poll": step_us / floor_poll_us,
            **loop, "ap_outside_controller_us": loop["ap_work_us"] - split["controller_us"]}


def main(argv=None) -> list[dict]:
    """Run the benchmark's cases and their same-run floors; the rows (over 80 lines: the cases
    are measured in sequence beside the floor they are compared with)."""
    global INSTANCE
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=10.0, help="lockstep measuring window")
    ap.add_argument("--realtime-s", type=float, default=60.0, help="real-time window at speed 1")
    ap.add_argument("--idle-s", type=float, default=10.0,
                    help="real time x1, disarmed on the ground: CPU measuring window")
    ap.add_argument("--cases", type=int, default=len(CASES), help="only the first N cases")
    ap.add_argument("--repeats", type=int, default=3,
                    help="lockstep windows per case (and floor measurements); medians reported")
    ap.add_argument("--no-flight", action="store_true", help="skip the scripted flight")
    ap.add_argument("--instance", type=int, default=INSTANCE, help="the SITL's instance")
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    INSTANCE = args.instance
    rows = []
    rtt_us = statistics.median(_udp_round_trip_us() for _ in range(args.repeats))
    rtt_poll_us = statistics.median(_udp_round_trip_us(0.002) for _ in range(args.repeats))
    rss = {"plant": 0.0, "autopilot": 0.0}

    def note_rss(proc):
        for name, mb in _peak_rss_mb(proc.pid).items():
            rss[name] = max(rss[name], mb)

    for model, controller, scenario in CASES[:args.cases]:
        proc, conn = _launch(model, controller, "--lockstep", scenario=scenario)
        try:
            if scenario is None:  # (the papers' scenarios start in flight, armed)
                _armed_and_up(conn, model)
            time.sleep(1.0)
            rtfs = [_rtf(conn, args.seconds) for _ in range(args.repeats)]
            note_rss(proc)
        finally:
            out = _stop(proc, conn)
        name = f"lockstep {model} {controller}" + (f" ({scenario})" if scenario else "")
        rows.append(_lockstep_row(name, rtfs, _split_us(model, controller, scenario), rtt_us,
                                  rtt_poll_us, _loop_report(out)))
    if not args.no_flight:
        proc, conn = _launch("six_dof", "safe_sodo", "--lockstep")
        try:
            _armable(conn)
            flights = [_scripted_flight()]  # (once: a second one would start where it landed)
            note_rss(proc)
        finally:
            out = _stop(proc, conn)
        rows.append(_lockstep_row("lockstep scripted flight six_dof safe_sodo",
                                  [sim / wall for sim, wall in flights],
                                  _split_us("six_dof", "safe_sodo"), rtt_us, rtt_poll_us,
                                  _loop_report(out)))
    lockstep_work_us = rows[0]["ap_work_us"] if rows else float("nan")
    proc, conn = _launch("six_dof", "safe_sodo", "--speedup", "1")
    try:
        _armable(conn)
        idle = _idle_cpu_percent(proc.pid, args.idle_s)
        _armed_and_up(conn, "six_dof")
        floor = _start_deadline_floor(args.realtime_s)
        t_end = time.monotonic() + args.realtime_s
        rtt_med, rtt_p99 = _command_rtt(conn)
        while time.monotonic() < t_end:
            conn.recv_match(blocking=True, timeout=1)
        note_rss(proc)
    finally:
        out = _stop(proc, conn)
    floor_out, _ = floor.communicate(timeout=args.realtime_s + 30)
    late = re.search(r"step lateness p50 ([\d.]+) ms, p99 ([\d.]+) ms, max ([\d.]+) ms", out)
    jitter = re.search(r"period jitter p50 ([\d.]+) ms, p99 ([\d.]+) ms, max ([\d.]+) ms over "
                       r"\d+ steps, pacer overruns (\d+)", out)
    floor_late = re.search(r"lateness p50 ([\d.]+) ms, p99 ([\d.]+) ms, max ([\d.]+) ms",
                           floor_out)

    def group(m, i, kind=float):
        return kind(m.group(i)) if m else float("nan")

    loop = _loop_report(out)
    rows.append({"case": "real time x1, six_dof safe_sodo",
                 "lateness_p50_ms": group(late, 1), "lateness_p99_ms": group(late, 2),
                 "lateness_max_ms": group(late, 3),
                 "floor_lateness_p50_ms": group(floor_late, 1),
                 "floor_lateness_p99_ms": group(floor_late, 2),
                 "floor_lateness_max_ms": group(floor_late, 3),
                 "jitter_p50_ms": group(jitter, 1), "jitter_p99_ms": group(jitter, 2),
                 "jitter_max_ms": group(jitter, 3),
                 "overruns": group(jitter, 4, int) if jitter else -1,
                 "cmd_rtt_median_ms": rtt_med, "cmd_rtt_p99_ms": rtt_p99,
                 "idle_cpu_plant_pct": idle.get("plant", float("nan")),
                 "idle_cpu_autopilot_pct": idle.get("autopilot", float("nan")),
                 **loop, "ap_work_over_lockstep": loop["ap_work_us"] / lockstep_work_us,
                 "plant_peak_rss_mb": rss["plant"], "autopilot_peak_rss_mb": rss["autopilot"]})
    print_table([("case", "case", "s"), ("real-time factor", "rtf", ".1f"),
                 ("step [us]", "step_us", ".0f"), ("plant [us]", "plant_us", ".0f"),
                 ("codec [us]", "codec_us", ".0f"), ("controller [us]", "controller_us", ".0f"),
                 ("transport + loop [us]", "transport_loop_us", ".0f"),
                 ("floor [us]", "floor_us", ".0f"), ("step / floor", "step_over_floor", ".1f"),
                 ("RTF at the floor", "floor_rtf", ".0f"),
                 ("polling floor [us]", "floor_poll_us", ".0f"),
                 ("step / polling floor", "step_over_floor_poll", ".1f"),
                 ("autopilot loop work / tick [us]", "ap_work_us", ".0f"),
                 ("of it outside the controller [us]", "ap_outside_controller_us", ".0f")],
                rows[:-1])
    print(f"\nfloor: one pymavlink message each way between two processes on loopback, "
          f"{rtt_us:.0f} us (median) waiting in select, {rtt_poll_us:.0f} us polling first as "
          f"the SITL's lockstep does, plus each case's plant and controller arithmetic; the "
          f"autopilot's loop work per tick is its own report (every pass but its wait)")
    rt = rows[-1]
    print(f"\nreal time x1 ({args.realtime_s:.0f} s, six_dof safe_sodo): step lateness p50 "
          f"{rt['lateness_p50_ms']:.3f} ms, p99 {rt['lateness_p99_ms']:.3f} ms, max "
          f"{rt['lateness_max_ms']:.3f} ms (the machine's floor, an idle deadline loop at the "
          f"same time: p50 {rt['floor_lateness_p50_ms']:.3f} ms, p99 "
          f"{rt['floor_lateness_p99_ms']:.3f} ms, max {rt['floor_lateness_max_ms']:.3f} ms); "
          f"period jitter p50 {rt['jitter_p50_ms']:.3f} ms, p99 {rt['jitter_p99_ms']:.3f} ms, "
          f"max {rt['jitter_max_ms']:.3f} ms; overruns {rt['overruns']}; COMMAND_LONG -> ACK "
          f"median {rt['cmd_rtt_median_ms']:.2f} ms, p99 {rt['cmd_rtt_p99_ms']:.2f} ms; "
          f"autopilot loop work per tick {rt['ap_work_us']:.0f} us "
          f"({rt['ap_work_over_lockstep']:.2f}x lockstep's); idle on the ground "
          f"({args.idle_s:.0f} s, disarmed): plant {rt['idle_cpu_plant_pct']:.1f} %, autopilot "
          f"{rt['idle_cpu_autopilot_pct']:.1f} % of a core")
    print(f"\npeak memory (VmHWM over every run above): plant {rss['plant']:.0f} MB, autopilot "
          f"{rss['autopilot']:.0f} MB")
    write_json(args.json, rows)
    return rows


if __name__ == "__main__":
    main()

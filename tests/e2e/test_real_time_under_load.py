"""Real time is lockstep with a pacer: on a busy machine (two CPU-bound processes beside the
test, as many as this machine has cores) the physics is the same in lockstep and in real time at
any speed factor. Real processes (``heli-sitl``: plant and autopilot), real UDP on loopback;
the trajectories compared are the plant's own state logs (``--state-log``), every control
period.

* No ground command at all (the 2023 cave, which starts in flight and holds in the cave's
  disturbances): lockstep, x1 and x3 give the same states, sample for sample, bit for bit.
* A scripted mission from plain pymavlink (ArduPilot identity: upload home + NAV_TAKEOFF 5 m +
  two waypoints + RETURN_TO_LAUNCH, AUTO, arm): ground commands arrive at wall-clock instants,
  so their tick differs from run to run; aligned on the tick at which the mission started (the
  arming, in AUTO), position within 0.05 m and attitude within 0.01 rad throughout, every
  waypoint reached, landed within 0.3 m of home below 1 m/s. In still air (the SITL scenario
  without its gusts, whose profile is a function of simulated time and would differ with the
  start tick), so that the comparison is of the flight, not of two gust samples.
"""

from __future__ import annotations

import math
import re
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as c

from autopilot.mavlink.frames import geodetic_from_ned
from autopilot.mavlink.modes import Mode, custom_mode
from sitl_plant.state_log import read_state_log

from .launch import free_instance, log_tail, sitl_process
from .sitl import sitl, upload_mission
from .still_air import still_air_scenario

HOME = (47.397742, 8.545594, 488.0)
CAVE_S = 30.0
MODES = {"lockstep": ("--lockstep",), "x1": ("--speedup", "1"), "x3": ("--speedup", "3")}


def _wait_for_log(path: Path, t_s: float, proc, wall_s: float) -> np.ndarray:
    """The state log's records once it reaches simulated time ``t_s``."""
    deadline = time.monotonic() + wall_s
    while time.monotonic() < deadline:
        if path.exists() and path.stat().st_size > 0:
            _, rows = read_state_log(path)
            if len(rows) and rows[-1, 0] >= t_s * 1e6:
                return rows
        assert proc.poll() is None, f"the SITL exited\n{log_tail(proc.log_path)}"
        time.sleep(0.25)
    raise AssertionError(f"{path} did not reach t = {t_s} s within {wall_s} s of wall time\n"
                         f"{log_tail(proc.log_path)}")


def _plant_summary(log_path: Path) -> str:
    text = Path(log_path).read_text(errors="replace")
    m = re.search(r"plant summary: .*", text)
    assert m, f"no plant summary\n{log_tail(log_path)}"
    return m.group(0)


def _assert_reports_the_factor(summary: str, speed: str) -> None:
    """The real-time summary gives the factor achieved and says whether it kept up."""
    m = re.search(rf"real time x{speed}: achieved x([\d.]+) .*?, (kept up|could not keep up)",
                  summary)
    assert m, summary
    print(f"x{speed}: achieved x{m.group(1)}, {m.group(2)}")


def _cave_run(name: str, preferred: int, tmp_path: Path) -> tuple[np.ndarray, str]:
    run_dir = tmp_path / name
    run_dir.mkdir()
    log = run_dir / "states.bin"
    with sitl_process(free_instance(preferred), run_dir, *MODES[name], "--scenario",
                      "ma2023_cave", "--state-log", str(log)) as proc:
        rows = _wait_for_log(log, CAVE_S, proc, wall_s=240.0)
    return rows, _plant_summary(proc.log_path)


def test_with_no_ground_command_real_time_x1_and_x3_are_lockstep_bit_for_bit(
        tmp_path, busy_machine):
    # GIVEN the cave (in flight from t = 0) flown with no ground station in three modes at once,
    # on a machine whose cores are both busy
    with ThreadPoolExecutor(3) as pool:
        runs = dict(zip(MODES, pool.map(lambda a: _cave_run(*a, tmp_path),
                                        [("lockstep", 75), ("x1", 76), ("x3", 77)])))
    n = int(CAVE_S * 250) + 1  # every control period of [0, 30] s
    ref = runs["lockstep"][0][:n]
    assert ref[-1, 0] == CAVE_S * 1e6
    # THEN the helicopter flew (it moved in the cave's disturbances and kept its height) ...
    header, _ = read_state_log(tmp_path / "lockstep" / "states.bin")
    cols = header["columns"]
    pos = ref[:, [cols.index("pos_n_m"), cols.index("pos_e_m"), cols.index("pos_d_m")]]
    assert np.ptp(pos, axis=0).max() > 0.05 and np.all(pos[:, 2] < -5.0)
    # ... and every state of x1 and x3 is lockstep's, bit for bit
    for name in ("x1", "x3"):
        rows = runs[name][0][:n]
        assert rows.shape == ref.shape
        same = np.all(rows == ref, axis=1)
        assert same.all(), (f"{name}: {np.count_nonzero(~same)} of {n} states differ from "
                            f"lockstep, the first at t = {rows[~same][0, 0] * 1e-6:.3f} s")
        _assert_reports_the_factor(runs[name][1], name[1:])


# ---- the scripted mission -------------------------------------------------------------------
MISSION_NE_M = [(8.0, 0.0), (8.0, 6.0)]  # the two waypoints, north/east of home [m]
ALT_M = 5.0


def _wait(conn, predicate, what: str, wall_s: float, types=None):
    deadline = time.monotonic() + wall_s
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=types, blocking=True, timeout=1.0)
        if msg is not None and predicate(msg):
            return msg
    raise AssertionError(f"{what}: not within {wall_s} s of wall time\n"
                         f"{log_tail(conn.sitl_log)}")


def _command(conn, command: int, *params: float):
    p = list(params) + [0.0] * (7 - len(params))
    for attempt in range(5):
        conn.mav.command_long_send(conn.target_system, 1, command, attempt, *p)
        try:
            ack = _wait(conn, lambda m: m.command == command, f"COMMAND_ACK {command}", 3.0,
                        "COMMAND_ACK")
        except AssertionError:
            continue
        assert ack.result == c.MAV_RESULT_ACCEPTED, ack
        return ack
    raise AssertionError(f"no COMMAND_ACK for {command}\n{log_tail(conn.sitl_log)}")


def _wpl_mission() -> list[tuple]:
    """What a QGC WPL file with home, NAV_TAKEOFF, two waypoints and RTL uploads to ArduPilot
    (seq 0 is home)."""
    def ll(n_m, e_m):
        return tuple(float(v) for v in geodetic_from_ned(np.array([n_m, e_m, 0.0]), *HOME)[:2])

    rel = c.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    return ([(c.MAV_FRAME_GLOBAL_INT, c.MAV_CMD_NAV_WAYPOINT, *ll(0, 0), 0.0),
             (rel, c.MAV_CMD_NAV_TAKEOFF, *ll(0, 0), ALT_M)]
            + [(rel, c.MAV_CMD_NAV_WAYPOINT, *ll(n, e), ALT_M) for n, e in MISSION_NE_M]
            + [(rel, c.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0.0, 0.0, 0.0)])


def fly_the_mission(conn, n: int) -> set[int]:
    """On instance ``n``'s connection, once the pre-arm checks pass: upload the WPL mission,
    AUTO, arm (the rotor run-up, takeoff, the waypoints, RTL and the landing follow) and wait
    until it is landed and disarmed; the MISSION_ITEM_REACHED sequence numbers heard."""
    _wait(conn, lambda m: m.onboard_control_sensors_health & c.MAV_SYS_STATUS_PREARM_CHECK,
          "pre-arm checks passed", 120.0, "SYS_STATUS")
    assert upload_mission(conn, _wpl_mission(), 30.0).type == c.MAV_MISSION_ACCEPTED
    _command(conn, c.MAV_CMD_DO_SET_MODE, c.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
             custom_mode(Mode.MISSION, "ardupilot"))
    _command(conn, c.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    reached = set()

    def landed_and_disarmed(m):
        if m.get_type() == "MISSION_ITEM_REACHED":
            reached.add(m.seq)
        return (m.get_type() == "HEARTBEAT" and m.get_srcSystem() == n + 1
                and not m.base_mode & c.MAV_MODE_FLAG_SAFETY_ARMED)
    _wait(conn, landed_and_disarmed, "the mission flown, landed and disarmed", 300.0,
          ["MISSION_ITEM_REACHED", "HEARTBEAT"])
    return reached


def _mission_run(name: str, preferred: int, tmp_path: Path, scenario: Path):
    run_dir = tmp_path / name
    run_dir.mkdir()
    log = run_dir / "states.bin"
    n = free_instance(preferred)
    with sitl(n, run_dir, *MODES[name], "--identity", "ardupilot", "--scenario", str(scenario),
              "--state-log", str(log)) as conn:
        reached = fly_the_mission(conn, n)
        _, rows = read_state_log(log)
        proc_log = conn.sitl_log
    return rows, reached, proc_log


def test_a_scripted_mission_flies_the_same_in_lockstep_and_real_time_x1_and_x3(
        tmp_path, busy_machine):
    scenario = still_air_scenario(tmp_path)
    with ThreadPoolExecutor(3) as pool:
        runs = dict(zip(MODES, pool.map(lambda a: _mission_run(*a, tmp_path, scenario),
                                        [("lockstep", 87), ("x1", 88), ("x3", 89)])))
    header, _ = read_state_log(tmp_path / "lockstep" / "states.bin")
    cols = header["columns"]
    pos = [cols.index(k) for k in ("pos_n_m", "pos_e_m", "pos_d_m")]
    att = [cols.index(k) for k in ("phi_rad", "theta_rad", "psi_rad")]
    u = [i for i, k in enumerate(cols) if k.startswith("u_")]
    flights = {}
    for name, (rows, reached, proc_log) in runs.items():
        # every waypoint flown through (within the 2 m acceptance radius, at its altitude);
        # MISSION_ITEM_REACHED came (a script decoding every message of a full-speed lockstep
        # run may lose one of them to its socket buffer, so they are not counted)
        for n_m, e_m in MISSION_NE_M:
            near = np.hypot(rows[:, pos[0]] - n_m, rows[:, pos[1]] - e_m) < 2.0
            assert np.any(near & (np.abs(rows[:, pos[2]] + ALT_M) < 0.5)), (name, n_m, e_m)
        assert reached, name
        # the mission's start: the first state stepped with a command (the arming's run-up)
        start = int(np.argmax(np.any(rows[:, u] != 0.0, axis=1)))
        assert start > 0
        flights[name] = rows[start:]
        # landed at home, gently
        summary = Path(proc_log).read_text(errors="replace")
        speeds = [float(v) for v in re.findall(r"touchdown at ([\d.]+) m/s", summary)]
        assert speeds and speeds[-1] < 1.0, (name, speeds)
        end = rows[-1, pos]
        assert math.hypot(end[0], end[1]) < 0.3 and abs(end[2]) < 0.1, (name, end)
        if name != "lockstep":
            _assert_reports_the_factor(_plant_summary(proc_log), name[1:])
    ref = flights["lockstep"]
    climbed = -ref[:, pos[2]].min()
    assert climbed > ALT_M - 0.5 and ref[:, pos[0]].max() > MISSION_NE_M[0][0] - 1.0
    for name in ("x1", "x3"):
        rows = flights[name]
        k = min(len(rows), len(ref))
        assert rows[k - 1, pos[2]] > -0.1, (name, rows[k - 1])  # the comparison covers the landing
        dpos = float(np.abs(rows[:k, pos] - ref[:k, pos]).max())
        datt = float(np.abs(rows[:k, att] - ref[:k, att]).max())
        print(f"{name}: max position difference {dpos:.2e} m, attitude {datt:.2e} rad")
        assert dpos < 0.05 and datt < 0.01, (name, dpos, datt)

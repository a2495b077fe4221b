"""``heli-gcs`` against a running SITL (real processes, real UDP on loopback): every subcommand,
its output and exit code, and the error paths a script relies on (vehicle absent: timeout,
exit 3; refused: the MAV_RESULT or error shown, exit 1; malformed file: line and field,
exit 2, nothing uploaded)."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from gcs_tools import missions, param_files
from tests.e2e.launch import free_instance, log_tail

from .conftest import run_gcs

HOME = (47.397742, 8.545594, 488.0)  # the SITL's default home
WPL = f"""QGC WPL 110
0\t1\t0\t16\t0\t0\t0\t0\t{HOME[0]}\t{HOME[1]}\t{HOME[2]}\t1
1\t0\t3\t16\t0\t2\t0\t0\t47.3979\t8.5456\t10\t1
2\t0\t3\t16\t0\t2\t0\t0\t47.3979\t8.5459\t12\t1
3\t0\t3\t16\t0\t2\t0\t0\t47.3977\t8.5459\t10\t1
4\t0\t3\t16\t0\t2\t0\t0\t47.3977\t8.5456\t10\t1
"""
FENCE_PLAN = {
    "fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
    "mission": {"version": 2, "firmwareType": 0, "vehicleType": 4, "cruiseSpeed": 5,
                "hoverSpeed": 5, "items": [], "plannedHomePosition": list(HOME)},
    "geoFence": {"version": 2,
                 "circles": [{"circle": {"center": list(HOME[:2]), "radius": 300.0},
                              "inclusion": True, "version": 1}],
                 "polygons": [{"inclusion": False, "version": 1,
                               "polygon": [[47.3985, 8.5460], [47.3987, 8.5460],
                                           [47.3987, 8.5464]]}]},
    "rallyPoints": {"version": 2, "points": []}}


def ok(result: subprocess.CompletedProcess, sitl) -> str:
    assert result.returncode == 0, (f"exit {result.returncode}\nstdout: {result.stdout}\n"
                                    f"stderr: {result.stderr}\n{sitl.tail()}")
    return result.stdout


def test_help_lists_every_subcommand():
    r = run_gcs("--help")
    assert r.returncode == 0
    for sub in ("status", "params", "arm", "disarm", "mode", "takeoff", "goto", "mission",
                "fence", "land", "rtl", "watch", "record", "fly-scenario"):
        assert sub in r.stdout
    assert "Exit codes" in r.stdout
    r = run_gcs("mission", "--help")
    assert r.returncode == 0 and "upload" in r.stdout and "start" in r.stdout
    assert run_gcs("frobnicate").returncode == 2


def test_vehicle_absent_is_a_clear_timeout():
    n = free_instance(65)  # nothing runs there
    r = run_gcs("-I", str(n), "--timeout", "1", "status")
    assert r.returncode == 3
    assert "no heartbeat" in r.stderr and "within 1 s" in r.stderr
    assert r.stdout == ""


def test_status_reports_the_vehicle(sitl):
    status = json.loads(ok(sitl.gcs("status", "--json"), sitl))
    assert status["sysid"] == sitl.sysid
    assert status["mode"] == "HOLD" and status["armed"] is False
    assert status["landed"] == "on ground"
    assert status["sensors_healthy"] is True  # every enabled sensor and the pre-arm check
    assert status["CTL_HZ"] == 250.0  # the loop statistics travel as NAMED_VALUE_FLOAT
    assert abs(status["lat_deg"] - HOME[0]) < 1e-6 and abs(status["lon_deg"] - HOME[1]) < 1e-6
    text = ok(sitl.gcs("status"), sitl)
    assert re.search(r"^mode\s+HOLD$", text, re.M)


def test_params_list_get_set_save_load(sitl, tmp_path):
    listing = ok(sitl.gcs("params", "list"), sitl)
    names = [line.split()[0] for line in listing.splitlines()]
    assert "MIS_TAKEOFF_ALT" in names and "CTL_RATE_HZ" in names and names == sorted(names)
    assert ok(sitl.gcs("params", "list", "MPC_Z*"), sitl).splitlines() == [
        line for line in listing.splitlines() if line.startswith("MPC_Z")]
    assert ok(sitl.gcs("params", "get", "RTL_RETURN_ALT"), sitl).strip() == "RTL_RETURN_ALT = 15"

    saved = tmp_path / "vehicle.params"
    ok(sitl.gcs("params", "save", str(saved)), sitl)
    assert param_files.load_params(saved)["RTL_RETURN_ALT"] == 15.0

    assert ok(sitl.gcs("params", "set", "RTL_RETURN_ALT", "22.5"), sitl).strip() == \
        "RTL_RETURN_ALT = 22.5"
    diff = ok(sitl.gcs("params", "diff", str(saved)), sitl)
    assert diff.split() == ["RTL_RETURN_ALT", "22.5", "->", "15"]

    refused = sitl.gcs("params", "set", "RTL_RETURN_ALT", "1000")  # range 2..150 m
    assert refused.returncode == 1
    assert "1000 refused, value stays 22.5" in refused.stderr and "outside" in refused.stderr
    missing = sitl.gcs("params", "get", "NO_SUCH_PARAM")
    assert missing.returncode == 1 and "no such parameter" in missing.stderr

    loaded = ok(sitl.gcs("params", "load", str(saved)), sitl)
    assert "set 1 of 1 changed parameters" in loaded
    assert ok(sitl.gcs("params", "get", "RTL_RETURN_ALT"), sitl).strip() == "RTL_RETURN_ALT = 15"

    # values that only agree together: SSODO_K5 150 alone breaks "KLAM5 exceeds K5" (120),
    # and comes first in name order; the load sets it on a second pass
    together = tmp_path / "together.params"
    together.write_text("SSODO_K5 150\nSSODO_KLAM5 160\n")
    assert "set 2 of 2 changed parameters" in ok(sitl.gcs("params", "load", str(together)), sitl)
    assert ok(sitl.gcs("params", "get", "SSODO_K5"), sitl).strip() == "SSODO_K5 = 150"
    never = tmp_path / "never.params"
    never.write_text("SSODO_K5 170\n")  # above KLAM5 160 whatever the order
    r = sitl.gcs("params", "load", str(never))
    assert r.returncode == 1 and "set 0 of 1" in r.stdout and "SSODO_K5" in r.stderr

    bad = tmp_path / "bad.params"
    bad.write_text("RTL_RETURN_ALT 15\nMIS_TAKEOFF_ALT ten\n")
    r = sitl.gcs("params", "load", str(bad))
    assert r.returncode == 2 and "bad.params:2" in r.stderr


def test_modes_and_refusals(sitl):
    listing = ok(sitl.gcs("mode"), sitl)
    assert listing.startswith("mode HOLD") and "OFFBOARD" in listing
    refused = sitl.gcs("mode", "OFFBOARD")  # no setpoints flowing: PX4 refuses it too
    assert refused.returncode == 1
    assert "MAV_CMD_DO_SET_MODE refused: MAV_RESULT_DENIED (2)" in refused.stderr
    unknown = sitl.gcs("mode", "ACRO")
    assert unknown.returncode == 2 and "unknown mode 'ACRO'" in unknown.stderr
    assert ok(sitl.gcs("mode", "loiter"), sitl).strip() == "mode HOLD"  # ArduPilot's name


def test_a_flight_from_the_command_line(sitl, tmp_path):
    """arm, takeoff, goto (local, global), mission upload/show/download/start with a
    recording running, a killed recording, fence upload/download/clear, watch, rtl, land."""
    ok(sitl.gcs("arm"), sitl)
    assert "reached" in ok(sitl.gcs("takeoff", "10"), sitl)
    at = ok(sitl.gcs("goto", "20", "0", "-10"), sitl)
    n, e, dd = map(float, re.search(r"N (\S+) E (\S+) D (\S+)", at).groups())
    assert abs(n - 20) < 1.0 and abs(e) < 1.0 and abs(dd + 10) < 1.0
    ok(sitl.gcs("goto", "--global", str(HOME[0]), str(HOME[1]), "12"), sitl)

    # a malformed file is refused before anything is sent; the vehicle keeps no half plan
    bad = tmp_path / "bad.waypoints"
    bad.write_text(WPL.replace("\t8.5459\t12\t", "\t8.5459\ttwelve\t"))
    r = sitl.gcs("mission", "upload", str(bad))
    assert r.returncode == 2 and "bad.waypoints:4" in r.stderr and "'z'" in r.stderr

    plan_file = tmp_path / "square.waypoints"
    plan_file.write_text(WPL)
    assert "uploaded 4 mission items" in ok(sitl.gcs("mission", "upload", str(plan_file)), sitl)
    shown = ok(sitl.gcs("mission", "show"), sitl)
    assert shown.count("NAV_WAYPOINT") == 4
    back = tmp_path / "back.waypoints"
    ok(sitl.gcs("mission", "download", str(back)), sitl)
    assert missions.load_plan(back).mission == missions.load_plan(plan_file).mission

    rrd = tmp_path / "flight.rrd"
    recorder = subprocess.Popen(
        [sys.executable, "-m", "gcs_tools", "-I", str(sitl.instance), "record", "--save",
         str(rrd), "--sim-duration", "25"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True)
    killed_rrd = tmp_path / "killed.rrd"
    killed = subprocess.Popen(
        [sys.executable, "-m", "gcs_tools", "-I", str(sitl.instance), "record", "--save",
         str(killed_rrd)], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        flown = ok(sitl.gcs("mission", "start"), sitl)
        assert "items [0, 1, 2, 3] reached" in flown
        out, err = recorder.communicate(timeout=120)
    finally:
        killed.send_signal(signal.SIGKILL)
        killed.wait()
        if recorder.poll() is None:
            recorder.kill()
    assert recorder.returncode == 0, err
    _check_recording(rrd, sitl.sysid, out)
    # killed mid-flight: the file still reads, up to the last flush
    rows = sum(c.num_rows for c in RrdReader(killed_rrd).stream()
               if c.entity_path == f"/vehicle{sitl.sysid}/position/n/value" and not c.is_static)
    assert rows > 0

    assert "mission cleared" in ok(sitl.gcs("mission", "clear"), sitl)
    assert ok(sitl.gcs("mission", "show"), sitl).strip() == "0 mission items"

    fence = tmp_path / "fence.plan"
    fence.write_text(json.dumps(FENCE_PLAN))
    assert "uploaded 4 fence items" in ok(sitl.gcs("fence", "upload", str(fence)), sitl)
    fence_back = tmp_path / "fence_back.plan"
    ok(sitl.gcs("fence", "download", str(fence_back)), sitl)
    assert missions.load_plan(fence_back).fence == missions.load_plan(fence).fence
    ok(sitl.gcs("fence", "clear"), sitl)
    assert "downloaded 0 fence items" in ok(sitl.gcs("fence", "download",
                                                      str(tmp_path / "empty.plan")), sitl)

    watched = ok(sitl.gcs("watch", "--duration", "1.0", "--interval", "0.3"), sitl)
    lines = watched.strip().splitlines()
    assert len(lines) >= 2 and all("ARMED" in line and "in air" in line for line in lines)

    landed = ok(sitl.gcs("rtl"), sitl)
    n, e, dd = map(float, re.search(r"N (\S+) E (\S+) D (\S+)", landed).groups())
    assert np.hypot(n, e) < 2.0 and abs(dd) < 0.2  # home is the takeoff point, the origin
    assert ok(sitl.gcs("disarm"), sitl).strip() == "disarmed"

    ok(sitl.gcs("takeoff", "5"), sitl)
    assert "landed and disarmed" in ok(sitl.gcs("land"), sitl)


def _check_recording(rrd: Path, sysid: int, summary: str) -> None:
    """Rerun's own reader opens it; the entities and blueprint are there; one position row
    per LOCAL_POSITION_NED received."""
    received = dict((k, int(v)) for k, v in re.findall(r"([A-Z_]+) (\d+)", summary))
    reader = RrdReader(rrd)
    assert reader.blueprints(), "no blueprint stored in the recording"
    rows: dict[str, int] = {}  # rows on the sim_time timeline (static styling left out)
    for chunk in reader.stream():
        if not chunk.is_static:
            rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    root = f"/vehicle{sysid}"
    for entity in ("world/heli", "position/n/value", "attitude/roll/value", "inputs/u0",
                   "flapping/a/value", "log"):
        assert f"{root}/{entity}" in rows, f"{entity} missing; have {sorted(rows)[:20]}..."
    assert rows[f"{root}/position/n/value"] == received["LOCAL_POSITION_NED"]
    assert rows[f"{root}/attitude/roll/value"] == received["ATTITUDE"]
    assert any(p.startswith(f"{root}/world/mission") for p in rows)  # the waypoints
    assert received["LOCAL_POSITION_NED"] > 100  # 25 s at 20 Hz, minus what lockstep loses


def test_fly_scenario_keeps_the_cave_constraints(tmp_path):
    """The 2023 cave through the full stack: the SITL starts the paper's set-up (in flight,
    the cave's time-varying bounds in the autopilot); ``fly-scenario``, started with it as the
    README says, streams the paper's reference as offboard setpoints on the vehicle's clock;
    this test's own client, on the GCS link, reads the constraint state back: every
    constrained channel stays inside its bounds."""
    from gcs_tools.client import Vehicle
    from gcs_tools.link import instance_url
    from tests.e2e.launch import sitl_process

    n = free_instance(61)
    flight = subprocess.Popen(
        [sys.executable, "-m", "gcs_tools", "-I", str(n), "--timeout", "90", "fly-scenario",
         "ma2023_cave", "--duration", "50"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True)
    try:
        with sitl_process(n, tmp_path, "--lockstep", "--scenario", "ma2023_cave") as proc, \
                Vehicle.connect(instance_url(n, "gcs", "udpout"), timeout_s=90) as watcher, \
                watcher.subscribe(["HELI_SAFETY_STATE", "LOCAL_POSITION_NED"]) as sub:
            out, err = flight.communicate(timeout=300)
            assert flight.returncode == 0, f"{out}\n{err}\n{log_tail(proc.log_path)}"
            assert "(scenario clock)" in out
            msgs = sub.drain()
    finally:
        if flight.poll() is None:
            flight.kill()
    safety = [m for m in msgs if m.get_type() == "HELI_SAFETY_STATE"]
    positions = {m.time_boot_ms: m for m in msgs if m.get_type() == "LOCAL_POSITION_NED"}
    assert len(safety) > 200, len(safety)  # 50 s at 10 Hz, minus what lockstep loses
    margins = np.array([m.margin for m in safety], dtype=float)
    constrained = np.isfinite(margins)
    assert constrained[:, :3].all(), "the cave bounds N, E and D"
    assert (margins[constrained] >= 0.0).all(), f"worst margin {margins[constrained].min()}"
    checked = 0
    for m in safety:  # and the positions this client received at the same instants
        p = positions.get(m.time_usec // 1000)
        if p is not None:
            pos = np.array([p.x, p.y, p.z])
            assert (np.array(m.lower[:3]) <= pos).all() and (pos <= np.array(m.upper[:3])).all()
            checked += 1
    assert checked > 100


FLAP_BOUND_RAD = 0.3  # cja2018_flapping's [constraints.flap_a_rad] / flap_b_rad


def _experiment(n: int, tmp_path, scenario: str, *fly_args: str, watch=()):
    """``heli-sitl --lockstep --wait-gcs --scenario S`` then ``heli-gcs fly-scenario S --json
    ...`` (the README's commands), with this test's own client on the GCS link subscribed to
    ``watch``: fly-scenario's stdout, the report it printed as JSON, what the client received,
    the SITL log."""
    from gcs_tools.client import Vehicle
    from gcs_tools.link import instance_url
    from tests.e2e.launch import sitl_process

    flight = None
    with sitl_process(n, tmp_path, "--lockstep", "--wait-gcs", "--scenario", scenario) as proc:
        try:
            with Vehicle.connect(instance_url(n, "gcs", "udpout"), timeout_s=90) as watcher, \
                    watcher.subscribe(list(watch)) as sub:
                flight = subprocess.Popen(
                    [sys.executable, "-m", "gcs_tools", "-I", str(n), "--timeout", "90",
                     "fly-scenario", scenario, "--json", *fly_args], stdout=subprocess.PIPE,
                    stderr=subprocess.PIPE, text=True)
                out, err = flight.communicate(timeout=400)
                assert flight.returncode == 0, f"{out}\n{err}\n{log_tail(proc.log_path)}"
                msgs = sub.drain()
        finally:
            if flight is not None and flight.poll() is None:
                flight.kill()
    report = json.loads(out.strip().splitlines()[-1])
    return out, report, msgs, proc.log_path.read_text()


def test_fly_scenario_flies_the_2018_paper_from_t0_at_its_control_rate(tmp_path):
    """The 2018 paper's scenario through the full stack, as the README says to run it:
    ``heli-sitl --lockstep --wait-gcs --scenario cja2018_flapping`` then ``heli-gcs fly-scenario
    cja2018_flapping`` (with the pymavlink the project installs). The scenario starts at t = 0
    from its initial state, in flight (no takeoff: the first altitude is 0, the first roll the
    file's 0.1 rad), its 10 s flown on the streamed reference and recorded at 1 kHz; the report
    is per channel with units and shows the paper's claims (error/bound ratios below 1, the
    flapping inside its 0.3 rad bound); both processes ran at 1000 Hz."""
    n = free_instance(97)
    out, rep, msgs, log = _experiment(n, tmp_path, "cja2018_flapping",
                                      watch=["ATTITUDE", "LOCAL_POSITION_NED",
                                             "NAMED_VALUE_FLOAT"])
    assert "from t = 0 (the scenario's clock, reference and bounds together)" in out, out
    assert (rep["clock"], rep["instants"], rep["period_us"], rep["missing"]) == (
        "experiment", 10000, 1000, {}), rep
    # per channel, with units: margins of both flapping bounds, held; ratios below 1
    margins = {m["name"]: m for m in rep["margins"]}
    assert set(margins) == {"flap_a_rad", "flap_b_rad"}
    assert all(m["unit"] == "rad" and m["value"] > 0 and m["violated_s"] == 0
               for m in margins.values()), margins
    assert "margin flap_a_rad min +0." in out and " rad at t = " in out
    ratios = {r["name"]: r["value"] for r in rep["ppf_ratios"]}
    assert set(ratios) == {"z", "phi", "theta", "psi"} and 0.8 < ratios["z"] < 1.0, ratios
    peaks = {p["name"]: p["value"] for p in rep["flapping_peaks"]}
    assert max(peaks.values()) < FLAP_BOUND_RAD, peaks
    tracking = {t["name"]: t["unit"] for t in rep["tracking"]}
    assert tracking == {"pos_d_m": "m", "phi_rad": "rad", "theta_rad": "rad", "psi_rad": "rad"}
    # the ground's view: the flight starts at t = 0 from the scenario's initial state
    first = min((m for m in msgs if m.get_type() == "ATTITUDE"), key=lambda m: m.time_boot_ms)
    assert first.time_boot_ms == 0 and first.roll == pytest.approx(0.1, abs=1e-6)
    pos0 = min((m for m in msgs if m.get_type() == "LOCAL_POSITION_NED"),
               key=lambda m: m.time_boot_ms)
    assert pos0.time_boot_ms == 0 and pos0.z == 0.0

    # at the scenario's rate: said by both processes, reported in flight, and kept
    assert "control 1000 Hz (1000 us)" in log
    assert re.search(r"autopilot: flapping_attitude, controller ppc_nn at 1000 Hz", log), log
    ctl_hz = {v.value for v in msgs if v.get_type() == "NAMED_VALUE_FLOAT"
              and v.name.rstrip("\x00") == "CTL_HZ"}
    assert ctl_hz == {1000.0}, ctl_hz
    steps, sim_s = re.search(r"plant summary: (\d+) steps, sim ([\d.]+) s", log).groups()
    assert int(steps) == pytest.approx(1000 * float(sim_s), abs=1)
    assert re.search(r"autopilot: loop: \d+ ticks at 1000 Hz", log), log


def test_fly_scenario_flies_the_cave_from_t0(tmp_path):
    """The 2023 cave the same way (``heli-sitl --lockstep --wait-gcs --scenario ma2023_cave``,
    ``heli-gcs fly-scenario ma2023_cave --duration 28 --record F``: past the ceiling at 25 s,
    every control period written to F): from t = 0,
    no takeoff and no join (the first position is the scenario's P(0)), recorded every 4 ms;
    the report gives the margin of each constrained channel in its unit (X, left free by
    +-1e4 m, has none), all held, the Z margin under the ceiling the in-process loop's; this
    test's client on the GCS link sees every constrained channel inside its bounds."""
    from sitl_plant.figures import run_paper

    n = free_instance(98)
    record = tmp_path / "cave.npz"
    out, rep, msgs, _log = _experiment(n, tmp_path, "ma2023_cave", "--duration", "28",
                                       "--record", str(record),
                                       watch=["HELI_SAFETY_STATE", "LOCAL_POSITION_NED"])
    assert (rep["clock"], rep["instants"], rep["period_us"], rep["missing"]) == (
        "experiment", 7000, 4000, {}), rep
    margins = {m["name"]: m for m in rep["margins"]}
    assert set(margins) == {"pos_e_m", "pos_d_m", "phi_rad", "theta_rad", "psi_rad",
                            "flap_a_rad", "flap_b_rad"}
    assert all(m["unit"] == m["name"].rsplit("_", 1)[1] for m in margins.values())
    assert all(m["value"] > 0 and m["violated_s"] == 0 for m in margins.values()), margins
    in_process = run_paper("2023", 28.0, only=("proposed",))["proposed"]
    z = in_process.constraint_margins()["pos_d_m"]
    assert margins["pos_d_m"]["value"] == pytest.approx(z["min_margin"], abs=0.01)
    assert margins["pos_d_m"]["at_s"] == pytest.approx(z["at_s"], abs=0.004)
    assert "margin pos_d_m    min +1.1" in out and " m at t = 25." in out, out
    positions = sorted((m for m in msgs if m.get_type() == "LOCAL_POSITION_NED"),
                       key=lambda m: m.time_boot_ms)
    assert positions[0].time_boot_ms == 0
    assert [positions[0].x, positions[0].y, positions[0].z] == pytest.approx([0.0, 0.5, -9.5])
    safety = [m for m in msgs if m.get_type() == "HELI_SAFETY_STATE"]
    worst = np.nanmin(np.array([m.margin for m in safety], dtype=float), axis=0)
    assert len(safety) > 250 and (worst > 0).all(), worst  # 28 s at 10 Hz
    with np.load(record) as z:  # every control period, the vehicle's own margins among them
        np.testing.assert_array_equal(z["t_us"], np.arange(7000) * 4000)
        assert np.nanmin(z["margin_pos_d_m"]) == pytest.approx(margins["pos_d_m"]["value"])

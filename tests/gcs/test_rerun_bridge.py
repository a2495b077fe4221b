"""The Rerun bridge: real dialect messages (packed by a vehicle's codec, parsed by a ground
codec, so sysid/compid are real) from a short synthetic two-vehicle flight, logged to an
``.rrd`` file and read back with ``rerun.chunk.RrdReader``; a bridge killed with SIGKILL leaves
a readable file. Spawning a viewer is not tested (no display here)."""

from __future__ import annotations

import math
import select
import signal
import subprocess
import sys
import textwrap
from collections import defaultdict
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

from autopilot.mavlink.codec import dialect as d, make_codec
from autopilot.mavlink.modes import Mode, custom_mode
from gcs_tools.rerun_bridge import OPEN_AXIS_HALF_M, RerunBridge, open_recording

NAN = math.nan
RERUN_BIN = Path(sys.executable).with_name("rerun")
LONG_TEXT = "Pre-arm check failed: the reference trajectory leaves the corridor at wp 2"
SAFE_LO, SAFE_HI = [-5.0, NAN, -12.0], [15.0, NAN, -2.0]  # vehicle 2's N and D bounds


def _wire(vehicle_codec, msgs) -> list:
    """Pack with the vehicle's codec, parse as the ground station would."""
    ground = make_codec(255, 190)
    return [m for msg in msgs for m in ground.parse_buffer(msg.pack(vehicle_codec)) or ()]


def _flight(sysid: int, identity: str, duration_s: float = 3.0) -> list:
    """Messages of a short flight at the default rates: disarmed in HOLD, armed and in
    MISSION at 1 s, a STATUSTEXT at 1.5 s. Vehicle 1 flies the 2018 controller
    (HELI_PPF_STATE), vehicle 2 the 2023 one (HELI_SAFETY_STATE with N and D bounds)."""
    c = make_codec(sysid, 1)
    ap = d.MAV_AUTOPILOT_ARDUPILOTMEGA if identity == "ardupilot" else d.MAV_AUTOPILOT_GENERIC
    out = []
    for k in range(int(duration_s * 20)):
        t_ms = 50 * k
        t = t_ms / 1000.0
        yaw = 0.2 * t
        out.append(c.attitude_encode(t_ms, 0.01, -0.02, yaw, 0.0, 0.0, 0.2))
        out.append(c.attitude_quaternion_encode(t_ms, math.cos(yaw / 2), 0.0, 0.0,
                                                math.sin(yaw / 2), 0.0, 0.0, 0.2))
        out.append(c.local_position_ned_encode(t_ms, 10.0 * sysid + t, 2.0 * t, -t,
                                               1.0, 2.0, -1.0))
        if k % 20 == 0:  # untimed: takes the time of the position just sent
            airborne = t >= 1.0
            mode = Mode.MISSION if airborne else Mode.HOLD
            base = d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
                d.MAV_MODE_FLAG_SAFETY_ARMED if airborne else 0)
            out.append(c.heartbeat_encode(d.MAV_TYPE_HELICOPTER, ap, base,
                                          custom_mode(mode, identity), d.MAV_STATE_ACTIVE))
            out.append(c.named_value_float_encode(t_ms, b"CTL_HZ", 200.0 - k / 20))
        if k % 2 == 0:
            t_us = t_ms * 1000
            out.append(c.position_target_local_ned_encode(
                t_ms, d.MAV_FRAME_LOCAL_NED, 0, 10.0 * sysid + t + 0.5, 2.0 * t, -t - 0.5,
                0, 0, 0, 0, 0, 0, yaw, 0))
            out.append(c.heli_rotor_state_encode(t_us, 0.01 * t, -0.01 * t, [1.0, 2.0, 3.0, t]))
            out.append(c.heli_dist_estimate_encode(t_us, d.HELI_DIST_LOOP_TRANSLATION,
                                                   [0.1, NAN, -0.1], [NAN] * 3))
            if sysid == 1:
                out.append(c.heli_ppf_state_encode(t_us, [0.1, 0.01, 0.02, 0.03],
                                                   [1.0 - 0.1 * t, 0.2, 0.2, 0.3],
                                                   [0.001, 0.002], [0.05, 0.06], [1.0, 2.0, 3.0]))
            else:
                out.append(c.heli_safety_state_encode(
                    t_us, [10.0 * sysid + t, 2.0 * t, -t, 0, 0, yaw, 0, 0],
                    SAFE_LO + [NAN] * 5, SAFE_HI + [NAN] * 5,
                    [5.0, NAN, 1.0] + [NAN] * 5, [3, 0, 3, 0, 0, 0, 0, 0]))
        if k == 30:
            out.append(c.statustext_encode(d.MAV_SEVERITY_WARNING, b"Takeoff started", 0, 0))
            text = LONG_TEXT.encode()
            out += [c.statustext_encode(d.MAV_SEVERITY_ERROR, text[i:i + 50], 7, i // 50)
                    for i in range(0, len(text), 50)]
    return _wire(c, out)


def _interleave(*flights) -> list:
    out = []
    for msgs in zip(*flights):
        out += msgs
    return out


def _read(path: Path) -> dict[str, list[pa.RecordBatch]]:
    chunks = defaultdict(list)
    for c in RrdReader(path).stream():
        chunks[c.entity_path].append(c.to_record_batch())
    return chunks


def _column(chunks, entity: str, column: str) -> tuple[np.ndarray, list]:
    """(sim_time [ns], values) of one component column of an entity, in time order."""
    t, vals = [], []
    for b in chunks[entity]:
        if column in b.schema.names and "sim_time" in b.schema.names:
            t += b.column("sim_time").cast(pa.int64()).to_pylist()
            vals += b.column(column).to_pylist()
    order = np.argsort(t, kind="stable")
    return np.asarray(t)[order], [vals[i] for i in order]


def _blueprint_origins(path: Path) -> list[set[str]]:
    reader = RrdReader(path)
    out = []
    for store in reader.blueprints():
        origins = set()
        for c in reader.stream(store=store):
            b = c.to_record_batch()
            if "ViewBlueprint:space_origin" in b.schema.names:
                origins.update(o for row in b.column("ViewBlueprint:space_origin").to_pylist()
                               for o in row)
        out.append(origins)
    return out


@pytest.fixture(scope="module")
def flight_rrd(tmp_path_factory):
    """Two vehicles' flight through the bridge, plus a GCS heartbeat, an unknown message type,
    a malformed message and undecodable bytes; the file and the bridge."""
    path = tmp_path_factory.mktemp("rrd") / "flight.rrd"
    v1, v2 = _flight(1, "px4"), _flight(2, "ardupilot")
    rec = open_recording(save=path, recording_id="bridge-test", sysids=[1])
    bridge = RerunBridge(rec, flush_interval_s=0.05, sysids=[1])
    gcs = make_codec(255, 190)
    strays = _wire(gcs, [gcs.heartbeat_encode(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0, 0)])
    strays += _wire(make_codec(1, 1), [make_codec(1, 1).param_value_encode(b"X", 1.0, 9, 1, 0)])
    bad = _wire(make_codec(1, 1), [make_codec(1, 1).local_position_ned_encode(
        999_000, 1, 2, 3, 0, 0, 0)])[0]
    bad.x = "not a number"
    corrupt = bytearray(make_codec(1, 1).attitude_encode(1, 0, 0, 0, 0, 0, 0).pack(gcs))
    corrupt[12] ^= 0xFF  # a payload byte: the CRC no longer matches
    strays += [bad] + make_codec(255, 190).parse_buffer(bytes(corrupt))
    for msg in _interleave(v1, v2)[:100] + strays + _interleave(v1, v2)[100:]:
        bridge.handle(msg)
    bridge.set_mission(1, [[0, 0, -5], [20, 0, -5], [20, 20, -5]])
    bridge.close()
    rec.disconnect()
    return path, bridge, {1: v1, 2: v2}


def test_both_vehicles_positions_and_sim_time_round_trip(flight_rrd):
    path, _, sent = flight_rrd
    chunks = _read(path)
    for sysid in (1, 2):
        lpn = [m for m in sent[sysid] if m.get_type() == "LOCAL_POSITION_NED"]
        expect_t = np.array([m.time_boot_ms * 1_000_000 for m in lpn])
        for axis, field in (("n", "x"), ("e", "y"), ("d", "z")):
            t, vals = _column(chunks, f"/vehicle{sysid}/position/{axis}/value", "Scalars:scalars")
            np.testing.assert_array_equal(t, expect_t)
            np.testing.assert_allclose([v[0] for v in vals], [getattr(m, field) for m in lpn],
                                       rtol=1e-7)
        # the pose: translation from LOCAL_POSITION_NED, quaternion reordered to x, y, z, w
        t, trans = _column(chunks, f"/vehicle{sysid}/world/heli", "Transform3D:translation")
        _, quat = _column(chunks, f"/vehicle{sysid}/world/heli", "Transform3D:quaternion")
        last = lpn[-1]
        aq = [m for m in sent[sysid] if m.get_type() == "ATTITUDE_QUATERNION"][-1]
        assert t[-1] == last.time_boot_ms * 1_000_000
        np.testing.assert_allclose(trans[-1][0], [last.x, last.y, last.z], rtol=1e-6)
        np.testing.assert_allclose(quat[-1][0], [aq.q2, aq.q3, aq.q4, aq.q1], atol=1e-6)


def test_dialect_channels_are_logged_on_time_usec(flight_rrd):
    path, _, sent = flight_rrd
    chunks = _read(path)
    rotor = [m for m in sent[1] if m.get_type() == "HELI_ROTOR_STATE"]
    t, vals = _column(chunks, "/vehicle1/inputs/u3", "Scalars:scalars")
    np.testing.assert_array_equal(t, [m.time_usec * 1000 for m in rotor])
    np.testing.assert_allclose([v[0] for v in vals], [m.actuator[3] for m in rotor], rtol=1e-7)
    ppf = [m for m in sent[1] if m.get_type() == "HELI_PPF_STATE"]
    _, lo = _column(chunks, "/vehicle1/errors/z/bound_lo", "Scalars:scalars")
    np.testing.assert_allclose([v[0] for v in lo], [-m.bound[0] for m in ppf], rtol=1e-7)
    # an always-NaN component (the 2018 layout's unused east disturbance) makes no series
    assert "/vehicle1/disturbance/translation/n" in chunks
    assert "/vehicle1/disturbance/translation/e" not in chunks
    assert "/vehicle2/position/e/lower" not in chunks
    _, upper = _column(chunks, "/vehicle2/position/d/upper", "Scalars:scalars")
    assert upper and all(v[0] == SAFE_HI[2] for v in upper)


def test_corridor_boxes_span_the_position_bounds(flight_rrd):
    path, _, sent = flight_rrd
    chunks = _read(path)
    assert "/vehicle1/world/corridor" not in chunks or not _column(
        chunks, "/vehicle1/world/corridor", "Boxes3D:centers")[1]
    t, centers = _column(chunks, "/vehicle2/world/corridor", "Boxes3D:centers")
    _, halves = _column(chunks, "/vehicle2/world/corridor", "Boxes3D:half_sizes")
    safety = [m for m in sent[2] if m.get_type() == "HELI_SAFETY_STATE"]
    np.testing.assert_array_equal(t, [m.time_usec * 1000 for m in safety])
    center, half = np.array(centers[-1][0]), np.array(halves[-1][0])
    lo, hi = center - half, center + half
    np.testing.assert_allclose(lo[[0, 2]], [SAFE_LO[0], SAFE_LO[2]], rtol=1e-6)
    np.testing.assert_allclose(hi[[0, 2]], [SAFE_HI[0], SAFE_HI[2]], rtol=1e-6)
    east = [m for m in sent[2] if m.get_type() == "LOCAL_POSITION_NED"
            and m.time_boot_ms * 1000 <= safety[-1].time_usec][-1].y
    assert half[1] == pytest.approx(OPEN_AXIS_HALF_M) and center[1] == pytest.approx(east)


def test_mode_changes_arming_and_statustext_are_text_logs(flight_rrd):
    path, _, _ = flight_rrd
    chunks = _read(path)
    for sysid in (1, 2):  # vehicle 2 speaks ArduCopter mode numbers
        t, texts = _column(chunks, f"/vehicle{sysid}/log", "TextLog:text")
        _, levels = _column(chunks, f"/vehicle{sysid}/log", "TextLog:level")
        log = {txt[0]: (ti, lvl[0]) for ti, txt, lvl in zip(t, texts, levels)}
        assert log["mode HOLD"][0] == 0
        assert log["mode MISSION"][0] == log["armed"][0] == 1_000_000_000
        assert "disarmed" in log
        # STATUSTEXT carries no time: it takes the vehicle's latest (1.5 s)
        assert log["Takeoff started"] == (1_500_000_000, "WARN")
        assert log[LONG_TEXT] == (1_500_000_000, "ERROR")  # reassembled from its chunks


def test_blueprint_is_stored_and_resent_for_a_new_vehicle(flight_rrd):
    path, _, _ = flight_rrd
    origins = _blueprint_origins(path)
    assert any("/vehicle1/world" in o and "/vehicle2/world" not in o for o in origins)
    both = [o for o in origins if {"/vehicle1/world", "/vehicle2/world"} <= o]
    assert both and {"/vehicle2/position/n", "/vehicle2/errors/z", "/vehicle2/log"} <= both[0]


def test_stray_malformed_and_unknown_messages_are_counted_not_logged(flight_rrd):
    path, bridge, _ = flight_rrd
    chunks = _read(path)
    assert bridge.errors == 2, bridge.last_error  # the bad field and the bad CRC
    assert bridge.ignored == 2  # the GCS's heartbeat and PARAM_VALUE
    assert not any(p.startswith("/vehicle255") for p in chunks)
    t, _ = _column(chunks, "/vehicle1/position/n/value", "Scalars:scalars")
    assert 999_000_000_000 not in t


def test_mission_is_shown_and_the_file_verifies(flight_rrd):
    path, _, _ = flight_rrd
    _, pts = _column(_read(path), "/vehicle1/world/mission", "Points3D:positions")
    np.testing.assert_allclose(pts[-1], [[0, 0, -5], [20, 0, -5], [20, 20, -5]])
    if not RERUN_BIN.exists():
        pytest.skip(f"no rerun binary at {RERUN_BIN}")
    res = subprocess.run([str(RERUN_BIN), "rrd", "verify", str(path)], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]


def test_open_recording_needs_a_sink():
    with pytest.raises(ValueError, match="needs a sink"):
        open_recording()


_KILLED_CHILD = textwrap.dedent("""
    import sys, time
    from autopilot.mavlink.codec import make_codec
    from gcs_tools.rerun_bridge import RerunBridge, open_recording
    c, ground = make_codec(3, 1), make_codec(255, 190)
    rec = open_recording(save=sys.argv[1], sysids=[3])
    bridge = RerunBridge(rec, flush_interval_s=60.0, sysids=[3])
    for k in range(100):
        for m in ground.parse_buffer(c.local_position_ned_encode(
                10 * k, 0.5 * k, 0.0, -1.0, 0, 0, 0).pack(c)):
            bridge.handle(m)
    bridge.flush()
    print("flushed", flush=True)
    time.sleep(120)
""")


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # expected after a kill
def test_file_is_readable_after_sigkill(tmp_path):
    path = tmp_path / "killed.rrd"
    proc = subprocess.Popen([sys.executable, "-c", _KILLED_CHILD, str(path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=Path(__file__).resolve().parents[2])
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 120)
        assert ready and proc.stdout.readline().strip() == "flushed", proc.stderr.read()
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    assert proc.returncode == -signal.SIGKILL
    t, vals = _column(_read(path), "/vehicle3/position/n/value", "Scalars:scalars")
    np.testing.assert_array_equal(t, np.arange(100) * 10_000_000)
    np.testing.assert_allclose([v[0] for v in vals], 0.5 * np.arange(100))
    assert RrdReader(path).blueprints()
    if RERUN_BIN.exists():  # no footer after a kill: verify the contents only
        res = subprocess.run([str(RERUN_BIN), "rrd", "verify", "--check-footers=false",
                              str(path)], capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stderr[-2000:]

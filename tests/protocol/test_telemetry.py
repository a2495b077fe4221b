"""Telemetry builders through the real codec: HEARTBEAT per identity, SYS_STATUS bits,
EXTENDED_SYS_STATE landed states, positions in MAVLink units, AUTOPILOT_VERSION, the answers
(PING, TIMESYNC, MAVFTP NAK) and the dialect diagnostics from the real controllers' keys."""

import math

import numpy as np
import pytest

from autopilot.control.base import Bounds, Reference, VehicleState
from autopilot.mavlink.modes import Mode, mode_from_custom
from autopilot.mavlink.codec import dialect as d
from autopilot.protocol import telemetry as tm
from autopilot.snapshot import GeoOrigin, Snapshot
from protocol_link import link, make_link  # noqa: F401  (fixtures)

ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)


def state(pos=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0), flap=(0.0, 0.0)):
    return VehicleState(np.array(pos, float), np.array(vel, float), np.array(euler, float),
                        np.array([0.01, -0.02, 0.03]), np.array(flap, float))


def snap(**kw):
    base = dict(t_us=12_345_678, state=state(), armed=False, mode=Mode.HOLD,
                landed_state=d.MAV_LANDED_STATE_ON_GROUND, origin=ORIGIN, home_ned_m=np.zeros(3))
    base.update(kw)
    return Snapshot(**base)


def wire(link, msg):
    """What a GCS decodes of ``msg``."""
    link.send(msg)
    (m,) = link.take()
    return m


@pytest.mark.parametrize("identity, autopilot, layout", [
    ("generic", d.MAV_AUTOPILOT_GENERIC, "px4"),
    ("px4", d.MAV_AUTOPILOT_PX4, "px4"),
    ("ardupilot", d.MAV_AUTOPILOT_ARDUPILOTMEGA, "ardupilot"),
])
@pytest.mark.parametrize("mode", [Mode.HOLD, Mode.RTL, Mode.MISSION, Mode.LAND])
def test_heartbeat_fields_per_identity(link, identity, autopilot, layout, mode):
    ctx = tm.TelemetryContext(identity=identity)
    ground = wire(link, tm.heartbeat(snap(mode=mode), ctx))
    assert ground.type == d.MAV_TYPE_HELICOPTER and ground.autopilot == autopilot
    assert ground.base_mode == d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert ground.system_status == d.MAV_STATE_STANDBY and ground.mavlink_version == 3
    assert mode_from_custom(ground.custom_mode, layout) is mode
    flying = wire(link, tm.heartbeat(snap(mode=mode, armed=True), ctx))
    assert flying.base_mode == (d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                                | d.MAV_MODE_FLAG_SAFETY_ARMED)
    assert flying.system_status == d.MAV_STATE_ACTIVE
    assert flying.get_srcComponent() == 1


def test_heartbeat_custom_mode_values():
    g, a = tm.TelemetryContext("generic"), tm.TelemetryContext("ardupilot")
    assert tm.heartbeat(snap(mode=Mode.MISSION), g).custom_mode == (4 << 16) | (4 << 24)
    assert tm.heartbeat(snap(mode=Mode.RTL), a).custom_mode == 6
    with pytest.raises(ValueError):
        tm.TelemetryContext("inav")


SENSORS = (d.MAV_SYS_STATUS_SENSOR_3D_GYRO | d.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | d.MAV_SYS_STATUS_SENSOR_3D_MAG | d.MAV_SYS_STATUS_SENSOR_GPS)
PREARM, FENCE = d.MAV_SYS_STATUS_PREARM_CHECK, d.MAV_SYS_STATUS_GEOFENCE


def test_sys_status_bits_when_healthy_and_armable(link):
    m = wire(link, tm.sys_status(snap(), tm.TelemetryContext()))
    for field in ("onboard_control_sensors_present", "onboard_control_sensors_enabled",
                  "onboard_control_sensors_health"):
        assert getattr(m, field) & (SENSORS | PREARM) == SENSORS | PREARM, field
    assert m.onboard_control_sensors_health & FENCE  # healthy unless breached, even unfenced
    assert not m.onboard_control_sensors_present & FENCE
    assert m.voltage_battery == 24000 and m.battery_remaining == 100


def test_sys_status_prearm_problem_clears_prearm_health_only(link):
    m = wire(link, tm.sys_status(snap(prearm_problems=("no GPS fix",)), tm.TelemetryContext()))
    assert m.onboard_control_sensors_present & PREARM
    assert not m.onboard_control_sensors_health & PREARM
    assert m.onboard_control_sensors_health & SENSORS == SENSORS


def test_sys_status_without_state_reports_sensors_unhealthy(link):
    m = wire(link, tm.sys_status(snap(state=None), tm.TelemetryContext()))
    assert m.onboard_control_sensors_present & SENSORS == SENSORS
    assert m.onboard_control_sensors_health & SENSORS == 0


def test_sys_status_geofence_bits(link):
    fenced = tm.TelemetryContext(fence_enabled=True)
    m = wire(link, tm.sys_status(snap(), fenced))
    assert m.onboard_control_sensors_present & FENCE and m.onboard_control_sensors_enabled & FENCE
    assert m.onboard_control_sensors_health & FENCE
    breached = tm.TelemetryContext(fence_enabled=True, fence_breached=True)
    assert not wire(link, tm.sys_status(snap(), breached)).onboard_control_sensors_health & FENCE


@pytest.mark.parametrize("landed", [d.MAV_LANDED_STATE_ON_GROUND, d.MAV_LANDED_STATE_IN_AIR,
                                    d.MAV_LANDED_STATE_TAKEOFF, d.MAV_LANDED_STATE_LANDING,
                                    d.MAV_LANDED_STATE_UNDEFINED])
def test_extended_sys_state_landed_states(link, landed):
    m = wire(link, tm.extended_sys_state(snap(landed_state=landed), tm.TelemetryContext()))
    assert m.landed_state == landed and m.vtol_state == d.MAV_VTOL_STATE_UNDEFINED


def test_autopilot_version_capabilities_and_uid(link):
    m = wire(link, tm.autopilot_version(None, tm.TelemetryContext(sysid=3)))
    for cap in ("MISSION_INT", "COMMAND_INT", "PARAM_FLOAT", "MAVLINK2", "MISSION_FENCE",
                "SET_POSITION_TARGET_LOCAL_NED", "SET_ATTITUDE_TARGET"):
        assert m.capabilities & getattr(d, f"MAV_PROTOCOL_CAPABILITY_{cap}"), cap
    both = (d.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
            | d.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)
    assert bin(m.capabilities & both).count("1") == 1
    assert m.uid != 0
    assert m.uid == wire(link, tm.autopilot_version(None, tm.TelemetryContext(sysid=3))).uid
    assert m.uid != wire(link, tm.autopilot_version(None, tm.TelemetryContext(sysid=4))).uid


def test_positions_in_mavlink_units(link):
    s = snap(state=state(pos=(11.1, -22.2, -30.0), vel=(1.0, -2.0, -0.5),
                         euler=(0.1, -0.2, -math.pi / 2)), home_ned_m=np.array([0.0, 0.0, -2.0]))
    ctx = tm.TelemetryContext()
    g = wire(link, tm.global_position_int(s, ctx))
    assert g.time_boot_ms == 12345
    assert g.relative_alt == 28000 and g.alt == 518000  # 30 m up, home 2 m up
    assert (g.vx, g.vy, g.vz) == (100, -200, -50) and g.hdg == 27000
    assert g.lat == pytest.approx(ORIGIN.lat_deg * 1e7 + 11.1 / 6378137 * 180 / math.pi * 1e7,
                                  abs=1)
    lp = wire(link, tm.local_position_ned(s, ctx))
    assert (lp.x, lp.y, lp.z) == pytest.approx((11.1, -22.2, -30.0), abs=1e-5)
    att = wire(link, tm.attitude(s, ctx))
    assert (att.roll, att.pitch, att.yaw) == pytest.approx((0.1, -0.2, -math.pi / 2), abs=1e-6)
    q = wire(link, tm.attitude_quaternion(s, ctx))
    assert q.q1 ** 2 + q.q2 ** 2 + q.q3 ** 2 + q.q4 ** 2 == pytest.approx(1.0, abs=1e-6)
    gps = wire(link, tm.gps_raw_int(s, ctx))
    assert gps.fix_type == d.GPS_FIX_TYPE_3D_FIX and gps.satellites_visible >= 6
    assert gps.lat == g.lat and gps.time_usec == 12_345_678
    hud = wire(link, tm.vfr_hud(s, ctx))
    assert hud.heading == 270 and hud.climb == pytest.approx(0.5)
    home = wire(link, tm.home_position(s, ctx))
    assert home.altitude == 490000 and home.z == pytest.approx(-2.0)


def test_state_builders_wait_for_the_first_state():
    s, ctx = snap(state=None), tm.TelemetryContext()
    for mid in (d.MAVLINK_MSG_ID_ATTITUDE, d.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                d.MAVLINK_MSG_ID_GPS_RAW_INT, d.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
                d.MAVLINK_MSG_ID_HELI_PPF_STATE):
        assert tm.build(mid, s, ctx) == []
    assert len(tm.build(d.MAVLINK_MSG_ID_HEARTBEAT, s, ctx)) == 1
    assert tm.build(99999, s, ctx) == []


def test_every_builder_packs_through_the_codec(link):
    ref = Reference(np.array([1.0, 2.0, -10.0]), np.zeros(3), np.zeros(3),
                    np.array([0, 0, 0.5]), np.zeros(3), np.zeros(3))
    s = snap(reference=ref, mission_seq=2, mission_total=4,
             mission_state=d.MISSION_STATE_ACTIVE, mode=Mode.MISSION)
    ctx = tm.TelemetryContext(epoch_at_boot_us=1_700_000_000_000_000)
    for mid in tm.BUILDERS:
        for msg in tm.build(mid, s, ctx):
            assert wire(link, msg).get_msgId() == mid
    assert wire(link, tm.system_time(s, ctx)).time_unix_usec == 1_700_000_000_000_000 + s.t_us
    mc = wire(link, tm.mission_current(s, ctx))
    assert (mc.seq, mc.total, mc.mission_state, mc.mission_mode) == (2, 4, 3, 1)
    pt = wire(link, tm.position_target_local_ned(s, ctx))
    assert (pt.x, pt.z, pt.yaw, pt.type_mask) == pytest.approx((1.0, -10.0, 0.5, 0))


def test_available_and_current_modes(link):
    ctx = tm.TelemetryContext()
    modes = tm.available_modes(ctx)
    assert [m.mode_index for m in modes] == list(range(1, len(ctx.modes) + 1))
    assert all(m.number_modes == len(ctx.modes) for m in modes)
    assert {m.standard_mode for m in modes} >= {d.MAV_STANDARD_MODE_POSITION_HOLD,
                                                d.MAV_STANDARD_MODE_MISSION,
                                                d.MAV_STANDARD_MODE_LAND}
    offboard = [wire(link, m) for m in modes if m.standard_mode == 0]
    assert offboard[0].mode_name == "OFFBOARD"
    assert len(tm.build(d.MAVLINK_MSG_ID_AVAILABLE_MODES, snap(), ctx, [2.0])) == 1
    cm = wire(link, tm.current_mode(snap(mode=Mode.LAND), ctx))
    assert cm.standard_mode == d.MAV_STANDARD_MODE_LAND and cm.custom_mode == (4 << 16) | (6 << 24)


def test_ping_and_timesync_answers(link):
    ping = link.encode("ping", 5_000_000, 7, 0, 0)
    reply = wire(link, tm.ping_reply(ping))
    assert (reply.time_usec, reply.seq, reply.target_system, reply.target_component) == (
        5_000_000, 7, 245, 190)
    assert tm.ping_reply(link.encode("ping", 1, 1, 1, 1)) is None  # a reply, not a request
    ts = wire(link, tm.timesync_reply(link.encode("timesync", 0, 123456789), 42_000))
    assert (ts.tc1, ts.ts1) == (42_000, 123456789)
    assert tm.timesync_reply(link.encode("timesync", 5, 1), 42_000) is None


def test_mavftp_request_gets_a_file_not_found_nak(link):
    payload = [0] * 251
    payload[0:2] = [9, 0]  # seq 9
    payload[3] = 3  # OpenFileRO
    req = link.encode("file_transfer_protocol", 0, 1, 1, payload)
    nak = wire(link, tm.ftp_nak(req, sysid=1))
    p = bytes(nak.payload)
    assert int.from_bytes(p[0:2], "little") == 10
    assert p[3] == tm.FTP_OPCODE_NAK and p[5] == 3 and p[4] == 1
    assert p[12] == tm.FTP_ERR_FILE_NOT_FOUND
    assert (nak.target_system, nak.target_component) == (245, 190)
    assert tm.ftp_nak(link.encode("file_transfer_protocol", 0, 2, 1, payload), sysid=1) is None


def test_long_statustext_is_chunked():
    parts = tm.statustext("x" * 120, d.MAV_SEVERITY_WARNING)
    assert len(parts) == 3 and len({p.id for p in parts}) == 1 and parts[0].id != 0
    assert [p.chunk_seq for p in parts] == [0, 1, 2]


# -- dialect diagnostics, from the real controllers' Diag -------------------------------------
def _run(name, model, ref):
    from autopilot.control.registry import make_controller
    x = state()
    c = make_controller(name, model)
    c.reset(0.0, x)
    c.update(0.004, x, ref)
    return c.update(0.008, x, ref)


def _ref(bounds=None):
    return Reference(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3),
                     np.zeros(3), bounds)


def test_the_constrained_channels_are_one_table_in_the_dialects_order():
    # the published names (autopilot.mavlink.signals), the dialect's enum, the controller's
    # compiled channel index and the ground viewer's layout agree, channel by channel
    from autopilot.control.safe_sodo import STATE_CHANNELS
    from autopilot.mavlink.codec import dialect as d
    from autopilot.mavlink.signals import BOUND_CHANNELS
    from gcs_tools.rerun_layout import CONSTRAINED_CHANNELS as VIEWER

    enum = d.enums["HELI_CONSTRAINED_STATE"]
    suffixes = [enum[k].name.removeprefix("HELI_CONSTRAINED_") for k in sorted(enum)
                if not enum[k].name.endswith("ENUM_END")]
    spelled = {"POS_N": "pos_n_m", "POS_E": "pos_e_m", "POS_D": "pos_d_m", "ROLL": "phi_rad",
               "PITCH": "theta_rad", "YAW": "psi_rad", "FLAP_A": "flap_a_rad",
               "FLAP_B": "flap_b_rad"}
    assert [spelled[s] for s in suffixes] == list(BOUND_CHANNELS)
    assert tm.CONSTRAINED_CHANNELS == STATE_CHANNELS == BOUND_CHANNELS
    assert [name for _, _, name in VIEWER] == ["pos_n", "pos_e", "pos_d", "roll", "pitch", "yaw",
                                               "flap_a", "flap_b"]


def test_safety_and_disturbance_messages_from_safe_sodo(link):
    from autopilot.control.safe_sodo import STATE_CHANNELS
    assert tm.CONSTRAINED_CHANNELS == STATE_CHANNELS
    bounds = Bounds(("pos_d_m", "flap_a_rad"), np.array([-5.0, -0.1]), np.array([1.0, 0.1]),
                    np.zeros(2), np.zeros(2))
    ref = _ref(bounds)
    u, diag = _run("safe_sodo", "six_dof", ref)
    s = snap(reference=ref, diag=diag.values)
    ctx = tm.TelemetryContext()
    (safety,) = [wire(link, m) for m in tm.build(d.MAVLINK_MSG_ID_HELI_SAFETY_STATE, s, ctx)]
    assert safety.lower[2] == -5.0 and safety.upper[6] == pytest.approx(0.1)
    assert safety.margin[2] == pytest.approx(1.0) and safety.margin[6] == pytest.approx(0.1)
    assert math.isnan(safety.lower[0]) and math.isnan(safety.margin[0])
    assert safety.spa_case[0] == 0 and safety.spa_case[2] in (1, 2, 3)
    dist = [wire(link, m) for m in tm.build(d.MAVLINK_MSG_ID_HELI_DIST_ESTIMATE, s, ctx)]
    assert [m.loop for m in dist] == [d.HELI_DIST_LOOP_TRANSLATION, d.HELI_DIST_LOOP_ROTATION,
                                      d.HELI_DIST_LOOP_FLAPPING]
    assert all(math.isfinite(v) for v in dist[0].estimate)
    assert tm.build(d.MAVLINK_MSG_ID_HELI_PPF_STATE, s, ctx) == []  # not this controller's


def test_ppf_and_disturbance_messages_from_ppc_nn(link):
    u, diag = _run("ppc_nn", "flapping_attitude", _ref())
    s = snap(diag=diag.values)
    ctx = tm.TelemetryContext()
    (ppf,) = [wire(link, m) for m in tm.build(d.MAVLINK_MSG_ID_HELI_PPF_STATE, s, ctx)]
    assert ppf.bound[0] == pytest.approx(float(diag.values["rho_z_m"]), rel=1e-6)
    assert all(math.isfinite(v) for v in list(ppf.error) + list(ppf.bound) + list(ppf.nn_norm))
    assert all(math.isfinite(v) for v in ppf.blf_margin)
    dist = [wire(link, m) for m in tm.build(d.MAVLINK_MSG_ID_HELI_DIST_ESTIMATE, s, ctx)]
    assert len(dist) == 3 and math.isnan(dist[0].estimate[1])
    assert tm.build(d.MAVLINK_MSG_ID_HELI_SAFETY_STATE, s, ctx) == []
    rotor = wire(link, tm.heli_rotor_state(snap(diag={"actuator_u": np.arange(4.0)}), ctx))
    assert list(rotor.actuator) == [0.0, 1.0, 2.0, 3.0]


def test_constraint_state_of_a_controller_without_spa(link):
    """A vehicle flying with bounds reports HELI_SAFETY_STATE whatever its controller: the
    bounds, the measured state's margins to them, no safe reference (NaN) and SPA case 0; the
    2018 baseline's HELI_PPF_STATE has its errors and desired flapping, no prescribed bounds."""
    bounds = Bounds(("flap_a_rad", "flap_b_rad"), np.array([-0.3, -0.3]), np.array([0.3, 0.3]),
                    np.zeros(2), np.zeros(2))
    ref = _ref(bounds)
    u, diag = _run("backstepping", "flapping_attitude", ref)
    x = state(flap=(0.1, -0.25))
    s = snap(reference=ref, diag=diag.values, state=x)
    ctx = tm.TelemetryContext()
    (safety,) = [wire(link, m) for m in tm.build(d.MAVLINK_MSG_ID_HELI_SAFETY_STATE, s, ctx)]
    assert safety.margin[6] == pytest.approx(0.2, abs=1e-6)  # 0.3 - 0.1
    assert safety.margin[7] == pytest.approx(0.05, abs=1e-6)  # -0.25 - (-0.3)
    assert all(math.isnan(m) for m in safety.margin[:6]) and list(safety.spa_case) == [0] * 8
    assert all(math.isnan(v) for v in safety.safe_ref)
    (ppf,) = [wire(link, m) for m in tm.build(d.MAVLINK_MSG_ID_HELI_PPF_STATE, s, ctx)]
    assert all(math.isnan(v) for v in ppf.bound)
    assert list(ppf.flap_d) == pytest.approx(list(diag.values["flap_d_rad"]), abs=1e-6)
    assert ppf.error[1] == pytest.approx(float(diag.values["err_phi_rad"]), abs=1e-6)

"""Telemetry builders: a ``Snapshot`` in, generated MAVLink message objects out, one small pure
function per message. No codec, no socket: the node packs what these return with its own codec
(sysid N+1, compid 1), so every message here leaves from the autopilot component.

Units are converted here, once each, at the boundary: SI/NED inside, MAVLink's units out (ms,
cm, mm, cm/s, cdeg, 1e7 deg). Every ``time_boot_ms``/``time_usec`` is simulated time
(``Snapshot.t_us``), checklist item 20. A builder that needs the vehicle state returns None
while there is none (before the first HIL frame); a diagnostics builder returns None when the
controller's diagnostics lack the keys it needs (``snapshot.diag`` of another controller).

Choices documented here:

* HEARTBEAT (checklist 3, 4): type HELICOPTER, ``autopilot`` GENERIC / PX4 / ARDUPILOTMEGA by
  the identity option, custom_mode from ``mavlink.modes`` (PX4 layout for generic and
  px4, ArduCopter numbers for ardupilot), base_mode CUSTOM_MODE_ENABLED | SAFETY_ARMED when
  armed, system_status STANDBY on the ground disarmed and ACTIVE armed, CRITICAL while a
  failsafe (other than a constraint warning) is active, as PX4 does.
* SYS_STATUS (checklist 6): gyro, accel, mag, baro and GPS present and enabled; healthy while
  the state arrives and is finite (cleared while the plant link is lost). ``errors_count1``
  carries the active failsafes' bits (``autopilot.failsafe.Flag``: 1 GCS link, 2 offboard,
  4 plant link, 8 plant-loss descent, 16 geofence, 32 constraint, 64 controller). GEOFENCE present/enabled when a fence is loaded, and its
  health bit always set unless breached (MAVProxy reports a breach otherwise). PREARM_CHECK
  present/enabled, healthy when ``prearm_problems`` is empty.
* Battery: the simulator has no battery model, so a plausible constant is reported: a healthy
  6-cell LiPo at 4.0 V per cell (24.0 V), 100 % remaining, current not measured (-1).
* GPS: the simulated truth as a 3D fix with 12 satellites, HDOP/VDOP 0.8, 0.5 m horizontal and
  0.8 m vertical accuracy (no noise is added here; noise belongs in the plant).
* AUTOPILOT_VERSION (checklist 7): MISSION_INT | COMMAND_INT | PARAM_FLOAT | MAVLINK2 |
  SET_POSITION_TARGET_LOCAL_NED | SET_ATTITUDE_TARGET | MISSION_FENCE | PARAM_ENCODE_C_CAST
  (every parameter is REAL32, so byte-wise and C-cast agree; exactly one bit is claimed).
  MISSION_RALLY is not claimed: rally plans are answered UNSUPPORTED. ``uid`` is stable and
  nonzero: ASCII "HELI" in the upper 32 bits, the system id in the lower.
* Dialect diagnostics: HELI_PPF_STATE from the 2018 controllers' keys
  (``autopilot/control/ppc_nn.py``: err_*, rho_*, flap_d_rad, blf_margin_rad, nn_norm_*;
  the backstepping baseline has no rho_*: bounds NaN; ``ppc_nn_sat.py`` adds widen_*, sent in
  the extension field ``bound_widening``, NaN for the others),
  HELI_SAFETY_STATE from the safe tracker's (``safe_sodo.py``: pos_s_ned_m, euler_s_rad,
  flap_s_rad, spa_case_*, margin_<channel>; safe_sodo_sat's predicted_crossing_s into the
  extension field predicted_crossing, NaN otherwise) with bounds from ``snapshot.reference.bounds``,
  and for any controller flying with bounds (margins from the measured state),
  HELI_DIST_ESTIMATE one message per observer loop found (safe_sodo dhat1/2/3 and their
  rates; ppc_nn dhat_vr/pq/ab, laid out as the dialect's HELI_DIST_LOOP says).
  HELI_ROTOR_STATE carries the measured flapping and, when the vehicle puts the applied
  command under ``diag["actuator_u"]`` (model input order), the actuators (NaN otherwise).

``build(message_id, snapshot, ctx)`` is the one entry the node and REQUEST_MESSAGE use; it
returns a list (empty when the message cannot be built now). ``BUILDERS`` lists what can be
streamed.

One file (about 550 lines): one small builder per message over one snapshot, and the one table
(``BUILDERS``) the stream scheduler reads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Iterable

import numpy as np

from ..failsafe import Flag
from ..mavlink.modes import AUTOPILOT_FIELD, IDENTITIES, MODE_TABLE, Mode, ROW, custom_mode
from ..mavlink.codec import dialect as d
from ..mavlink.frames import geodetic_from_ned, unit_quat_from_euler
from ..mavlink.signals import BOUND_CHANNELS
from ..snapshot import Snapshot


CAPABILITIES = (d.MAV_PROTOCOL_CAPABILITY_MISSION_INT | d.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | d.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | d.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | d.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | d.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | d.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | d.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)
FLIGHT_SW_VERSION = (0 << 24) | (1 << 16) | (0 << 8) | d.FIRMWARE_VERSION_TYPE_DEV  # 0.1.0 dev

SENSORS = (d.MAV_SYS_STATUS_SENSOR_3D_GYRO | d.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | d.MAV_SYS_STATUS_SENSOR_3D_MAG | d.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | d.MAV_SYS_STATUS_SENSOR_GPS)

BATTERY_CELLS, BATTERY_CELL_V, BATTERY_REMAINING_PCT = 6, 4.0, 100
GPS_SATELLITES, GPS_DOP, GPS_H_ACC_M, GPS_V_ACC_M = 12, 0.8, 0.5, 0.8

CONSTRAINED_CHANNELS = BOUND_CHANNELS
"""``Bounds.names`` of the dialect's HELI_CONSTRAINED_STATE channels, in array order."""

_CONSTRAINED_INDEX = {ch: i for i, ch in enumerate(CONSTRAINED_CHANNELS)}
ACTUATOR_DIAG_KEY = "actuator_u"
UINT32 = 2 ** 32


@dataclass(frozen=True)
class TelemetryContext:
    """What the builders need besides the snapshot: start-up options and vehicle facts.

    ``epoch_at_boot_us``: Unix time [us] of simulated time zero (0 = unknown, then SYSTEM_TIME
    reports time_unix_usec 0). ``modes``: the modes this vehicle offers (AVAILABLE_MODES).
    """

    identity: str = "generic"
    sysid: int = 1
    epoch_at_boot_us: int = 0
    fence_enabled: bool = False
    fence_breached: bool = False
    load_permille: int = 0
    modes: tuple[Mode, ...] = tuple(r.mode for r in MODE_TABLE)

    def __post_init__(self):
        if self.identity not in IDENTITIES:
            raise ValueError(f"identity {self.identity!r}; expected one of {IDENTITIES}")

    @property
    def layout(self) -> str:
        return "ardupilot" if self.identity == "ardupilot" else "px4"


# -- unit conversions at the boundary, once each -----------------------------------------------
def _ms(t_us: int) -> int:
    return (int(t_us) // 1000) % UINT32


def _clip_int(x: float, lo: int, hi: int, invalid: int | None = None) -> int:
    if not math.isfinite(x):
        return lo if invalid is None else invalid
    return int(min(max(round(x), lo), hi))


def _deg_1e7(deg: float) -> int:
    return _clip_int(deg * 1e7, -(2 ** 31), 2 ** 31 - 1)


def _cdeg_0_36000(rad: float) -> int:
    """Heading [rad] as centidegrees 0..35999; 65535 (MAVLink's "unknown") if not finite."""
    if not math.isfinite(rad):
        return 65535
    return int(round(math.degrees(rad) % 360.0 * 100.0)) % 36000


_F32_MAX = float(np.finfo(np.float32).max)


def _f32(v: float) -> float:
    """``v`` as MAVLink's float32 can carry it: beyond float32's range, +-inf (packing a larger
    finite value raises OverflowError, which must never end the loop)."""
    return math.copysign(math.inf, v) if math.isfinite(v) and abs(v) > _F32_MAX else v


def _f(x) -> float:
    if isinstance(x, (float, int, np.floating, np.integer)):  # the usual diagnostics value
        return _f32(float(x))
    a = np.asarray(x, dtype=float).reshape(-1)
    return _f32(float(a[0])) if a.size else math.nan


def _vec(x, n: int) -> list[float]:
    """``x`` flattened to exactly ``n`` floats (NaN-padded, float32-safe)."""
    v = [_f32(a) for a in np.asarray(x, dtype=float).reshape(-1)[:n].tolist()]
    return v + [math.nan] * (n - len(v))


def _geodetic(snap: Snapshot, ned) -> tuple[float, float, float]:
    o = snap.origin
    lat, lon, alt = geodetic_from_ned(np.asarray(ned, dtype=float), o.lat_deg, o.lon_deg,
                                      o.alt_amsl_m)
    return float(lat), float(lon), float(alt)


# -- identity and status ----------------------------------------------------------------------
def heartbeat(snap: Snapshot, ctx: TelemetryContext):
    base = d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if snap.armed:
        base |= d.MAV_MODE_FLAG_SAFETY_ARMED
    status = d.MAV_STATE_ACTIVE if snap.armed else d.MAV_STATE_STANDBY
    if snap.armed and snap.failsafe_flags & ~Flag.CONSTRAINT:
        status = d.MAV_STATE_CRITICAL  # PX4's way of showing an active failsafe
    return d.MAVLink_heartbeat_message(
        type=d.MAV_TYPE_HELICOPTER, autopilot=AUTOPILOT_FIELD[ctx.identity], base_mode=base,
        custom_mode=custom_mode(snap.mode, ctx.layout), system_status=status,
        mavlink_version=3)


def sys_status(snap: Snapshot, ctx: TelemetryContext):
    healthy_state = (snap.state is not None and snap.state.is_finite()
                     and not snap.failsafe_flags & Flag.HIL_LOSS)
    present = enabled = SENSORS | d.MAV_SYS_STATUS_PREARM_CHECK
    health = SENSORS if healthy_state else 0
    if not snap.prearm_problems:
        health |= d.MAV_SYS_STATUS_PREARM_CHECK
    if ctx.fence_enabled or snap.fence_loaded:
        present |= d.MAV_SYS_STATUS_GEOFENCE
        enabled |= d.MAV_SYS_STATUS_GEOFENCE
    if not (ctx.fence_breached or snap.failsafe_flags & Flag.GEOFENCE):  # set even without a fence: MAVProxy reads a clear bit as breach
        health |= d.MAV_SYS_STATUS_GEOFENCE
    return d.MAVLink_sys_status_message(
        onboard_control_sensors_present=present, onboard_control_sensors_enabled=enabled,
        onboard_control_sensors_health=health, load=_clip_int(ctx.load_permille, 0, 1000),
        voltage_battery=int(BATTERY_CELLS * BATTERY_CELL_V * 1000), current_battery=-1,
        battery_remaining=BATTERY_REMAINING_PCT, drop_rate_comm=0, errors_comm=0,
        errors_count1=int(snap.failsafe_flags) & 0xFFFF, errors_count2=0, errors_count3=0, errors_count4=0)


def autopilot_version(snap: Snapshot | None, ctx: TelemetryContext):
    uid = (0x48454C49 << 32) | (ctx.sysid & 0xFFFFFFFF)  # "HELI" | sysid: stable, nonzero
    return d.MAVLink_autopilot_version_message(
        capabilities=CAPABILITIES, flight_sw_version=FLIGHT_SW_VERSION, middleware_sw_version=0,
        os_sw_version=0, board_version=0, flight_custom_version=[0] * 8,
        middleware_custom_version=[0] * 8, os_custom_version=[0] * 8, vendor_id=0,
        product_id=0, uid=uid, uid2=[0] * 18)


def extended_sys_state(snap: Snapshot, ctx: TelemetryContext):
    return d.MAVLink_extended_sys_state_message(vtol_state=d.MAV_VTOL_STATE_UNDEFINED,
                                                landed_state=int(snap.landed_state))


def battery_status(snap: Snapshot, ctx: TelemetryContext):
    cells = [int(BATTERY_CELL_V * 1000)] * BATTERY_CELLS + [65535] * (10 - BATTERY_CELLS)
    return d.MAVLink_battery_status_message(
        id=0, battery_function=d.MAV_BATTERY_FUNCTION_ALL, type=d.MAV_BATTERY_TYPE_LIPO,
        temperature=32767, voltages=cells, current_battery=-1, current_consumed=-1,
        energy_consumed=-1, battery_remaining=BATTERY_REMAINING_PCT, time_remaining=0,
        charge_state=d.MAV_BATTERY_CHARGE_STATE_OK, voltages_ext=[0] * 4, mode=0,
        fault_bitmask=0)


def system_time(snap: Snapshot, ctx: TelemetryContext):
    unix_us = ctx.epoch_at_boot_us + int(snap.t_us) if ctx.epoch_at_boot_us else 0
    return d.MAVLink_system_time_message(time_unix_usec=unix_us, time_boot_ms=_ms(snap.t_us))


# -- state ------------------------------------------------------------------------------------
def attitude(snap: Snapshot, ctx: TelemetryContext):
    if snap.state is None:
        return None
    e, w = _vec(snap.state.euler_rad, 3), _vec(snap.state.omega_frd_radps, 3)
    return d.MAVLink_attitude_message(time_boot_ms=_ms(snap.t_us), roll=e[0], pitch=e[1],
                                      yaw=e[2], rollspeed=w[0], pitchspeed=w[1], yawspeed=w[2])


def attitude_quaternion(snap: Snapshot, ctx: TelemetryContext):
    if snap.state is None:
        return None
    q = _vec(unit_quat_from_euler(*_vec(snap.state.euler_rad, 3)), 4)
    w = _vec(snap.state.omega_frd_radps, 3)
    return d.MAVLink_attitude_quaternion_message(
        time_boot_ms=_ms(snap.t_us), q1=q[0], q2=q[1], q3=q[2], q4=q[3], rollspeed=w[0],
        pitchspeed=w[1], yawspeed=w[2], repr_offset_q=[1.0, 0.0, 0.0, 0.0])


def local_position_ned(snap: Snapshot, ctx: TelemetryContext):
    if snap.state is None:
        return None
    p, v = _vec(snap.state.pos_ned_m, 3), _vec(snap.state.vel_ned_mps, 3)
    return d.MAVLink_local_position_ned_message(time_boot_ms=_ms(snap.t_us), x=p[0], y=p[1],
                                                z=p[2], vx=v[0], vy=v[1], vz=v[2])


def global_position_int(snap: Snapshot, ctx: TelemetryContext):
    if snap.state is None:
        return None
    p, v = _vec(snap.state.pos_ned_m, 3), _vec(snap.state.vel_ned_mps, 3)
    lat, lon, alt = _geodetic(snap, p)
    rel_m = _f(snap.home_ned_m[2]) - p[2] if np.size(snap.home_ned_m) >= 3 else -p[2]
    i16 = (-32768, 32767)
    return d.MAVLink_global_position_int_message(
        time_boot_ms=_ms(snap.t_us), lat=_deg_1e7(lat), lon=_deg_1e7(lon),
        alt=_clip_int(alt * 1000, -(2 ** 31), 2 ** 31 - 1),
        relative_alt=_clip_int(rel_m * 1000, -(2 ** 31), 2 ** 31 - 1),
        vx=_clip_int(v[0] * 100, *i16), vy=_clip_int(v[1] * 100, *i16),
        vz=_clip_int(v[2] * 100, *i16), hdg=_cdeg_0_36000(_vec(snap.state.euler_rad, 3)[2]))


def gps_raw_int(snap: Snapshot, ctx: TelemetryContext):
    if snap.state is None:
        return None
    p, v = _vec(snap.state.pos_ned_m, 3), _vec(snap.state.vel_ned_mps, 3)
    lat, lon, alt = _geodetic(snap, p)
    ground = math.hypot(v[0], v[1])
    cog = _cdeg_0_36000(math.atan2(v[1], v[0])) if ground > 0.1 else 65535
    alt_mm = _clip_int(alt * 1000, -(2 ** 31), 2 ** 31 - 1)
    return d.MAVLink_gps_raw_int_message(
        time_usec=int(snap.t_us), fix_type=d.GPS_FIX_TYPE_3D_FIX, lat=_deg_1e7(lat),
        lon=_deg_1e7(lon), alt=alt_mm, eph=int(GPS_DOP * 100), epv=int(GPS_DOP * 100),
        vel=_clip_int(ground * 100, 0, 65534), cog=cog, satellites_visible=GPS_SATELLITES,
        alt_ellipsoid=alt_mm, h_acc=int(GPS_H_ACC_M * 1000), v_acc=int(GPS_V_ACC_M * 1000),
        vel_acc=100, hdg_acc=0, yaw=0)


def vfr_hud(snap: Snapshot, ctx: TelemetryContext):
    if snap.state is None:
        return None
    p, v = _vec(snap.state.pos_ned_m, 3), _vec(snap.state.vel_ned_mps, 3)
    ground = math.hypot(v[0], v[1])
    yaw = _vec(snap.state.euler_rad, 3)[2]
    heading = int(math.degrees(yaw) % 360.0) if math.isfinite(yaw) else 0
    return d.MAVLink_vfr_hud_message(airspeed=ground, groundspeed=ground, heading=heading,
                                     throttle=0,
                                     alt=_geodetic(snap, p)[2], climb=-v[2])


def home_position(snap: Snapshot, ctx: TelemetryContext):
    h = _vec(snap.home_ned_m, 3)
    lat, lon, alt = _geodetic(snap, h)
    return d.MAVLink_home_position_message(
        latitude=_deg_1e7(lat), longitude=_deg_1e7(lon),
        altitude=_clip_int(alt * 1000, -(2 ** 31), 2 ** 31 - 1), x=h[0], y=h[1], z=h[2],
        q=[1.0, 0.0, 0.0, 0.0], approach_x=0.0, approach_y=0.0, approach_z=0.0,
        time_usec=int(snap.t_us))


def mission_current(snap: Snapshot, ctx: TelemetryContext):
    return d.MAVLink_mission_current_message(
        seq=_clip_int(snap.mission_seq, 0, 65535), total=_clip_int(snap.mission_total, 0, 65535),
        mission_state=int(snap.mission_state),
        mission_mode=1 if snap.mode is Mode.MISSION else 0)


def mission_item_reached(seq: int):
    return d.MAVLink_mission_item_reached_message(seq=_clip_int(seq, 0, 65535))


def position_target_local_ned(snap: Snapshot, ctx: TelemetryContext):
    ref = snap.reference
    if ref is None:
        return None
    p, v, a = _vec(ref.pos_ned_m, 3), _vec(ref.vel_ned_mps, 3), _vec(ref.acc_ned_mps2, 3)
    return d.MAVLink_position_target_local_ned_message(
        time_boot_ms=_ms(snap.t_us), coordinate_frame=d.MAV_FRAME_LOCAL_NED, type_mask=0,
        x=p[0], y=p[1], z=p[2], vx=v[0], vy=v[1], vz=v[2], afx=a[0], afy=a[1], afz=a[2],
        yaw=_vec(ref.euler_rad, 3)[2], yaw_rate=_vec(ref.euler_rate_radps, 3)[2])


# -- standard modes ---------------------------------------------------------------------------
def available_modes(ctx: TelemetryContext, index: int = 0) -> list:
    """AVAILABLE_MODES of ``ctx.modes``: all of them for ``index`` 0, else the one at the
    1-based ``index`` (REQUEST_MESSAGE p2). A mode without a standard number carries its name."""
    modes = list(ctx.modes)
    picks = range(1, len(modes) + 1) if index == 0 else [index]
    out = []
    for i in picks:
        if not 1 <= i <= len(modes):
            continue
        row = ROW[modes[i - 1]]
        out.append(d.MAVLink_available_modes_message(
            number_modes=len(modes), mode_index=i, standard_mode=row.standard,
            custom_mode=custom_mode(row.mode, ctx.layout), properties=0,
            mode_name=row.mode.value.encode() if row.standard == 0 else b""))
    return out


def current_mode(snap: Snapshot, ctx: TelemetryContext):
    cm = custom_mode(snap.mode, ctx.layout)
    return d.MAVLink_current_mode_message(standard_mode=ROW[snap.mode].standard, custom_mode=cm,
                                          intended_custom_mode=cm)


# -- dialect diagnostics ----------------------------------------------------------------------
def heli_rotor_state(snap: Snapshot, ctx: TelemetryContext):
    if snap.state is None:
        return None
    flap = _vec(snap.state.flap_rad, 2)
    act = _vec(snap.diag.get(ACTUATOR_DIAG_KEY, []), 4)
    return d.MAVLink_heli_rotor_state_message(time_usec=int(snap.t_us), flap_a=flap[0],
                                              flap_b=flap[1], actuator=act)


_PPF_ERR = ("err_z_m", "err_phi_rad", "err_theta_rad", "err_psi_rad")
_PPF_RHO = ("rho_z_m", "rho_phi_rad", "rho_theta_rad", "rho_psi_rad")
_PPF_NN = ("nn_norm_vr", "nn_norm_pq", "nn_norm_ab")
_PPF_WIDEN = ("widen_z_m", "widen_phi_rad", "widen_theta_rad", "widen_psi_rad")  # ppc_nn_sat


def heli_ppf_state(snap: Snapshot, ctx: TelemetryContext):
    """The 2018 controllers' tracking errors, prescribed bounds (NaN for a controller without
    them, the backstepping baseline), desired flapping and barrier margins, and (extension
    field) the saturation-aware variant's bound widening (NaN for the others)."""
    g = snap.diag
    if not all(k in g for k in _PPF_ERR):
        return None
    return d.MAVLink_heli_ppf_state_message(
        time_usec=int(snap.t_us), error=[_f(g[k]) for k in _PPF_ERR],
        bound=[_f(g[k]) if k in g else math.nan for k in _PPF_RHO],
        flap_d=_vec(g.get("flap_d_rad", []), 2),
        blf_margin=_vec(g.get("blf_margin_rad", []), 2),
        nn_norm=[_f(g[k]) if k in g else math.nan for k in _PPF_NN],
        bound_widening=[_f(g[k]) if k in g else math.nan for k in _PPF_WIDEN])


_SAFE_REF = ("pos_s_ned_m", "euler_s_rad", "flap_s_rad")
_SPA_CASE = ("spa_case_pos", "spa_case_euler", "spa_case_flap")


def _measured(snap: Snapshot) -> list[float]:
    """The measured state on the HELI_CONSTRAINED_STATE channels."""
    st = snap.state
    return _vec(st.pos_ned_m, 3) + _vec(st.euler_rad, 3) + _vec(st.flap_rad, 2)


def heli_safety_state(snap: Snapshot, ctx: TelemetryContext):
    """The constraint state of a vehicle flying with bounds (``snapshot.reference.bounds``), or
    of the safe tracker: bounds and margins NaN and SPA case 0 ("not protected") on the
    channels the bounds do not constrain; safe references NaN and SPA case 0 for a controller
    without them (the margin is then the measured state's distance to its nearer bound, as
    the safe tracker computes its own)."""
    g = snap.diag
    bounds = snap.reference.bounds if snap.reference is not None else None
    spa = all(k in g for k in _SAFE_REF + _SPA_CASE)
    if not spa and (bounds is None or snap.state is None):
        return None
    nan = math.nan
    safe = (_vec(g["pos_s_ned_m"], 3) + _vec(g["euler_s_rad"], 3) + _vec(g["flap_s_rad"], 2)
            if spa else [nan] * 8)
    case = ([_clip_int(c, 0, 255) for c in _vec(g["spa_case_pos"], 3)
             + _vec(g["spa_case_euler"], 3) + _vec(g["spa_case_flap"], 2)] if spa else [0] * 8)
    lower, upper = [nan] * 8, [nan] * 8
    if bounds is not None:  # plain floats: at the control rate this runs every tick
        los = np.asarray(bounds.lo, dtype=float).reshape(-1).tolist()
        his = np.asarray(bounds.hi, dtype=float).reshape(-1).tolist()
        for j, ch in enumerate(bounds.names):
            i = _CONSTRAINED_INDEX.get(ch)
            if i is not None:
                lower[i], upper[i] = los[j], his[j]
    for i in range(8):
        if lower[i] != lower[i]:  # NaN: not constrained
            case[i] = 0
    if spa:
        margin = [_f(g[f"margin_{ch}"]) if f"margin_{ch}" in g else nan
                  for ch in CONSTRAINED_CHANNELS]
    else:
        margin = [min(x - lo, hi - x) for x, lo, hi in zip(_measured(snap), lower, upper)]
    crossing = [nan] * 8  # safe_sodo_sat's warning (MAVLink 2 extension field); < 0: none
    if "predicted_crossing_s" in g:
        crossing = [c if c >= 0.0 else nan for c in _vec(g["predicted_crossing_s"], 8)]
    return d.MAVLink_heli_safety_state_message(time_usec=int(snap.t_us), safe_ref=safe,
                                               lower=lower, upper=upper, margin=margin,
                                               spa_case=case, predicted_crossing=crossing)


def heli_dist_estimate(snap: Snapshot, ctx: TelemetryContext) -> list:
    """One HELI_DIST_ESTIMATE per observer loop present in the diagnostics."""
    g, nan = snap.diag, math.nan
    loops = []
    if "dhat1_ned_mps2" in g:  # safe_sodo (2023): d1, d2, d3 and their rates
        loops.append((d.HELI_DIST_LOOP_TRANSLATION, _vec(g["dhat1_ned_mps2"], 3),
                      _vec(g.get("dhat1_dot_ned_mps3", []), 3)))
    if "dhat2_frd_radps2" in g:
        loops.append((d.HELI_DIST_LOOP_ROTATION, _vec(g["dhat2_frd_radps2"], 3),
                      _vec(g.get("dhat2_dot_frd_radps3", []), 3)))
    if "dhat3_radps" in g:
        loops.append((d.HELI_DIST_LOOP_FLAPPING, _vec(g["dhat3_radps"], 3),
                      _vec(g.get("dhat3_dot_radps2", []), 3)))
    if "dhat_vr_mps2_radps2" in g:  # ppc_nn (2018): [v, r] in x and z, [p, q], [a, b]
        vr = _vec(g["dhat_vr_mps2_radps2"], 2)
        loops.append((d.HELI_DIST_LOOP_TRANSLATION, [vr[0], nan, vr[1]], [nan] * 3))
    if "dhat_pq_radps2" in g:
        loops.append((d.HELI_DIST_LOOP_ROTATION, _vec(g["dhat_pq_radps2"], 3), [nan] * 3))
    if "dhat_ab_radps" in g:
        loops.append((d.HELI_DIST_LOOP_FLAPPING, _vec(g["dhat_ab_radps"], 3), [nan] * 3))
    return [d.MAVLink_heli_dist_estimate_message(time_usec=int(snap.t_us), loop=loop,
                                                 estimate=est, estimate_rate=rate)
            for loop, est, rate in loops]


# -- answers to requests (pure functions of the request) --------------------------------------
def statustext(text: str, severity: int = d.MAV_SEVERITY_INFO, chunk_id: int = 0) -> list:
    """STATUSTEXT messages for ``text``: one if it fits 50 characters, else 50-character chunks
    sharing ``chunk_id`` (nonzero; a client reassembles them by ``chunk_seq``)."""
    text = str(text).encode("ascii", "replace")  # char[] fields take bytes
    if len(text) <= 50:
        return [d.MAVLink_statustext_message(severity=severity, text=text, id=0, chunk_seq=0)]
    cid = chunk_id or 1
    parts = [text[i:i + 50] for i in range(0, len(text), 50)]
    return [d.MAVLink_statustext_message(severity=severity, text=p, id=cid, chunk_seq=i)
            for i, p in enumerate(parts)]


def ping_reply(msg) -> object | None:
    """Answer a PING request (``target_system == 0``, checklist 19): same time and sequence,
    addressed to the pinger. A PING that is itself a reply (target set) gets no answer."""
    if msg.target_system != 0:
        return None
    return d.MAVLink_ping_message(time_usec=msg.time_usec, seq=msg.seq,
                                  target_system=msg.get_srcSystem(),
                                  target_component=msg.get_srcComponent())


def timesync_reply(msg, now_ns: int) -> object | None:
    """Answer a TIMESYNC request (``tc1 == 0``) with ``tc1`` = our (simulated) time [ns] and
    ``ts1`` echoed; a TIMESYNC reply (``tc1 != 0``) gets no answer."""
    if msg.tc1 != 0:
        return None
    return d.MAVLink_timesync_message(tc1=int(now_ns), ts1=msg.ts1)


FTP_OPCODE_NAK, FTP_ERR_FILE_NOT_FOUND = 129, 10


def ftp_nak(msg, sysid: int) -> object | None:
    """MAVFTP is not implemented: NAK every request addressed to us (checklist 13) with
    FileNotFound, so MAVProxy falls back to PARAM_REQUEST_LIST at once instead of after its FTP
    timeout. Payload layout (MAVFTP): seq u16, session u8, opcode u8, size u8, req_opcode u8,
    burst_complete u8, padding u8, offset u32, data."""
    if msg.target_system not in (0, sysid):
        return None
    p = bytes(msg.payload)
    if len(p) < 4 or p[3] in (128, FTP_OPCODE_NAK):  # an ACK/NAK itself: never answer
        return None
    seq = (int.from_bytes(p[0:2], "little") + 1) & 0xFFFF
    header = seq.to_bytes(2, "little") + bytes([p[2], FTP_OPCODE_NAK, 1, p[3], 0, 0]) + bytes(4)
    payload = list(header + bytes([FTP_ERR_FILE_NOT_FOUND]))
    payload += [0] * (251 - len(payload))
    return d.MAVLink_file_transfer_protocol_message(
        target_network=0, target_system=msg.get_srcSystem(),
        target_component=msg.get_srcComponent(), payload=payload)


# -- the table the node and REQUEST_MESSAGE use ------------------------------------------------
Builder = Callable[[Snapshot, TelemetryContext], object]

BUILDERS: dict[int, Builder] = {
    d.MAVLINK_MSG_ID_HEARTBEAT: heartbeat,
    d.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    d.MAVLINK_MSG_ID_AUTOPILOT_VERSION: autopilot_version,
    d.MAVLINK_MSG_ID_ATTITUDE: attitude,
    d.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: attitude_quaternion,
    d.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position_ned,
    d.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position_int,
    d.MAVLINK_MSG_ID_GPS_RAW_INT: gps_raw_int,
    d.MAVLINK_MSG_ID_VFR_HUD: vfr_hud,
    d.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
    d.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    d.MAVLINK_MSG_ID_MISSION_CURRENT: mission_current,
    d.MAVLINK_MSG_ID_SYSTEM_TIME: system_time,
    d.MAVLINK_MSG_ID_BATTERY_STATUS: battery_status,
    d.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: position_target_local_ned,
    d.MAVLINK_MSG_ID_AVAILABLE_MODES: lambda snap, ctx: available_modes(ctx),
    d.MAVLINK_MSG_ID_CURRENT_MODE: current_mode,
    d.MAVLINK_MSG_ID_HELI_ROTOR_STATE: heli_rotor_state,
    d.MAVLINK_MSG_ID_HELI_PPF_STATE: heli_ppf_state,
    d.MAVLINK_MSG_ID_HELI_SAFETY_STATE: heli_safety_state,
    d.MAVLINK_MSG_ID_HELI_DIST_ESTIMATE: heli_dist_estimate,
}


def build(message_id: int, snap: Snapshot, ctx: TelemetryContext,
          params: Iterable[float | None] = ()) -> list:
    """The messages for ``message_id`` now (empty if there is no builder or nothing to say).
    ``params`` are REQUEST_MESSAGE's p2.. (p2 selects one AVAILABLE_MODES entry)."""
    params = tuple(params)
    if message_id == d.MAVLINK_MSG_ID_AVAILABLE_MODES:
        index = int(params[0]) if params and params[0] is not None else 0
        return available_modes(ctx, index)
    fn = BUILDERS.get(message_id)
    if fn is None:
        return []
    out = fn(snap, ctx)
    if out is None:
        return []
    return list(out) if isinstance(out, list) else [out]

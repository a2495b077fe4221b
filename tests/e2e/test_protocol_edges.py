"""Protocol edge cases against the running SITL (``heli-sitl -I 86 --lockstep``; real processes,
real UDP on loopback, pymavlink on the API link): an unknown command is answered UNSUPPORTED;
an out-of-range PARAM_SET is refused and the value is unchanged when read back; a mission with
an unsupported item is refused with a MISSION_ACK error and the old mission is kept (downloaded
back); arming with a failing pre-arm check (LND_SPEED above MPC_Z_VEL_MAX_DN, each value in its
own range: the cross-field rule of ``params.check``) is DENIED with a STATUSTEXT naming it."""

from __future__ import annotations

import math
import time

import numpy as np
from pymavlink.dialects.v20 import common as c

from autopilot.mavlink.frames import geodetic_from_ned

from .sitl import SimWaits, sitl

HOME = (47.397742, 8.545594, 488.0)
INSTANCE = 86


def _until(conn, predicate, what: str, timeout_s: float = 15.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = conn.recv_match(blocking=True, timeout=1.0)
        if m is not None and predicate(m):
            return m
    raise AssertionError(f"{what}: not within {timeout_s} s")


def _param(conn, name: str) -> float:
    conn.mav.param_request_read_send(conn.target_system, 1, name.encode(), -1)
    return _until(conn, lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name,
                  f"PARAM_VALUE {name}").param_value


def _set_param(conn, name: str, value: float):
    """PARAM_SET; the first answer naming ``name`` (PARAM_VALUE or PARAM_ERROR)."""
    conn.mav.param_set_send(conn.target_system, 1, name.encode(), value,
                            c.MAV_PARAM_TYPE_REAL32)
    return _until(conn, lambda m: m.get_type() in ("PARAM_VALUE", "PARAM_ERROR")
                  and m.param_id == name, f"answer to PARAM_SET {name}")


def _item(seq: int, command: int, north_m: float, alt_m: float = 10.0):
    lat, lon, _ = geodetic_from_ned(np.array([north_m, 0.0, 0.0]), *HOME)
    return (seq, c.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command, 0, 1, 0.0, 2.0, 0.0, math.nan,
            int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)), alt_m)


def _upload(conn, items) -> int:
    """MISSION_COUNT, answer each request; the MISSION_ACK's type."""
    conn.mav.mission_count_send(conn.target_system, 1, len(items), c.MAV_MISSION_TYPE_MISSION)
    while True:
        m = _until(conn, lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST",
                                                    "MISSION_ACK"), "mission upload")
        if m.get_type() == "MISSION_ACK":
            return m.type
        conn.mav.mission_item_int_send(conn.target_system, 1, *items[m.seq],
                                       c.MAV_MISSION_TYPE_MISSION)


def _download(conn) -> list:
    conn.mav.mission_request_list_send(conn.target_system, 1, c.MAV_MISSION_TYPE_MISSION)
    n = _until(conn, lambda m: m.get_type() == "MISSION_COUNT", "MISSION_COUNT").count
    out = []
    for seq in range(n):
        conn.mav.mission_request_int_send(conn.target_system, 1, seq, c.MAV_MISSION_TYPE_MISSION)
        out.append(_until(conn, lambda m: m.get_type() == "MISSION_ITEM_INT" and m.seq == seq,
                          f"MISSION_ITEM_INT {seq}"))
    conn.mav.mission_ack_send(conn.target_system, 1, c.MAV_MISSION_ACCEPTED,
                              c.MAV_MISSION_TYPE_MISSION)
    return out


def test_protocol_edge_cases_against_the_running_sitl(tmp_path):
    with sitl(INSTANCE, tmp_path, "--lockstep") as conn:
        w = SimWaits(conn)
        w.until(lambda m: m.onboard_control_sensors_health & c.MAV_SYS_STATUS_PREARM_CHECK,
                "pre-arm checks passed", sim_timeout_s=30, types="SYS_STATUS")

        # unknown command -> UNSUPPORTED (MAV_CMD_DO_PARACHUTE: no parachute on this vehicle)
        ack = w.command(c.MAV_CMD_DO_PARACHUTE, 2)
        assert ack.result == c.MAV_RESULT_UNSUPPORTED, ack
        ack = w.command(31999)  # not a command at all
        assert ack.result == c.MAV_RESULT_UNSUPPORTED, ack

        # out-of-range PARAM_SET (MIS_TAKEOFF_ALT is 0.5..100 m) -> refused, unchanged
        before = _param(conn, "MIS_TAKEOFF_ALT")
        answer = _set_param(conn, "MIS_TAKEOFF_ALT", 500.0)
        if answer.get_type() == "PARAM_ERROR":
            assert answer.error == c.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE, answer
        else:
            assert answer.param_value == before, answer
        assert _param(conn, "MIS_TAKEOFF_ALT") == before == 10.0

        # a good mission, then one with an unsupported item: refused, the old one kept
        good = [_item(0, c.MAV_CMD_NAV_WAYPOINT, 10.0), _item(1, c.MAV_CMD_NAV_WAYPOINT, 20.0)]
        assert _upload(conn, good) == c.MAV_MISSION_ACCEPTED
        bad = [_item(0, c.MAV_CMD_NAV_WAYPOINT, 5.0), _item(1, c.MAV_CMD_DO_PARACHUTE, 0.0),
               _item(2, c.MAV_CMD_NAV_WAYPOINT, 30.0)]
        result = _upload(conn, bad)
        assert result != c.MAV_MISSION_ACCEPTED and result == c.MAV_MISSION_UNSUPPORTED, result
        kept = _download(conn)
        assert [(m.seq, m.command, m.x, m.y, m.z) for m in kept] == \
            [(s, cmd, x, y, z) for s, _f, cmd, *_r, x, y, z in good]

        # a failing pre-arm check: LND_SPEED 2 m/s above MPC_Z_VEL_MAX_DN 1 m/s
        assert _set_param(conn, "MPC_Z_VEL_MAX_DN", 1.0).param_value == 1.0
        assert _set_param(conn, "LND_SPEED", 2.0).param_value == 2.0
        w.until(lambda m: not m.onboard_control_sensors_health & c.MAV_SYS_STATUS_PREARM_CHECK,
                "SYS_STATUS reports the pre-arm check failing", sim_timeout_s=30,
                types="SYS_STATUS")
        conn.mav.command_long_send(conn.target_system, 1, c.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                   1, 0, 0, 0, 0, 0, 0)
        got, deadline = {}, time.monotonic() + 15
        while len(got) < 2 and time.monotonic() < deadline:
            m = conn.recv_match(type=["COMMAND_ACK", "STATUSTEXT"], blocking=True, timeout=1)
            if m is None:
                continue
            if m.get_type() == "COMMAND_ACK" and m.command == c.MAV_CMD_COMPONENT_ARM_DISARM:
                got["ack"] = m
            elif m.get_type() == "STATUSTEXT" and "Arming denied" in m.text:
                got["text"] = m
        assert set(got) == {"ack", "text"}, f"refused arm: got only {got}"
        assert got["ack"].result == c.MAV_RESULT_DENIED, got["ack"]
        assert "LND_SPEED" in got["text"].text, got["text"].text
        hb = _until(conn, lambda m: m.get_type() == "HEARTBEAT", "heartbeat")
        assert not hb.base_mode & c.MAV_MODE_FLAG_SAFETY_ARMED
        # and once the parameters agree again, it arms
        assert _set_param(conn, "LND_SPEED", 0.7).param_value == np.float32(0.7)
        w.until(lambda m: m.onboard_control_sensors_health & c.MAV_SYS_STATUS_PREARM_CHECK,
                "pre-arm checks pass again", sim_timeout_s=30, types="SYS_STATUS")
        assert w.command(c.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == c.MAV_RESULT_ACCEPTED

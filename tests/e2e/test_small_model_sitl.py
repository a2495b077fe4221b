"""The small altitude/attitude helicopter (2018 paper) through the SITL, commanded by a GCS
script: ``heli-sitl -I 88 --lockstep --scenario cja2018_flapping --controller ppc_nn``.

Why the paper scenario, not the ground-start ``sitl_flapping``: one file then gives both
processes the paper's set-up. The plant takes its uncertainty and disturbances, the autopilot
takes the scenario's ``[reference]`` (the +-0.2 rad filtered square waves in roll and pitch,
psi_d = 0: ALT_ATT tracks them from lift-off) and its ``[constraints]`` (flapping within
+-0.3 rad: the bounds every reference carries). ``sitl_flapping`` keeps a stay-on-the-ground
reference for the in-process loop and has no constraints. The paper's vehicle starts at
z = 0 with phi = 0.1 and psi = 0.1 rad, in flight (its file says ``start = "in_flight"``, as
the in-process loop starts it): the autopilot arms at its first state, and the script's arm
is accepted as already done.

The script: arm in ALT_ATT (the model's mode; it climbs to MIS_TAKEOFF_ALT = 10 m), watch 20 s
of simulated flight and read the diagnostics back over MAVLink: HELI_PPF_STATE errors inside
the prescribed bounds at every sample, HELI_ROTOR_STATE |a|, |b| < 0.3 rad, altitude within
0.5 m of 10 m once there, roll and pitch following the square waves (both signs reached);
then the modes that need horizontal position (HOLD, MISSION, a reposition to a point) are
refused with a reason."""

from __future__ import annotations

import math
import time

import numpy as np
from pymavlink.dialects.v20 import common as c

from autopilot.mavlink.codec import make_codec, parse
from autopilot.mavlink.frames import geodetic_from_ned

from .sitl import SimWaits, sitl

INSTANCE = 88
HOME = (47.397742, 8.545594, 488.0)
FLIGHT_MS = 20_000  # of simulated time after arming


def _dialect(msg, codec):
    """pymavlink's common dialect leaves the project's messages UNKNOWN_<id>: decode the raw
    frame with the project dialect."""
    msgs, _ = parse(codec, bytes(msg.get_msgbuf()))
    return msgs[0] if msgs else None


def _statustext(conn, timeout_s: float = 10.0) -> str:
    """The next STATUSTEXT, its chunks (MAVLink 2: same ``id``, ``chunk_seq`` 0, 1, ...; the
    last one shorter than 50 characters) joined."""
    deadline = time.monotonic() + timeout_s
    parts, msg_id = [], None
    while time.monotonic() < deadline:
        m = conn.recv_match(type="STATUSTEXT", blocking=True, timeout=1.0)
        if m is None or (msg_id is not None and m.id != msg_id):
            continue
        parts.append(m.text)
        msg_id = m.id
        if len(m.text) < 50 or m.id == 0:
            return "".join(parts)
    raise AssertionError(f"no (complete) STATUSTEXT within {timeout_s} s: {parts}")


def test_the_small_model_flies_its_paper_scenario_through_the_sitl(tmp_path):
    with sitl(INSTANCE, tmp_path, "--lockstep", "--scenario", "cja2018_flapping",
              "--controller", "ppc_nn") as conn:
        w = SimWaits(conn)
        codec = make_codec(250, 1)
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=10)
        assert hb.custom_mode == (2 << 16), "the small model starts in ALT_ATT (ALTCTL)"
        w.until(lambda m: m.onboard_control_sensors_health & c.MAV_SYS_STATUS_PREARM_CHECK,
                "pre-arm checks passed", sim_timeout_s=30, types="SYS_STATUS")
        assert w.command(c.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == c.MAV_RESULT_ACCEPTED

        # 20 s of flight: every diagnostic sample checked
        ppf, rotor, local, att = [], [], [], []
        # the window starts at the first time stamp after the ACK: lockstep ran on from boot
        # while this script waited, so the last stamp it saw before arming may be long gone
        start_ms = w.recv(["ATTITUDE"]).time_boot_ms
        wall0 = time.monotonic()
        while w.t_boot_ms - start_ms < FLIGHT_MS:
            assert time.monotonic() - wall0 < 100, "flight window: too slow in wall time"
            m = w.recv(["LOCAL_POSITION_NED", "ATTITUDE", "UNKNOWN_52700", "UNKNOWN_52701"])
            assert m is not None, "telemetry stopped"
            kind = m.get_type()
            if kind == "LOCAL_POSITION_NED":
                local.append((m.time_boot_ms, m.z))
            elif kind == "ATTITUDE":
                att.append((m.time_boot_ms, m.roll, m.pitch))
            else:
                dm = _dialect(m, codec)
                assert dm is not None, "undecodable dialect message"
                (ppf if dm.get_type() == "HELI_PPF_STATE" else rotor).append(dm)

        # the prescribed-performance errors stayed inside their bounds (z, phi, theta, psi)
        # 10 Hz for 20 s is ~180 samples after the run-up; a script that decodes them in Python
        # can lag a full-speed lockstep run and lose datagrams to its socket buffer, so ask for
        # a fifth of them (every sample that arrived is checked below)
        assert len(ppf) > 36, f"only {len(ppf)} HELI_PPF_STATE (the controller's diagnostics)"
        err = np.array([m.error for m in ppf])
        bound = np.array([m.bound for m in ppf])
        assert np.all(np.isfinite(err)) and np.all(bound > 0)
        worst = float(np.max(np.abs(err) / bound))
        assert worst < 1.0, f"an error reached {worst:.2f} of its prescribed bound"
        # the flapping constraint held
        assert len(rotor) > 36
        flap = np.array([[m.flap_a, m.flap_b] for m in rotor])
        assert float(np.max(np.abs(flap))) < 0.3, float(np.max(np.abs(flap)))
        # it climbed to 10 m and held it
        t_ms, z = np.array(local).T
        at_alt = t_ms > t_ms[np.argmax(z < -9.5)] if np.any(z < -9.5) else None
        assert at_alt is not None, f"never reached 9.5 m (highest {-z.min():.1f} m)"
        assert float(np.max(np.abs(z[at_alt] + 10.0))) < 0.5, float(np.max(np.abs(z[at_alt] + 10)))
        # the paper's attitude references: roll and pitch reach both signs of the square wave
        _, roll, pitch = np.array(att).T
        for name, v in (("roll", roll), ("pitch", pitch)):
            assert v.max() > 0.15 and v.min() < -0.15, (name, v.min(), v.max())

        # modes that need horizontal position are refused, with a reason
        for main, sub, mode in ((4, 3, "HOLD"), (4, 4, "MISSION")):
            ack = w.command(c.MAV_CMD_DO_SET_MODE, c.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main,
                            sub)
            assert ack.result == c.MAV_RESULT_DENIED, (mode, ack)
            text = _statustext(conn)
            assert "needs horizontal position" in text, (mode, text)
        lat, lon, _ = geodetic_from_ned(np.array([20.0, 0.0, 0.0]), *HOME)
        conn.mav.command_int_send(conn.target_system, 1, c.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                  c.MAV_CMD_DO_REPOSITION, 0, 0, -1, 1, 0, math.nan,
                                  int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)),
                                  10.0)
        ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=10)
        assert ack.command == c.MAV_CMD_DO_REPOSITION and ack.result == c.MAV_RESULT_DENIED
        text = _statustext(conn)
        assert "horizontal position" in text, text
        # and it is still flying in ALT_ATT
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=10)
        assert hb.custom_mode == (2 << 16) and hb.base_mode & c.MAV_MODE_FLAG_SAFETY_ARMED

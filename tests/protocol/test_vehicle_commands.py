"""The vehicle's commands over the real codec and a real dispatcher and vehicle: DO_REPOSITION's
geodetic position and altitude frames, ARM_DISARM's force magic, DO_SET_MODE in each identity's
numbering, and the mission server's callbacks into the vehicle with ArduPilot's home at seq 0
(``autopilot/protocol/vehicle_commands.py``)."""

import math

import numpy as np
import pytest

from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.conventions import ARM_FORCE_MAGIC
from autopilot.mavlink.frames import geodetic_from_ned
from autopilot.mavlink.modes import Mode
from autopilot.protocol.commands import Command, CommandDispatcher
from autopilot.guidance import mission as msn
from autopilot.protocol.vehicle_commands import (plan_callbacks, register_vehicle_commands,
                                                 reposition_target)
from protocol_link import link, make_link  # noqa: F401  (fixtures)
from tests.guidance.test_modes import ORIGIN, Rig, state

NAN = math.nan


def _command(frame, lat_deg, lon_deg, z, p4=NAN, p1=NAN):
    return Command(d.MAV_CMD_DO_REPOSITION, p1, None, None, None if math.isnan(p4) else p4,
                   None, None, None if math.isnan(z) else z, is_int=True, frame=frame,
                   x=None if lat_deg is None else int(round(lat_deg * 1e7)),
                   y=None if lon_deg is None else int(round(lon_deg * 1e7)))


def test_reposition_target_converts_position_altitude_frames_and_unset_fields():
    lat, lon, _ = geodetic_from_ned(np.array([20.0, -10.0, 0.0]), ORIGIN.lat_deg,
                                    ORIGIN.lon_deg, ORIGIN.alt_amsl_m)
    home_down_m = -2.0  # home 2 m above the origin's ground
    # relative altitude: 5 m above home; AMSL: 505 m is 5 m above the origin (500 m)
    rel, yaw, speed = reposition_target(
        _command(d.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, lat, lon, 5.0, p4=0.5, p1=3.0),
        ORIGIN, home_down_m)
    np.testing.assert_allclose(rel, [20.0, -10.0, -7.0], atol=0.02)  # (degE7 rounding)
    assert yaw == 0.5 and speed == 3.0  # yaw in radians, as PX4 and MAVSDK send it
    amsl, yaw, speed = reposition_target(_command(d.MAV_FRAME_GLOBAL_INT, lat, lon, 505.0),
                                         ORIGIN, home_down_m)
    np.testing.assert_allclose(amsl, [20.0, -10.0, -5.0], atol=0.02)
    assert yaw is None and speed is None  # keep the heading, cruise speed
    unset, _, _ = reposition_target(_command(d.MAV_FRAME_GLOBAL_INT, None, None, NAN), ORIGIN,
                                    home_down_m)
    assert np.all(np.isnan(unset))  # stay where it is


@pytest.fixture
def rig_link(link):  # noqa: F811
    def make(identity="generic"):
        rig = Rig()
        rig.tick()
        disp = CommandDispatcher(link.send)
        register_vehicle_commands(disp, rig.v, identity,
                                  lambda now_s, c: (d.MAV_RESULT_UNSUPPORTED, ""))
        return rig, disp
    return make


def _long(link, command, *params):  # noqa: F811
    p = list(params) + [NAN] * (7 - len(params))
    return link.encode("command_long", 1, 1, command, 0, *p)


def _ack(link):  # noqa: F811
    (ack,) = link.take("COMMAND_ACK")
    return ack.result


def test_reposition_flies_to_the_commanded_point_above_home(link, rig_link):  # noqa: F811
    rig, disp = rig_link()
    rig.v.arm()
    rig.v.takeoff(5.0)
    rig.tick(3000)
    lat, lon, _ = geodetic_from_ned(np.array([20.0, 0.0, 0.0]), ORIGIN.lat_deg, ORIGIN.lon_deg,
                                    ORIGIN.alt_amsl_m)
    disp.on_message(0.0, link.encode("command_int", 1, 1, d.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                     d.MAV_CMD_DO_REPOSITION, 0, 0, -1, 1, 0, NAN,
                                     int(round(float(lat) * 1e7)),
                                     int(round(float(lon) * 1e7)), 8.0))
    assert _ack(link) == d.MAV_RESULT_ACCEPTED
    rig.tick(5000)
    assert rig.v.mode is Mode.HOLD
    np.testing.assert_allclose(rig.v.reference.pos_ned_m, [20.0, 0.0, -8.0], atol=0.05)


def test_arm_in_the_air_needs_the_force_magic(link, rig_link):  # noqa: F811
    rig, disp = rig_link()
    rig.tick(s=state([0.0, 0.0, -10.0]))
    disp.on_message(0.0, _long(link, d.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    assert _ack(link) == d.MAV_RESULT_DENIED and not rig.v.armed
    disp.on_message(0.0, _long(link, d.MAV_CMD_COMPONENT_ARM_DISARM, 1, ARM_FORCE_MAGIC))
    assert _ack(link) == d.MAV_RESULT_ACCEPTED and rig.v.armed


def test_set_mode_reads_each_identitys_numbers(link, rig_link):  # noqa: F811
    # ArduCopter's GUIDED (custom mode 4) is OFFBOARD entered without setpoints
    rig, disp = rig_link("ardupilot")
    disp.on_message(0.0, _long(link, d.MAV_CMD_DO_SET_MODE,
                               d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4))
    assert _ack(link) == d.MAV_RESULT_ACCEPTED and rig.v.mode is Mode.OFFBOARD
    # PX4's OFFBOARD (main mode 6) is refused without a fresh setpoint
    rig, disp = rig_link("generic")
    disp.on_message(0.0, _long(link, d.MAV_CMD_DO_SET_MODE,
                               d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0))
    assert _ack(link) == d.MAV_RESULT_DENIED and rig.v.mode is Mode.HOLD
    # without the custom-mode flag: refused with a reason
    disp.on_message(0.0, _long(link, d.MAV_CMD_DO_SET_MODE, 0, 6, 0))
    assert _ack(link) == d.MAV_RESULT_DENIED
    assert any("only custom modes" in m.text for m in link.take("STATUSTEXT"))


def _wp(seq, north_m, frame=d.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, z=10.0):
    lat, lon, _ = geodetic_from_ned(np.array([north_m, 0.0, 0.0]), ORIGIN.lat_deg,
                                    ORIGIN.lon_deg, ORIGIN.alt_amsl_m)
    return msn.MissionItem(seq=seq, frame=frame, command=d.MAV_CMD_NAV_WAYPOINT,
                           x=int(round(float(lat) * 1e7)), y=int(round(float(lon) * 1e7)), z=z)


@pytest.mark.parametrize("identity", ["generic", "ardupilot"])
def test_plan_callbacks_give_the_vehicle_the_plan_its_identity_flies(identity):
    """An uploaded mission reaches the vehicle through ``on_change``; in the ArduPilot identity
    seq 0 is home (AMSL, on the ground): stored, not flown, every other item keeps its seq."""
    rig, warned = Rig(), []
    cb = plan_callbacks(rig.v, identity, warned.append)
    home = _wp(0, 0.0, frame=d.MAV_FRAME_GLOBAL_INT, z=ORIGIN.alt_amsl_m)
    items = (home, _wp(1, 20.0), _wp(2, 40.0))
    assert cb["vehicle_check"](msn.MISSION, items) == ""
    cb["on_change"](msn.MISSION, items)
    flown = rig.v.plans.mission_items
    assert [it.seq for it in flown] == [0, 1, 2] and flown[1:] == list(items[1:])
    if identity == "ardupilot":
        assert flown[0].command == d.MAV_CMD_DO_CHANGE_SPEED  # home: a no-op in its place
    else:
        assert flown[0] == home  # PX4's convention: seq 0 is the first item to fly
    assert warned == []
    assert cb["set_current"](2, False) == "" and rig.v.plans.sequencer.current == 2
    assert "not in 0..2" in cb["set_current"](3, False)


def test_plan_callbacks_refuse_what_this_vehicle_cannot_fly_and_say_so():
    """A mission for the altitude/attitude model (no horizontal position) is refused before the
    upload is accepted; a fence the vehicle refuses keeps the old one and is sent as a
    STATUSTEXT (``warn``)."""
    rig, warned = Rig(model="flapping_attitude", controller="ppc_nn"), []
    cb = plan_callbacks(rig.v, "generic", warned.append)
    assert "no horizontal position" in cb["vehicle_check"](msn.MISSION, (_wp(0, 20.0),))
    assert cb["vehicle_check"](msn.FENCE, ()) == ""
    far = _wp(0, 2 * msn.MAX_RANGE_M)  # valid MAVLink, beyond the flat-earth map's range
    assert "limit 20 km" in cb["vehicle_check"](msn.FENCE, (far,))
    circle = msn.MissionItem(seq=0, frame=d.MAV_FRAME_GLOBAL,
                             command=d.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, param1=-5.0,
                             x=_wp(0, 0.0).x, y=_wp(0, 0.0).y)  # a negative radius
    cb["on_change"](msn.FENCE, (circle,))
    assert rig.v.plans.fence is None and len(warned) == 1 and "fence rejected" in warned[0]

"""The mission plan (``autopilot.mavlink.mission_plan``): one item type and one rule set, so the
mission server, the guidance and the ground tools give the same verdict on the same plan."""

import json
import math

import pytest

from autopilot.guidance import mission as msn
from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.mission_plan import (
    FENCE, MISSION, RALLY, MissionItem, PlanError, carriage_problem, plan_problem, validate_item,
    validate_plan)
from autopilot.protocol.mission_server import MissionServer
from autopilot.snapshot import GeoOrigin
from gcs_tools.missions import items_to_wire, load_plan
from protocol_link import link  # noqa: F401  (fixture)
from test_mission_server import upload

ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)
LAT0, LON0 = 473977420, 85455940
ACCEPTED, BAD_P2 = d.MAV_MISSION_ACCEPTED, d.MAV_MISSION_INVALID_PARAM2


def wp(seq=0, lat=LAT0, lon=LON0, alt=10.0, command=d.MAV_CMD_NAV_WAYPOINT,
       frame=d.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mission_type=MISSION, **params):
    return MissionItem(seq=seq, command=command, frame=frame, x=lat, y=lon, z=alt,
                       mission_type=mission_type, **params)


def plan_file(tmp_path, speed_mps: float):
    """A QGroundControl .plan: take off, change speed, fly to a waypoint (null = NaN)."""
    def simple(jump_id, command, frame, params):
        return {"autoContinue": True, "command": command, "doJumpId": jump_id, "frame": frame,
                "params": params, "type": "SimpleItem"}
    doc = {"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
           "mission": {"version": 2, "firmwareType": 0, "vehicleType": 4, "cruiseSpeed": 5,
                       "hoverSpeed": 5, "plannedHomePosition": [47.397742, 8.545594, 488.0],
                       "items": [
                           simple(1, 22, 3, [0, 0, 0, None, 47.397742, 8.545594, 10]),
                           simple(2, 178, 2, [1, None if math.isnan(speed_mps) else speed_mps,
                                              -1, 0, 0, 0, 0]),
                           simple(3, 16, 3, [0, 2, 0, None, 47.3979, 8.5456, 10])]}}
    path = tmp_path / "speed.plan"
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize("speed_mps, expected", [
    (-2.0, ACCEPTED),   # MAVLink: back to the default speed
    (-1.0, ACCEPTED),   # MAVLink: no change
    (0.0, BAD_P2),      # ArduPilot: no change, PX4: default; refused as ambiguous
    (5.0, ACCEPTED),
    (50.0, ACCEPTED),
    (50.5, BAD_P2),     # beyond MAX_SPEED_MPS
    (-3.0, BAD_P2),     # below MAVLink's minValue -2
    (math.nan, BAD_P2),  # unset: ambiguous as 0
])
def test_do_change_speed_has_one_rule_in_server_guidance_and_gcs_tools(link, tmp_path,
                                                                       speed_mps, expected):
    # GIVEN a .plan whose DO_CHANGE_SPEED has this speed, loaded by the ground tools (a file
    # may carry any speed: it may be meant for another autopilot)
    items = load_plan(plan_file(tmp_path, speed_mps)).mission
    assert [it.command for it in items] == [22, 178, 16]
    # WHEN the mission server receives it over MAVLink
    server_result = upload(link, MissionServer(link.send), items).type
    # ... the guidance is handed it in-process
    problem = msn.validate_items(items, msn.MISSION, ORIGIN)
    guidance_result = ACCEPTED if problem is None else problem.result
    # ... gcs_tools prepares its upload
    try:
        items_to_wire(items)
        gcs_result = ACCEPTED
    except PlanError as e:
        gcs_result = e.problem.result
    # THEN all three give the same MAV_MISSION_RESULT, the expected one
    assert server_result == guidance_result == gcs_result == expected
    if expected != ACCEPTED:
        assert "-1 (no change) or -2 (default speed)" in problem.reason
        assert problem.seq == 1 and problem.field == "param2"


def test_a_fence_return_point_is_accepted_and_read_back(link):
    # GIVEN a fence of a circle and a return point (what gcs_tools makes of a .plan's
    # breachReturn, MAV_FRAME_GLOBAL_RELATIVE_ALT)
    fence = [wp(0, command=d.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, frame=d.MAV_FRAME_GLOBAL,
                alt=0.0, param1=100.0, mission_type=FENCE),
             wp(1, LAT0 + 500, LON0 + 500, 30.0, d.MAV_CMD_NAV_FENCE_RETURN_POINT,
                d.MAV_FRAME_GLOBAL_RELATIVE_ALT, FENCE)]
    assert validate_plan(fence, FENCE) == (ACCEPTED, "")
    assert msn.validate_items(fence, FENCE, ORIGIN) is None
    server = MissionServer(link.send)
    assert upload(link, server, fence, FENCE).type == ACCEPTED
    assert list(server.stores[FENCE].items) == fence
    # a return point has a location: it needs lat/lon in range and an altitude
    assert validate_item(wp(0, alt=math.nan, command=d.MAV_CMD_NAV_FENCE_RETURN_POINT,
                            mission_type=FENCE))[0] == d.MAV_MISSION_INVALID_PARAM7


def test_the_rules_name_the_item_the_field_and_the_mavlink_result():
    ok = [wp(0), wp(1)]
    assert plan_problem(ok, MISSION) is None
    cases = [
        ([wp(0), wp(1, command=31000)], d.MAV_MISSION_UNSUPPORTED, 1, "command"),
        ([wp(0, lat=950_000_000)], d.MAV_MISSION_INVALID_PARAM5_X, 0, "x"),
        ([wp(0, lon=-1_800_000_001)], d.MAV_MISSION_INVALID_PARAM6_Y, 0, "y"),
        ([wp(0, frame=d.MAV_FRAME_BODY_FRD)], d.MAV_MISSION_UNSUPPORTED_FRAME, 0, "frame"),
        ([wp(0, frame=d.MAV_FRAME_GLOBAL_TERRAIN_ALT)], d.MAV_MISSION_UNSUPPORTED_FRAME, 0,
         "frame"),  # no terrain data: refused, though MISSION_ITEM_INT carries it
        ([wp(1)], d.MAV_MISSION_INVALID_SEQUENCE, 0, "seq"),
        ([wp(0, mission_type=FENCE)], d.MAV_MISSION_INVALID, 0, "mission_type"),
        ([wp(0, param1=-1.0)], d.MAV_MISSION_INVALID_PARAM1, 0, "param1"),
        ([wp(0, command=d.MAV_CMD_NAV_TAKEOFF, alt=-2.0)], d.MAV_MISSION_INVALID_PARAM7, 0, "z"),
        ([wp(0, command=d.MAV_CMD_DO_CHANGE_SPEED, frame=d.MAV_FRAME_MISSION, param1=7,
             param2=3.0)], d.MAV_MISSION_INVALID_PARAM1, 0, "param1"),
    ]
    for items, result, seq, field in cases:
        p = plan_problem(items, MISSION)
        assert (p.result, p.seq, p.field) == (result, seq, field), p
        assert p.reason.startswith(f"item {seq}: field '{field}': ")
    # fence: shapes in global frames, polygons of param1 consecutive vertices
    vertex = dict(command=d.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, mission_type=FENCE,
                  alt=0.0, param1=3.0)
    assert plan_problem([wp(i, **vertex) for i in range(3)], FENCE) is None
    assert plan_problem([wp(i, **vertex) for i in range(2)], FENCE).field == "param1"
    assert plan_problem([wp(0, frame=d.MAV_FRAME_LOCAL_NED, **vertex)], FENCE).result == \
        d.MAV_MISSION_UNSUPPORTED_FRAME
    assert plan_problem([wp(0, mission_type=FENCE)], FENCE).result == d.MAV_MISSION_UNSUPPORTED
    # rally: rally points
    rally = wp(0, command=d.MAV_CMD_NAV_RALLY_POINT, mission_type=RALLY)
    assert plan_problem([rally], RALLY) is None


def test_carriage_is_what_mission_item_int_holds_whatever_the_command():
    # DO_JUMP is a valid MAVLink item (a file may hold it) that this autopilot does not fly
    jump = MissionItem(command=d.MAV_CMD_DO_JUMP, frame=d.MAV_FRAME_MISSION, param1=2)
    assert carriage_problem(jump) is None
    assert validate_item(jump)[0] == d.MAV_MISSION_UNSUPPORTED
    assert carriage_problem(wp(param3=math.inf)).field == "param3"
    assert carriage_problem(wp(frame=13)).result == d.MAV_MISSION_UNSUPPORTED_FRAME  # reserved
    assert carriage_problem(wp(lat=2 ** 31)).field == "x"


def test_the_item_holds_mission_item_int_units():
    # degrees in, degE7 integers held, the same degrees back; metres * 1e4 in local frames
    it = MissionItem.at(d.MAV_CMD_NAV_WAYPOINT, d.MAV_FRAME_GLOBAL_INT, 47.3977419, -122.0840575)
    assert (it.x, it.y) == (473977419, -1220840575)
    assert (it.x_deg_or_m, it.y_deg_or_m) == (47.3977419, -122.0840575)
    local = MissionItem.at(d.MAV_CMD_NAV_WAYPOINT, d.MAV_FRAME_LOCAL_NED, 12.3456, -0.0001)
    assert (local.x, local.y, local.x_deg_or_m) == (123456, -1, 12.3456)
    with pytest.raises(TypeError, match="MissionItem.at takes degrees"):
        MissionItem(command=16, frame=6, x=47.39, y=8.5)  # degrees where degE7 belong
    with pytest.raises(TypeError):
        MissionItem(16, 6)  # keywords only: MISSION_ITEM_INT has 13 fields
    # NaN (unset) equals NaN; equal items hash equal; the wire round trip is exact
    a, b = wp(param4=math.nan), wp(param4=math.nan)
    assert a == b and hash(a) == hash(b) and a != wp(param4=0.0)
    msg = a.to_msg(1, 1)
    assert MissionItem.from_msg(msg) == a


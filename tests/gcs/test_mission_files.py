"""Mission and fence files (gcs_tools.missions): round trips through WPL, .plan and the
MISSION_ITEM_INT wire encoding, the formats MAVProxy and QGroundControl write, and the line and
field a malformed file's error names."""

import json
import math

import pytest

from autopilot.mavlink.codec import dialect as d, make_codec, parse
from gcs_tools.missions import (
    FENCE, MISSION, MissionFileError, MissionItem, Plan, PlanError, item_from_wire,
    item_to_wire_fields, items_to_wire, load_plan, load_qgc_plan, load_waypoints, save_qgc_plan,
    save_waypoints)

# Our own save format: home line with current=1 (as Mission Planner and mavlink.io show it),
# %f where exact, the shortest exact repr otherwise (7-decimal degrees), NaN as 'nan'.
OURS_WPL = (
    "QGC WPL 110\n"
    "0\t1\t0\t16\t0.000000\t0.000000\t0.000000\t0.000000\t47.3977419\t8.5455939\t488.000000\t1\n"
    "1\t0\t3\t22\t0.000000\t0.000000\t0.000000\tnan\t47.3977419\t8.5455939\t10.000000\t1\n"
    "2\t0\t3\t16\t2.500000\t0.500000\t0.000000\tnan\t47.3980123\t8.5460001\t15.250000\t1\n"
    "3\t0\t2\t178\t1.000000\t5.000000\t-1.000000\t0.000000\t0.000000\t0.000000\t0.000000\t1\n"
    "4\t0\t1\t16\t0.000000\t0.000000\t0.000000\t0.000000\t12.345600\t-7.500000\t-20.000000\t1\n"
    "5\t0\t2\t177\t2.000000\t3.000000\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t1\n"
    "6\t0\t2\t20\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t1\n"
)

# Modelled on what MAVProxy's `wp save` writes (pymavlink mavwp.save: "%u\t%u\t%u\t%u\t%f..."),
# e.g. MAVProxy/modules/mavproxy_fieldcheck/cmac-foamy-mission-ccw.txt: home on seq 0 with
# current 0, %f everywhere (6 decimals, float32 noise included), and a '#' comment line.
MAVPROXY_WPL = (
    "QGC WPL 110\n"
    "0\t0\t0\t16\t0.000000\t0.000000\t0.000000\t0.000000\t-35.363262\t149.165237\t583.429993\t1\n"
    "# climb out\n"
    "1\t0\t3\t22\t10.000000\t0.000000\t0.000000\t0.000000\t-35.361279\t149.164230\t30.000000\t1\n"
    "2\t0\t3\t16\t0.000000\t0.000000\t0.000000\t0.000000\t-35.361229\t149.163025\t60.000000\t1\n"
    "3\t0\t3\t16\t0.000000\t0.000000\t0.000000\t0.000000\t-35.364563\t149.163773\t60.000000\t1\n"
    "4\t0\t3\t21\t0.000000\t0.000000\t0.000000\t0.000000\t-35.363262\t149.165237\t0.000000\t1\n"
)

# MAVProxy's `fence save` (springvalleybottom-foamy-fence.txt): no home line, return point first.
MAVPROXY_FENCE = (
    "QGC WPL 110\n"
    "0\t0\t0\t5000\t0.000000\t0.000000\t0.000000\t0.000000\t-35.281086\t149.007370\t0.000000\t0\n"
    "1\t0\t0\t5001\t4.000000\t0.000000\t0.000000\t0.000000\t-35.282628\t149.004323\t0.000000\t0\n"
    "2\t0\t0\t5001\t4.000000\t0.000000\t0.000000\t0.000000\t-35.278564\t149.005066\t0.000000\t0\n"
    "3\t0\t0\t5001\t4.000000\t0.000000\t0.000000\t0.000000\t-35.279636\t149.009476\t0.000000\t0\n"
    "4\t0\t0\t5001\t4.000000\t0.000000\t0.000000\t0.000000\t-35.283010\t149.008511\t0.000000\t0\n"
)


def qgc_plan_doc():
    """A .plan as QGroundControl writes it: SimpleItems with doJumpId, null (NaN) params, a DO_JUMP
    whose param1 is a doJumpId, a geofence of one polygon, one circle and a breach return point,
    and rally points."""
    def simple(jump_id, command, frame, params):
        return {"autoContinue": True, "command": command, "doJumpId": jump_id, "frame": frame,
                "params": params, "type": "SimpleItem"}
    return {
        "fileType": "Plan", "groundStation": "QGroundControl", "version": 1,
        "mission": {
            "cruiseSpeed": 15, "firmwareType": 12, "globalPlanAltitudeMode": 1, "hoverSpeed": 5,
            "vehicleType": 2, "version": 2, "plannedHomePosition": [47.3977419, 8.5455939, 488],
            "items": [
                simple(1, 22, 3, [0, 0, 0, None, 47.3977419, 8.5455939, 10]),
                simple(2, 16, 3, [0, 0, 0, None, 47.3985, 8.5461, 20]),
                simple(3, 16, 3, [0, 0, 0, None, 47.3990271, 8.5449812, 20]),
                simple(4, 177, 2, [2, 1, 0, 0, 0, 0, 0]),
                simple(5, 20, 2, [0, 0, 0, 0, 0, 0, 0]),
            ]},
        "geoFence": {
            "version": 2,
            "polygons": [{"inclusion": True, "version": 1, "polygon": [
                [47.40, 8.54], [47.40, 8.55], [47.39, 8.55], [47.39, 8.54]]}],
            "circles": [{"inclusion": False, "version": 1,
                         "circle": {"center": [47.3982, 8.5452], "radius": 25.5}}],
            "breachReturn": [47.3978, 8.5456, 30]},
        "rallyPoints": {"version": 2, "points": [[47.3979, 8.5457, 15]]},
    }


def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


# ------------------------------------------------------------------ round trips


def test_wpl_round_trip_keeps_text_and_items(tmp_path):
    plan = load_waypoints(write(tmp_path, "a.waypoints", OURS_WPL))
    assert plan.home == (47.3977419, 8.5455939, 488.0)
    assert len(plan.mission) == 6  # home is not an item
    takeoff = plan.mission[0]
    assert (takeoff.command, takeoff.frame, takeoff.z) == (d.MAV_CMD_NAV_TAKEOFF, 3, 10.0)
    assert math.isnan(takeoff.param4)
    assert plan.mission[3].x_deg_or_m == 12.3456 and plan.mission[3].frame == d.MAV_FRAME_LOCAL_NED
    # DO_JUMP to file seq 2 is a jump to item index 1 (seq 0 = first real item)
    assert plan.mission[4].command == d.MAV_CMD_DO_JUMP and plan.mission[4].param1 == 1.0

    out = tmp_path / "b.waypoints"
    save_waypoints(out, plan)
    assert out.read_text() == OURS_WPL
    assert load_plan(out) == plan


def test_mavproxy_wp_save_file_loads_and_saves_in_its_format(tmp_path):
    plan = load_plan(write(tmp_path, "m.txt", MAVPROXY_WPL))
    assert plan.home == (-35.363262, 149.165237, 583.429993)
    assert [it.command for it in plan.mission] == [22, 16, 16, 21]
    assert plan.mission[0].param1 == 10.0 and plan.mission[0].x_deg_or_m == -35.361279

    out = tmp_path / "again.waypoints"
    save_waypoints(out, plan)
    ours = [l for l in out.read_text().splitlines()]
    theirs = [l for l in MAVPROXY_WPL.splitlines() if not l.startswith("#")]
    assert ours[2:] == theirs[2:]  # item lines byte for byte as MAVProxy writes them
    assert ours[1].split("\t")[1] == "1"  # our home line is marked current, as Mission Planner does
    assert load_plan(out) == plan


def test_mavproxy_reads_what_we_save(tmp_path):
    from pymavlink import mavwp  # MAVProxy's `wp load` goes through this loader

    save_waypoints(tmp_path / "a.waypoints", load_waypoints(write(tmp_path, "in", OURS_WPL)))
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(tmp_path / "a.waypoints")) == 7  # home + 6 items, ArduPilot numbering
    assert (loader.wp(0).x, loader.wp(1).command, loader.wp(2).x) == (47.3977419, 22, 47.3980123)
    assert loader.wp(5).param1 == 2.0  # DO_JUMP names the file seq of its target again


def test_mavproxy_fence_file_is_a_fence_without_home(tmp_path):
    plan = load_plan(write(tmp_path, "fence.txt", MAVPROXY_FENCE))
    assert plan.home is None and plan.mission == []
    assert [it.command for it in plan.fence] == [5000, 5001, 5001, 5001, 5001]
    out = tmp_path / "fence2.txt"
    save_waypoints(out, plan, mission_type=FENCE)
    assert out.read_text() == MAVPROXY_FENCE


def test_qgc_plan_round_trip(tmp_path):
    path = write(tmp_path, "a.plan", json.dumps(qgc_plan_doc(), indent=4))
    plan = load_plan(path)
    assert plan.home == (47.3977419, 8.5455939, 488.0)
    assert len(plan.mission) == 5 and math.isnan(plan.mission[1].param4)
    assert plan.mission[3].param1 == 1.0  # DO_JUMP to doJumpId 2 = item index 1
    inclusion = d.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
    polygon = [it for it in plan.fence if it.command == inclusion]
    assert [(v.x_deg_or_m, v.y_deg_or_m, v.param1) for v in polygon] == [
        (47.40, 8.54, 4), (47.40, 8.55, 4), (47.39, 8.55, 4), (47.39, 8.54, 4)]
    circle, = [it for it in plan.fence if it.command == d.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION]
    assert (circle.x_deg_or_m, circle.y_deg_or_m, circle.param1) == (47.3982, 8.5452, 25.5)
    assert [(p.x_deg_or_m, p.y_deg_or_m, p.z) for p in plan.rally] == [(47.3979, 8.5457, 15.0)]
    ret, = [it for it in plan.fence if it.command == d.MAV_CMD_NAV_FENCE_RETURN_POINT]
    assert (ret.x, ret.y, ret.z, ret.frame) == (473978000, 85456000, 30.0,
                                                d.MAV_FRAME_GLOBAL_RELATIVE_ALT)

    out = tmp_path / "b.plan"
    save_qgc_plan(out, plan)
    assert load_qgc_plan(out) == plan
    written = json.loads(out.read_text())
    # what QGroundControl needs to open it
    assert (written["fileType"], written["version"], written["mission"]["version"],
            written["geoFence"]["version"], written["rallyPoints"]["version"]
            ) == ("Plan", 1, 2, 2, 2)
    assert [it["doJumpId"] for it in written["mission"]["items"]] == [1, 2, 3, 4, 5]
    assert written["mission"]["items"][3]["params"][0] == 2  # DO_JUMP names a doJumpId again
    assert written["mission"]["items"][1]["params"][3] is None  # NaN is null, as QGC writes it
    assert written["mission"]["plannedHomePosition"] == [47.3977419, 8.5455939, 488.0]


def test_wpl_to_plan_file_keeps_items(tmp_path):
    plan = load_waypoints(write(tmp_path, "a.waypoints", OURS_WPL))
    save_qgc_plan(tmp_path / "a.plan", plan)
    again = load_plan(tmp_path / "a.plan")
    assert again.mission == plan.mission and again.home == plan.home


def test_a_plan_without_home_is_saved_with_zeros_and_loads_without_home(tmp_path):
    plan = Plan(mission=[MissionItem(command=20, frame=2)])
    save_waypoints(tmp_path / "a.waypoints", plan)
    assert (tmp_path / "a.waypoints").read_text().splitlines()[1].split("\t")[8:11] == [
        "0.000000"] * 3
    assert load_plan(tmp_path / "a.waypoints") == plan
    save_qgc_plan(tmp_path / "a.plan", plan)
    assert load_plan(tmp_path / "a.plan") == plan


# ------------------------------------------------------------------ wire


def _through_the_wire(fields):
    msg = d.MAVLink_mission_item_int_message(target_system=1, target_component=1, **fields)
    data = msg.pack(make_codec(255, 190))
    (decoded,), bad = parse(make_codec(1, 1), data)
    assert bad == 0
    return decoded


@pytest.mark.parametrize("item", [
    MissionItem.at(16, d.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 47.3977419, -122.0840575, param1=2.5,
                   param2=0.1, param4=math.nan, z=583.43, seq=3),
    MissionItem.at(16, d.MAV_FRAME_GLOBAL, -89.9999999, 179.9999999, z=-12.5, seq=3),
    MissionItem.at(16, d.MAV_FRAME_LOCAL_NED, 12.3456, -7.5, z=-20.0, seq=3),
    MissionItem(command=178, frame=d.MAV_FRAME_MISSION, param1=1, param2=5.0, param3=-1,
                current=True, autocontinue=False, seq=3),
], ids=["global-relative", "global-extremes", "local-ned", "mission-frame"])
def test_wire_round_trip_is_exact(item):
    fields = item_to_wire_fields(item, seq=3, mission_type=MISSION)
    msg = _through_the_wire(fields)
    assert msg.seq == 3 and msg.mission_type == MISSION
    assert item_from_wire(msg) == item


def test_wire_encoding_is_the_mavlink_scaling():
    g = item_to_wire_fields(MissionItem.at(16, d.MAV_FRAME_GLOBAL_INT, 47.3977419, 8.5455939), 0)
    assert (g["x"], g["y"]) == (473977419, 85455939)  # degrees * 1e7
    loc = item_to_wire_fields(MissionItem.at(16, d.MAV_FRAME_LOCAL_NED, 1.5, -0.0001), 0)
    assert (loc["x"], loc["y"]) == (15000, -1)  # metres * 1e4


@pytest.mark.parametrize("x, y, frame, field", [
    (0.0, math.nan, d.MAV_FRAME_GLOBAL_INT, "y"),
    (300000.0, 0.0, d.MAV_FRAME_LOCAL_NED, "x"),  # beyond int32 at 1e4
    (1.5, 0.0, d.MAV_FRAME_MISSION, "x"),  # a raw integer there
])
def test_an_item_mission_item_int_cannot_carry_is_not_built(x, y, frame, field):
    with pytest.raises(ValueError, match=f"field '{field}'"):
        MissionItem.at(16, frame, x, y)


@pytest.mark.parametrize("item, field", [
    (MissionItem.at(16, d.MAV_FRAME_GLOBAL_INT, 90.5, 0.0), "x"),
    (MissionItem.at(16, d.MAV_FRAME_GLOBAL_INT, param1=math.inf), "param1"),
    (MissionItem.at(16, d.MAV_FRAME_GLOBAL_INT, z=math.nan), "z"),
])
def test_wire_refuses_what_mission_item_int_cannot_carry(item, field):
    with pytest.raises(ValueError, match=f"item 7: field '{field}'"):
        item_to_wire_fields(item, seq=7)


def test_items_to_wire_checks_the_whole_plan_before_returning_anything():
    good = MissionItem.at(16, d.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 47.0, 8.0, z=10.0)
    assert len(items_to_wire([good, good])) == 2
    with pytest.raises(ValueError, match="item 2: field 'x'"):
        items_to_wire([good, good, MissionItem.at(16, 6, 95.0, 8.0, z=10.0)])
    vertex = MissionItem.at(d.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 0, 47, 8, param1=3)
    with pytest.raises(ValueError, match="item 0: field 'param1'.*declares 3 vertices"):
        items_to_wire([vertex, vertex], FENCE)
    # the autopilot's plan rules: a command it does not fly is refused before sending
    jump = MissionItem(command=d.MAV_CMD_DO_JUMP, frame=d.MAV_FRAME_MISSION, param1=0)
    with pytest.raises(PlanError, match="item 1: field 'command'") as refused:
        items_to_wire([good, jump])
    assert refused.value.problem.result == d.MAV_MISSION_UNSUPPORTED


# ------------------------------------------------------------------ malformed files

_HDR = "QGC WPL 110\n"
_HOME = "0\t1\t0\t16\t0\t0\t0\t0\t47.39\t8.54\t488\t1\n"
_WP = "{seq}\t0\t{frame}\t{cmd}\t0\t0\t0\t0\t{lat}\t{lon}\t10\t1\n"


def wp(seq=1, frame=3, cmd=16, lat=47.4, lon=8.5):
    return _WP.format(seq=seq, frame=frame, cmd=cmd, lat=lat, lon=lon)


@pytest.mark.parametrize("text, line, field, reason", [
    ("", 1, None, "empty"),
    ("QGC WPL 100\n" + _HOME, 1, None, "only 'QGC WPL 110'"),
    (_HDR + _HOME + "1\t0\t3\t16\t0\t0\t0\t0\t47.4\t8.5\t10\n", 3, None, "11 fields"),
    (_HDR + _HOME + wp(lat="abc"), 3, "x", "'abc' is not a number"),
    (_HDR + _HOME + wp(cmd="abc"), 3, "command", "'abc' is not an integer"),
    (_HDR + _HOME + wp(cmd="16.5"), 3, "command", "'16.5' is not an integer"),
    (_HDR + _HOME + wp(lat=91), 3, "x", "latitude 91.0 is outside"),
    (_HDR + _HOME + wp(lon=-180.5), 3, "y", "longitude -180.5 is outside"),
    (_HDR + _HOME + wp(lon="nan"), 3, "y", "not a finite number"),
    (_HDR + _HOME + wp(frame=13), 3, "frame", "13 is not a known MAV_FRAME"),
    (_HDR + _HOME + wp(seq=1) + "\n# gap\n" + wp(seq=3), 6, "seq", "seq 3 where 2"),
    (_HDR + "0\t0\t3\t22\t0\t0\t0\t0\t47.39\t8.54\t10\t1\n", 2, "command", "seq 0 is home"),
    (_HDR + "0\t0\t0\t5001\t2\t0\t0\t0\t47.39\t8.54\t0\t0\n"
     "1\t0\t0\t5001\t2\t0\t0\t0\t47.40\t8.54\t0\t0\n", 2, "param1", "at least 3"),
    (_HDR + "0\t0\t0\t5001\t3\t0\t0\t0\t47.39\t8.54\t0\t0\n"
     "1\t0\t0\t5001\t3\t0\t0\t0\t47.40\t8.54\t0\t0\n"
     "2\t0\t0\t16\t3\t0\t0\t0\t47.40\t8.55\t0\t0\n", 2, "param1", "only 2 consecutive"),
    (_HDR + _HOME + wp(seq=1) + "2\t0\t2\t177\t5\t1\t0\t0\t0\t0\t0\t1\n", 4, "param1",
     "DO_JUMP target 5.0"),
], ids=["empty", "header", "columns", "non-numeric", "non-integer", "fractional-int", "lat-range",
        "lon-range", "nan-position", "unknown-frame", "seq-gap", "no-home", "polygon-2-vertices",
        "polygon-short", "jump-target"])
def test_malformed_wpl_names_line_and_field(tmp_path, text, line, field, reason):
    path = write(tmp_path, "plan.waypoints", text)
    with pytest.raises(MissionFileError, match=reason) as err:
        load_waypoints(path)
    assert (err.value.line, err.value.field) == (line, field)
    assert str(err.value).startswith(f"{path}:{line}: ")


def test_wpl_error_message_reads_like_a_compiler_error(tmp_path):
    path = write(tmp_path, "plan.waypoints", _HDR + _HOME + wp() + wp(seq=2, cmd="abc"))
    with pytest.raises(MissionFileError) as err:
        load_plan(path)
    assert str(err.value) == f"{path}:4: field 'command' (column 4): 'abc' is not an integer"


def _broken_plan(edit):
    doc = qgc_plan_doc()
    edit(doc)
    return json.dumps(doc, indent=4)


@pytest.mark.parametrize("edit, field, reason", [
    (lambda doc: doc["mission"]["items"][2].pop("command"), "mission.items[2].command",
     "missing key 'command'"),
    (lambda doc: doc["mission"].pop("plannedHomePosition"), "mission.plannedHomePosition",
     "missing key"),
    (lambda doc: doc["mission"]["items"].insert(1, {"type": "ComplexItem",
                                                    "complexItemType": "survey"}),
     "mission.items[1].type", "ComplexItem \\(survey\\).*SimpleItems only"),
    (lambda doc: doc["mission"]["items"][1]["params"].__setitem__(4, None),
     "mission.items[1].params[4]", "not a finite number"),
    (lambda doc: doc["mission"]["items"][1]["params"].__setitem__(4, 123.0),
     "mission.items[1].params[4]", "latitude 123.0 is outside"),
    (lambda doc: doc["mission"]["items"][0]["params"].__setitem__(0, "ten"),
     "mission.items[0].params[0]", "is not a number"),
    (lambda doc: doc["mission"]["items"][0].__setitem__("frame", 99),
     "mission.items[0].frame", "99 is not a known MAV_FRAME"),
    (lambda doc: doc["mission"]["items"][3]["params"].__setitem__(0, 42),
     "mission.items[3].params[0]", "doJumpId 42.0"),
    (lambda doc: doc["geoFence"]["polygons"][0]["polygon"].__delitem__(slice(2, None)),
     "geoFence.polygons[0].polygon", "2 vertices; a fence polygon needs at least 3"),
    (lambda doc: doc["geoFence"]["circles"][0]["circle"].__setitem__("radius", 0),
     "geoFence.circles[0].circle.radius", "must be > 0"),
    (lambda doc: doc.__setitem__("fileType", "GeoFence"), "fileType", "is not \"Plan\""),
], ids=["missing-key", "missing-home", "complex-item", "null-latitude", "latitude-range",
        "non-numeric", "unknown-frame", "jump-target", "polygon-2-vertices", "zero-radius",
        "file-type"])
def test_malformed_plan_names_the_json_path(tmp_path, edit, field, reason):
    path = write(tmp_path, "a.plan", _broken_plan(edit))
    with pytest.raises(MissionFileError, match=reason) as err:
        load_plan(path)
    assert err.value.field == field
    assert f"field '{field}'" in str(err.value)


def test_plan_json_syntax_error_gives_line_and_column(tmp_path):
    path = write(tmp_path, "a.plan", '{\n  "fileType": "Plan",\n  "version": 1,,\n}\n')
    with pytest.raises(MissionFileError, match="invalid JSON") as err:
        load_plan(path)
    assert (err.value.line, err.value.column) == (3, 16)
    assert str(err.value).startswith(f"{path}:3:16: ")


def test_load_plan_refuses_a_file_of_neither_format(tmp_path):
    with pytest.raises(MissionFileError, match="neither 'QGC WPL 110' nor"):
        load_plan(write(tmp_path, "notes.txt", "lat lon alt\n47 8 10\n"))


def test_a_refused_save_leaves_the_old_file_untouched(tmp_path):
    path = write(tmp_path, "a.waypoints", OURS_WPL)
    bad = Plan(home=(47.0, 8.0, 400.0), mission=[MissionItem.at(16, 3, 47.0, 200.0, z=10.0)])
    with pytest.raises(ValueError, match="mission\\[0\\]: field 'y': longitude 200.0"):
        save_waypoints(path, bad)
    with pytest.raises(ValueError, match="mission\\[0\\]: field 'y'"):
        save_qgc_plan(path, bad)
    assert path.read_text() == OURS_WPL
    assert [p.name for p in tmp_path.iterdir()] == ["a.waypoints"]  # no temp file left behind


def test_a_waypoints_file_would_lose_the_fence_so_saving_both_is_refused(tmp_path):
    plan = load_plan(write(tmp_path, "a.plan", json.dumps(qgc_plan_doc())))
    with pytest.raises(ValueError, match="also has fence and rally items"):
        save_waypoints(tmp_path / "a.waypoints", plan)
    assert not (tmp_path / "a.waypoints").exists()

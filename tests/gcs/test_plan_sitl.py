"""A QGroundControl ``.plan`` through a running SITL (lockstep; real processes, real UDP on
loopback): its geofence, breach return point included, and its mission upload with the
ground client and read back identical, and the vehicle enforces the fence."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from autopilot.mavlink.codec import dialect as d
from gcs_tools.client import MissionError, Vehicle
from gcs_tools.link import instance_url
from gcs_tools.missions import FENCE, MISSION, Plan, load_plan, save_qgc_plan

from .conftest import start_sitl

HOME = (47.397742, 8.545594, 488.0)  # the SITL's default home


def _plan_doc() -> dict:
    def simple(jump_id, command, frame, params):
        return {"autoContinue": True, "command": command, "doJumpId": jump_id, "frame": frame,
                "params": params, "type": "SimpleItem"}
    return {
        "fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
        "mission": {"version": 2, "firmwareType": 0, "vehicleType": 4, "cruiseSpeed": 5,
                    "hoverSpeed": 5, "plannedHomePosition": list(HOME), "items": [
                        simple(1, 22, 3, [0, 0, 0, None, HOME[0], HOME[1], 10]),
                        simple(2, 178, 2, [1, -2, -1, 0, 0, 0, 0]),  # back to the default speed
                        simple(3, 16, 3, [0, 2, 0, None, 47.3979, 8.5456, 12.5]),
                        simple(4, 20, 2, [0, 0, 0, 0, 0, 0, 0])]},
        "geoFence": {"version": 2,
                     "polygons": [{"inclusion": True, "version": 1, "polygon": [
                         [47.3960, 8.5430], [47.3995, 8.5430], [47.3995, 8.5480],
                         [47.3960, 8.5480]]}],
                     "circles": [{"inclusion": False, "version": 1,
                                  "circle": {"center": [47.3985, 8.5470], "radius": 12.5}}],
                     "breachReturn": [47.3978, 8.5457, 15.0]},
        "rallyPoints": {"version": 2, "points": []}}


def test_a_plan_with_a_fence_return_point_uploads_and_reads_back(tmp_path_factory, tmp_path):
    path = tmp_path / "field.plan"
    path.write_text(json.dumps(_plan_doc(), indent=4))
    plan = load_plan(path)
    assert plan.fence[-1].command == d.MAV_CMD_NAV_FENCE_RETURN_POINT
    assert plan.fence[-1].frame == d.MAV_FRAME_GLOBAL_RELATIVE_ALT  # as QGroundControl sends it
    with start_sitl(55, tmp_path_factory, "--lockstep") as sitl, \
            Vehicle.connect(instance_url(sitl.instance, "api", "udpout")) as v:
        # WHEN the fence (4 vertices, a circle, the return point) and the mission are uploaded
        v.upload_mission(plan.fence, FENCE)
        v.upload_mission(plan.mission, MISSION)
        # THEN both read back item for item, field for field
        fence, mission = v.download_mission(FENCE), v.download_mission(MISSION)
        assert fence == plan.fence and len(fence) == 6
        assert mission == plan.mission
        # ... the vehicle took the fence (SYS_STATUS reports it enabled)
        status = v.wait_message("SYS_STATUS", lambda m: m.onboard_control_sensors_enabled
                                & d.MAV_SYS_STATUS_GEOFENCE, timeout_s=20.0)
        assert status.onboard_control_sensors_present & d.MAV_SYS_STATUS_GEOFENCE
        # ... and saved again as a .plan, the file holds the same plan, breachReturn included
        back = tmp_path / "back.plan"
        save_qgc_plan(back, Plan(home=plan.home, mission=mission, fence=fence))
        assert json.loads(back.read_text())["geoFence"]["breachReturn"] == [47.3978, 8.5457,
                                                                             15.0]
        again = load_plan(back)
        assert (again.fence, again.mission) == (plan.fence, plan.mission)
        # a plan the vehicle would refuse is refused before anything is sent, for its reason
        bad = [replace(it, param2=0.0) if it.command == d.MAV_CMD_DO_CHANGE_SPEED else it
               for it in plan.mission]
        with pytest.raises(MissionError, match="refused before sending") as refused:
            v.upload_mission(bad, MISSION)
        assert refused.value.result == d.MAV_MISSION_INVALID_PARAM2
        assert v.download_mission(MISSION) == plan.mission  # the vehicle kept its mission

"""The scripting client (``gcs_tools.client.Vehicle``) against real SITLs over UDP: typed
results and errors, waits on simulated time, and two vehicles flown at once and recorded into
one Rerun recording, one subtree each."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rerun.chunk import RrdReader

from autopilot.mavlink.codec import dialect as d
from gcs_tools.client import CommandRefused, Vehicle, VehicleTimeout
from gcs_tools.link import instance_url
from gcs_tools.rerun_bridge import RerunBridge, open_recording

from .conftest import start_sitl


def test_typed_results_and_errors(sitl):
    with Vehicle.connect(instance_url(sitl.instance, "api", "udpout")) as v:
        assert v.sysid == sitl.sysid and v.identity == "px4"
        ack = v.request_message(d.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack.result == d.MAV_RESULT_ACCEPTED and ack.command == d.MAV_CMD_REQUEST_MESSAGE
        with pytest.raises(CommandRefused) as refused:
            v.command_long(31999)  # no such command
        assert refused.value.result == d.MAV_RESULT_UNSUPPORTED
        assert "MAV_RESULT_UNSUPPORTED" in str(refused.value)
        with pytest.raises(CommandRefused) as reason:
            v.set_mode("MISSION")  # disarmed, nothing uploaded: refused with a reason
        assert reason.value.result == d.MAV_RESULT_DENIED and reason.value.reason
        # a wait that cannot succeed gives up on simulated time and says what it waited for
        t0 = v.sim_time_s
        with pytest.raises(VehicleTimeout) as timeout:
            v.wait_altitude(50.0, sim_timeout_s=2.0)
        assert "altitude 50 m" in timeout.value.what and "simulated time" in timeout.value.what
        assert 2.0 <= v.sim_time_s - t0 < 10.0
        assert not v.armed and v.landed_state == d.MAV_LANDED_STATE_ON_GROUND


def test_two_vehicles_at_once_into_one_recording(tmp_path_factory, tmp_path, busy_machine):
    """Two SITLs (instances N, M): each client commands its own vehicle, each climbs to its
    own altitude, and one bridge records both, one subtree per system id."""
    alts = (6.0, 12.0)
    with start_sitl(62, tmp_path_factory, "--speedup", "3") as a, \
            start_sitl(63, tmp_path_factory, "--speedup", "3") as b:
        vehicles = [Vehicle.connect(instance_url(s.instance, "api", "udpout")) for s in (a, b)]
        rrd = tmp_path / "two.rrd"
        sysids = [v.sysid for v in vehicles]
        rec = open_recording(save=rrd, sysids=sysids)
        bridge = RerunBridge(rec, sysids=sysids)
        subs = [v.subscribe() for v in vehicles]
        try:
            for v, alt in zip(vehicles, alts):
                v.arm()
                v.takeoff(alt)
            for v, alt in zip(vehicles, alts):
                v.wait_altitude(alt, tol_m=0.5, sim_timeout_s=60)
            for v, alt in zip(vehicles, alts):  # each holds its own altitude, undisturbed
                home_d = v.home().pos_ned_m[2]
                assert abs((home_d - v.position_ned_m()[2]) - alt) < 0.6
            for sub in subs:
                for msg in sub.drain():
                    bridge.handle(msg)
        finally:
            for sub in subs:
                sub.close()
            bridge.close()
            rec.disconnect()
            for v in vehicles:
                v.close()
    assert sysids == [a.sysid, b.sysid] and a.sysid != b.sysid
    heights = {}
    for chunk in RrdReader(rrd).stream():
        for sysid in sysids:
            if chunk.entity_path == f"/vehicle{sysid}/position/d/value" and not chunk.is_static:
                heights.setdefault(sysid, []).extend(
                    v[0] for v in chunk.to_record_batch().column("Scalars:scalars").to_pylist())
    for sysid, alt in zip(sysids, alts):
        downs = np.array(heights[sysid])
        assert math.isclose(-downs.min(), alt, abs_tol=1.0), (sysid, downs.min())

"""Crash containment in the real node: a telemetry builder that raises is logged and counted,
its message is not sent, and the loop, the other streams and the commands go on. The
autopilot runs in this process (so the builder can be broken) against a real plant process over
UDP; a ground client on the API link watches. (A raising mode or controller is contained in the
vehicle core: tests/guidance/test_modes.py.)"""

from __future__ import annotations

import threading

from autopilot import node as node_module
from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.ports import Ports
from autopilot.node import AutopilotNode, NodeOptions
from autopilot.params import ParamStore
from autopilot.snapshot import GeoOrigin
from autopilot.vehicle import Vehicle as VehicleCore
from gcs_tools.client import Vehicle
from gcs_tools.link import instance_url
from tests.e2e.launch import free_instance

from .procs import plant_args, process


def test_a_raising_telemetry_builder_is_counted_and_the_loop_goes_on(tmp_path, monkeypatch):
    real_build = node_module.telemetry.build

    def build(mid, snap, ctx, *params):
        if mid == d.MAVLINK_MSG_ID_ATTITUDE:
            raise RuntimeError("a broken ATTITUDE builder")
        return real_build(mid, snap, ctx, *params)

    monkeypatch.setattr(node_module.telemetry, "build", build)
    n = free_instance(57)
    store = ParamStore(path=tmp_path / "params.txt")
    core = VehicleCore("six_dof", "safe_sodo", store, GeoOrigin(47.397742, 8.545594, 488.0))
    ap = AutopilotNode(core, store, NodeOptions(Ports(n)))
    stop = threading.Event()
    loop = threading.Thread(target=ap.run, args=(stop.is_set,), daemon=True)
    try:
        with process(plant_args(n, "--scenario", "sitl_six_dof"), tmp_path, "plant"):
            loop.start()
            with Vehicle.connect(instance_url(n, "api", "udpout"), timeout_s=60) as v, \
                    v.subscribe(["ATTITUDE", "LOCAL_POSITION_NED"]) as sub:
                t0 = v.sim_time_s
                v.wait_until(lambda veh: veh.sim_time_s - t0 > 5.0, "5 s of flight time",
                             sim_timeout_s=None, timeout_s=120)
                ack = v.arm()  # commands are still served
                msgs = sub.drain()
                assert ack.result == d.MAV_RESULT_ACCEPTED
                assert v.named_value("CTL_HZ") == 250.0  # the loop keeps its rate
            kinds = [m.get_type() for m in msgs]
            assert "ATTITUDE" not in kinds
            assert kinds.count("LOCAL_POSITION_NED") > 50  # 20 Hz for 5 s, the others go on
            assert ap.stats.handler_errors > 50  # every failed build counted
            assert loop.is_alive()
    finally:
        stop.set()
        loop.join(timeout=10)
        ap.close()
    assert not loop.is_alive()

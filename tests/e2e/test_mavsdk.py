"""End to end with MAVSDK (the native ``mavsdk`` 4.x package, pinned in the ``test`` extra): the
real SITL in lockstep, MAVSDK listening on the API link as a ground station, flying the whole
scripted flight through MAVSDK's own plugins: discovery, health, arm, takeoff, goto_location, a
4-waypoint mission (Mission plugin) flown to "finished", return to launch, landed and disarmed.

Tolerances (stated once, checked below): hold altitude within 0.5 m of the 10 m takeoff
altitude; the goto point reached within 1.0 m horizontally and 0.5 m vertically; every waypoint
passed within 2.5 m (its acceptance radius is 2 m, plus position-sampling slack); landed within
2 m of home, on the ground (down within 0.3 m), disarmed.

Waits are on wall time with generous limits (lockstep runs faster than real time here), each
failing with what it waited for and the SITL log tail."""

from __future__ import annotations

import asyncio
import math
import time

import numpy as np

try:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.plugins.telemetry import FlightMode, LandedState
except ImportError as exc:  # fail loudly, never skip: the client is a pinned test dependency
    raise ImportError(f"the MAVSDK client is not installed ({exc}); "
                      f"pip install -e '.[test]' installs the pinned mavsdk 4.x") from exc

from autopilot.mavlink.frames import geodetic_from_ned
from autopilot.mavlink.ports import Ports

from .launch import free_instance, log_tail, sitl_process

HOME = (47.397742, 8.545594, 488.0)  # the SITL scenario's default home (lat, lon, alt AMSL)
INSTANCE = 77  # preferred; free_instance() moves off it if its ports are busy
TAKEOFF_ALT_M = 10.0
SQUARE_NE_M = [(20.0, 20.0), (0.0, 20.0), (0.0, 0.0), (20.0, 0.0)]


async def _until(what: str, poll, predicate, timeout_s: float, proc, period_s: float = 0.05):
    """Poll ``await poll()`` until ``predicate(value)``; fail after ``timeout_s`` of wall time
    (or if the SITL died) saying what was awaited."""
    deadline = time.monotonic() + timeout_s
    value = None
    while time.monotonic() < deadline:
        assert proc.poll() is None, f"SITL exited ({proc.returncode}) while waiting for " \
                                    f"{what}:\n{log_tail(proc.log_path)}"
        value = await poll()
        if predicate(value):
            return value
        await asyncio.sleep(period_s)
    raise AssertionError(f"{what}: not within {timeout_s} s (last {value});\n"
                         f"{log_tail(proc.log_path)}")


def _ned(pv) -> np.ndarray:
    p = pv.position
    return np.array([p.north_m, p.east_m, p.down_m])


async def _fly(proc, instance: int) -> None:
    ports = Ports(instance)
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mavsdk:
        await mavsdk.add_any_connection(f"udpin://0.0.0.0:{ports.api_remote}")
        system = await mavsdk.first_autopilot(timeout_s=90.0)
        assert system is not None, f"MAVSDK found no autopilot on udpin :{ports.api_remote};" \
                                   f"\n{log_tail(proc.log_path)}"
        tel, action, mission = TelemetryAsync(system), ActionAsync(system), MissionAsync(system)

        # GIVEN a vehicle MAVSDK calls healthy: global position, home, armable
        health = await _until("health all OK", tel.health,
                              lambda h: h.is_global_position_ok and h.is_home_position_ok
                              and h.is_armable, 60.0, proc, 0.5)
        assert health.is_local_position_ok
        home = await tel.home()
        assert abs(home.latitude_deg - HOME[0]) < 1e-6 and abs(home.longitude_deg - HOME[1]) < 1e-6
        assert abs(home.absolute_altitude_m - HOME[2]) < 0.1

        # WHEN armed and told to take off to 10 m
        await action.arm()
        await _until("armed (heartbeat)", tel.armed, bool, 10.0, proc)
        await action.set_takeoff_altitude(TAKEOFF_ALT_M)
        await action.takeoff()
        # THEN it climbs there and holds within 0.5 m
        await _until("climb to 10 m", tel.position,
                     lambda p: p.relative_altitude_m > TAKEOFF_ALT_M - 0.3, 90.0, proc)
        await _until("in air", tel.in_air, bool, 10.0, proc)
        await asyncio.sleep(0.5)
        hold = []
        for _ in range(20):
            hold.append((await tel.position()).relative_altitude_m)
            await asyncio.sleep(0.1)
        assert max(abs(a - TAKEOFF_ALT_M) for a in hold) < 0.5, hold

        # WHEN sent 20 m north with goto_location (DO_REPOSITION as COMMAND_INT, AMSL altitude)
        lat, lon, alt = (float(v) for v in geodetic_from_ned(
            np.array([20.0, 0.0, -TAKEOFF_ALT_M]), *HOME))
        await action.goto_location(lat, lon, alt, 0.0)
        # THEN it gets there and settles within 1.0 m horizontally, 0.5 m vertically
        await _until("the goto point", tel.position_velocity_ned,
                     lambda pv: math.hypot(pv.position.north_m - 20.0, pv.position.east_m) < 1.0
                     and abs(pv.position.down_m + TAKEOFF_ALT_M) < 0.5
                     and math.hypot(pv.velocity.north_m_s, pv.velocity.east_m_s) < 0.3,
                     60.0, proc)

        # WHEN a 4-waypoint square is uploaded (Mission plugin) and started
        items = []
        for n, e in SQUARE_NE_M:
            la, lo, _ = geodetic_from_ned(np.array([n, e, 0.0]), *HOME)
            items.append(MissionItem(latitude_deg=float(la), longitude_deg=float(lo),
                                     relative_altitude_m=TAKEOFF_ALT_M, is_fly_through=False,
                                     acceptance_radius_m=2.0))
        await mission.upload_mission(MissionPlan(items))
        await mission.start_mission()
        # THEN MAVSDK's progress runs to finished, passing every waypoint
        closest = [math.inf] * len(SQUARE_NE_M)
        seen_current, modes = set(), set()
        deadline = time.monotonic() + 120.0
        while not await mission.is_mission_finished():
            assert time.monotonic() < deadline, f"mission not finished in 120 s; progress " \
                f"{seen_current}, closest {closest};\n{log_tail(proc.log_path)}"
            assert proc.poll() is None, f"SITL exited;\n{log_tail(proc.log_path)}"
            progress = await mission.mission_progress()
            seen_current.add(progress.current)
            modes.add(await tel.flight_mode())
            pos = _ned(await tel.position_velocity_ned())
            for i, (n, e) in enumerate(SQUARE_NE_M):
                d = float(np.linalg.norm(pos - [n, e, -TAKEOFF_ALT_M]))
                closest[i] = min(closest[i], d)
            await asyncio.sleep(0.02)
        progress = await mission.mission_progress()
        assert (progress.current, progress.total) == (4, 4), progress
        assert FlightMode.MISSION in modes, modes
        assert {1, 2, 3} <= seen_current, seen_current
        assert max(closest) < 2.5, closest

        # WHEN told to return to launch (DO_SET_MODE RTL for this identity)
        await action.return_to_launch()
        # THEN it flies home, lands and disarms itself
        await _until("return, land and disarm", tel.armed, lambda armed: not armed, 150.0,
                     proc, 0.2)
        await _until("landed state ON_GROUND", tel.landed_state,
                     lambda s: s == LandedState.ON_GROUND, 10.0, proc)
        assert not await tel.in_air()
        last = _ned(await tel.position_velocity_ned())
        assert math.hypot(last[0], last[1]) < 2.0 and abs(last[2]) < 0.3, last


def test_mavsdk_flies_the_scripted_flight(tmp_path):
    instance = free_instance(INSTANCE)
    with sitl_process(instance, tmp_path, "--lockstep") as proc:
        asyncio.run(asyncio.wait_for(_fly(proc, instance), timeout=300.0))

"""The streamed reference (HELI_REFERENCE, ``autopilot/guidance/reference_stream.py``) and the
vehicle core flying it: a sample per control instant is flown exactly (the vehicle fed the
papers' references sample by sample commands what the in-process loop's controller commands,
bit for bit), an instant between samples is extrapolated from the sample before it, the
stream says when it waits, ends and is lost; an airborne start arms in the mode chosen before
its first state, in flight at any height (no run-up), and flies the stream from t = 0."""

from __future__ import annotations

import numpy as np
import pytest

from autopilot.control.base import Reference
from autopilot.control.registry import make_controller
from autopilot.guidance.reference import Trajectory
from autopilot.guidance.reference_stream import (ReferenceSample, ReferenceStream, extrapolate,
                                                 sample_from_fields)
from autopilot.mavlink.modes import Mode
from autopilot.snapshot import GeoOrigin
from autopilot.vehicle import ACCEPTED, DENIED, Vehicle
from sitl_plant.closed_loop import run_closed_loop
from sitl_plant.scenario import load_scenario


def _ref(pos=(0.0, 0.0, -10.0), vel=(1.0, 0.0, 0.0), acc=(0.0, 0.5, 0.0), eul=(0.1, 0.0, 0.2),
         rate=(0.0, 1.0, 0.0), eacc=(0.0, 0.0, -2.0)) -> Reference:
    return Reference(*(np.array(v, dtype=float) for v in (pos, vel, acc, eul, rate, eacc)))


def test_a_sample_is_flown_exactly_and_an_instant_between_is_extrapolated():
    s = ReferenceStream()
    assert s.reference_at(0) is None and not s.waiting_for(0)  # no stream: nothing to wait for
    s.push(ReferenceSample(0, _ref()))
    s.push(ReferenceSample(4000, _ref(pos=(0.004, 0.0, -10.0))))
    assert s.reference_at(0).pos_ned_m[0] == 0.0
    got = s.reference_at(2000)  # between: the sample at 0 carried 2 ms on by its derivatives
    want = extrapolate(_ref(), 0.002)
    np.testing.assert_allclose(got.pos_ned_m, [0.002, 0.5 * 0.5 * 0.002 ** 2, -10.0])
    np.testing.assert_allclose(got.euler_rad, [0.1, 0.002, 0.2 - 0.5 * 2.0 * 0.002 ** 2])
    np.testing.assert_array_equal(got.euler_rate_radps, want.euler_rate_radps)
    assert s.extrapolated == 1
    assert s.reference_at(4000).pos_ned_m[0] == 0.004
    # a sample at or before the newest is a repeat, ignored
    assert not s.push(ReferenceSample(4000, _ref(pos=(9.0, 0, 0))))
    assert s.repeated == 1 and s.reference_at(4000).pos_ned_m[0] == 0.004


def test_the_stream_waits_for_what_it_lacks_ends_at_its_end_and_can_be_lost():
    s = ReferenceStream()
    s.push(ReferenceSample(0, _ref()))
    assert not s.waiting_for(0) and s.waiting_for(1000)  # running, nothing for 1 ms yet
    s.push(ReferenceSample(1000, _ref(), end=True))
    assert not s.waiting_for(1000) and not s.waiting_for(2000)  # the END sample: over
    assert s.reference_at(1000) is not None and s.ended(2000) and s.reference_at(2000) is None
    s.push(ReferenceSample(3000, _ref()))  # a newer sample continues it
    assert s.running and s.waiting_for(4000)
    s.lose()
    assert not s.waiting_for(4000) and s.reference_at(3000) is None
    full = ReferenceStream(max_samples=2)
    assert full.push(ReferenceSample(0, _ref())) and full.push(ReferenceSample(1, _ref()))
    assert not full.push(ReferenceSample(2, _ref())) and full.refused == 1


def test_a_sample_must_be_finite():
    with pytest.raises(ValueError, match="not finite"):
        sample_from_fields(0, [0, 0, float("nan")], [0] * 3, [0] * 3, [0] * 3, [0] * 3, [0] * 3)


def _vehicle(sc, controller: str) -> Vehicle:
    return Vehicle(sc.model.name, controller, None, GeoOrigin(47.4, 8.5, 488.0),
                   bounds=Trajectory({}, sc.trajectory.bounds) if sc.trajectory.bounds else None,
                   airborne_start=True)


def _send(v: Vehicle, sc, k: int, end: bool = False):
    t_us = k * sc.control_period_us
    r = sc.trajectory.at(t_us * 1e-6)
    return v.offboard_reference(t_us, r.pos_ned_m, r.vel_ned_mps, r.acc_ned_mps2, r.euler_rad,
                                r.euler_rate_radps, r.euler_acc_radps2, end)


@pytest.mark.parametrize("scenario, controller, n", [("cja2018_flapping", "ppc_nn", 800),
                                                     ("cja2018_flapping", "backstepping", 800),
                                                     ("ma2023_cave", "safe_sodo", 400)])
def test_the_vehicle_flying_the_stream_is_the_in_process_loop(scenario, controller, n):
    """The vehicle core fed a sample per control instant, on the plant of the in-process loop
    (float64, no wire): from its first state it arms in flight (the 2018 scenario at z = 0,
    no run-up), flies OFFBOARD / ALT_ATT and commands exactly what the in-process loop's
    controller commands."""
    sc = load_scenario(scenario)
    v = _vehicle(sc, controller)
    if v.has_position:  # the mode the airborne start arms in, chosen before its first state
        assert v.set_mode(Mode.OFFBOARD) == (ACCEPTED, "")
    plant, period = sc.make_plant(), sc.control_period_us
    lead = 5
    for k in range(lead):
        assert _send(v, sc, k) == (ACCEPTED, "")
    us = []
    for k in range(n):
        assert not v.awaits_reference(plant.t_us)
        us.append(v.tick(plant.t_us, plant.vehicle_state()).u.copy())
        plant.step(us[-1], period)
        if k + lead < n:
            _send(v, sc, k + lead, end=k + lead == n - 1)
    assert v.armed and v.mode is (Mode.OFFBOARD if v.has_position else Mode.ALT_ATT)
    assert not v.runup_active and v.setpoints.stream.extrapolated == 0
    ref = run_closed_loop(sc.make_plant(), make_controller(controller, sc.model.name),
                          sc.trajectory, n * period * 1e-6, period)
    np.testing.assert_array_equal(np.array(us), ref.u_cmd)
    # past the END sample the stream is over: no waiting; OFFBOARD falls back to HOLD
    assert not v.awaits_reference(plant.t_us)
    v.tick(plant.t_us, plant.vehicle_state())
    assert v.mode is (Mode.HOLD if v.has_position else Mode.ALT_ATT)


def test_a_running_stream_without_the_next_sample_makes_the_tick_wait():
    sc = load_scenario("cja2018_flapping")
    v = _vehicle(sc, "ppc_nn")
    plant = sc.make_plant()
    _send(v, sc, 0)
    assert not v.awaits_reference(0)
    v.tick(0, plant.vehicle_state())
    assert v.awaits_reference(1000)  # the stream runs, the sample of 1 ms is still to come
    v.reference_stream_lost(1000, 3.0)
    assert not v.awaits_reference(1000)
    assert any("reference stream lost" in text for _, text in v.drain_events())


def test_a_mode_chosen_before_the_first_state_needs_an_airborne_start():
    sc = load_scenario("ma2023_cave")
    ground = Vehicle(sc.model.name, "safe_sodo", None, GeoOrigin(47.4, 8.5, 488.0))
    assert ground.set_mode(Mode.OFFBOARD)[0] == DENIED  # no state: nothing to check it on
    v = _vehicle(sc, "safe_sodo")
    assert v.set_mode(Mode.OFFBOARD) == (ACCEPTED, "")
    # WHEN its first state comes without any setpoint THEN OFFBOARD cannot be entered: HOLD
    v.tick(0, sc.make_plant().vehicle_state())
    assert v.armed and v.mode is Mode.HOLD


def test_a_reference_for_a_model_without_horizontal_position_must_have_none():
    sc = load_scenario("cja2018_flapping")
    v = _vehicle(sc, "ppc_nn")
    result, reason = v.offboard_reference(0, [1.0, 0, -10], [0] * 3, [0] * 3, [0] * 3, [0] * 3,
                                          [0] * 3)
    assert result == DENIED and "no horizontal position" in reason

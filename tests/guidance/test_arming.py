"""Arming's rules as pure functions (``autopilot/guidance/arming.py``): the run-up ramp, home,
the pre-arm ground check and the mode armed into. (Through the vehicle: test_modes.py,
test_landing.py.)"""

import numpy as np

from autopilot.guidance import arming
from autopilot.mavlink.modes import Mode

from .test_modes import state


def test_the_runup_ramps_from_idle_to_the_ground_idle_and_stays_there():
    start_s, end_s = 1.0, 3.0
    trim = arming.trim_command("six_dof").u
    assert trim[0] > 0  # hover thrust
    at = lambda t: arming.runup_command("six_dof", t, start_s, end_s).u  # noqa: E731
    np.testing.assert_allclose(at(1.0), 0.0)
    np.testing.assert_allclose(at(2.0), trim * arming.RUNUP_FRACTION / 2)
    np.testing.assert_allclose(at(3.0), arming.ground_idle_command("six_dof").u)
    np.testing.assert_allclose(at(9.0), arming.ground_idle_command("six_dof").u)
    assert arming.ground_idle_command("six_dof").u[0] < trim[0]  # below the weight


def test_home_and_runup_at_arming_on_the_ground_and_in_the_air():
    home, in_air = arming.home_at_arming([3.0, 4.0, -0.2], in_flight=False)
    assert not in_air and list(home) == [3.0, 4.0, -0.2]
    assert arming.runup_end_s(10.0, 2.0, in_air) == 12.0
    home, in_air = arming.home_at_arming([3.0, 4.0, -20.0], in_flight=False)
    assert in_air and list(home) == [3.0, 4.0, 0.0]  # the ground below
    assert arming.runup_end_s(10.0, 2.0, in_air) is None  # the rotor is turning
    assert arming.runup_end_s(10.0, 0.0, False) is None


def test_prearm_needs_the_ground_and_an_enterable_mode():
    ok = lambda mode: None  # noqa: E731
    assert arming.prearm_problems(state(), [], Mode.HOLD, ok, True, False) == []
    up = arming.prearm_problems(state([0, 0, -5.0]), ["P out of range"], Mode.LAND, ok, True,
                                False)
    assert up == ["not on the ground (5.0 m up, 0.0 m/s)", "P out of range",
                  "cannot arm in mode LAND"]
    assert arming.prearm_problems(state(), [], Mode.MISSION, ok, True, False) == [
        "cannot arm in mode MISSION: no mission uploaded"]
    assert arming.prearm_problems(None, [], Mode.HOLD, ok, True, False) == [
        "no vehicle state received"]


def test_the_mode_armed_into():
    ok, bad = (lambda mode: None), (lambda mode: "cannot")  # noqa: E731
    assert arming.mode_after_arming(Mode.OFFBOARD, False, ok, None, True) == (Mode.OFFBOARD, "")
    assert arming.mode_after_arming(Mode.OFFBOARD, False, ok, "no setpoint", True)[0] is Mode.HOLD
    assert arming.mode_after_arming(Mode.RTL, True, ok, None, False) == (Mode.ALT_ATT, "")
    assert arming.mode_after_arming(Mode.MISSION, True, bad, None, True) == (Mode.HOLD, "")

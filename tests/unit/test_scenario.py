"""Scenario files: the papers' set-ups load with the spec's values; every kind of bad file is a
clear error naming the file and the key; nothing is half-loaded."""

from pathlib import Path

import numpy as np
import pytest

from autopilot.mavlink.scenario_file import scenario_names
from sitl_plant.scenario import ScenarioError, load_scenario


def test_the_papers_scenarios_load_with_the_spec_values():
    assert {"cja2018_flapping", "ma2023_cave"} <= set(scenario_names())
    cja = load_scenario("cja2018_flapping")
    assert cja.model.name == "flapping_attitude"
    assert cja.duration_s == 10.0 and cja.plant_dt_us == 200
    x0 = dict(zip(cja.model.state_names, cja.x0))
    assert (x0["pos_d_m"], x0["phi_rad"], x0["theta_rad"], x0["psi_rad"]) == (0.0, 0.1, 0.0, 0.1)
    assert cja.uncertainty.dv_lin_ps == -0.3
    ref = cja.trajectory.at(1.99)
    assert ref.pos_ned_m[2] == -10.0 and ref.euler_rad[0] == pytest.approx(0.2, abs=1e-6)

    cave = load_scenario("ma2023_cave")
    assert cave.model.name == "six_dof" and cave.params.mass_kg == 600.0
    assert cave.duration_s == 80.0 and cave.control_period_us == 4000
    x0 = dict(zip(cave.model.state_names, cave.x0))
    assert (x0["pos_e_m"], x0["pos_d_m"], x0["psi_rad"]) == (0.5, -9.5, 0.05)
    b = cave.trajectory.bounds_at(25.0)
    # the ceiling drops to 8.5 m altitude at t = 25 s, the floor rises to 11 m at t = 55 s
    assert b.lo[b.index("pos_d_m")] == pytest.approx(-8.5)
    assert cave.trajectory.bounds_at(55.0).hi[b.index("pos_d_m")] == pytest.approx(-11.0)


GOOD = """
[scenario]
name = "t"
model = "six_dof"
duration_s = 1.0
control_rate_hz = 250.0
plant_rate_hz = 1000.0

[plant]
preset = "light95"

[plant.initial_state]
pos_d_m = -5.0

[[disturbance]]
profile = "sinusoid"
amplitude = 0.1
freq_radps = 1.0

[reference]
pos_d_m = -5.0

[constraints.pos_d_m]
lo = -8.0
hi = -2.0
"""


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "case.toml"
    path.write_text(text)
    return path


def test_a_good_file_loads(tmp_path):
    sc = load_scenario(_write(tmp_path, GOOD))
    assert sc.params.mass_kg == 95.0 and sc.x0[2] == -5.0
    assert sc.disturbance.sample(np.array([np.pi / 2]))[0, 0] == pytest.approx(0.1)


@pytest.mark.parametrize("old,new,key,expected", [
    ('duration_s = 1.0', 'duration_s = 1.0\nspeed = 3', "scenario.speed", "unknown key"),
    ('duration_s = 1.0', 'duration_ms = 1000.0', "scenario.duration_ms", "wrong unit 'ms'"),
    ('pos_d_m = -5.0\n\n[[dist', 'pos_d_ft = -5.0\n\n[[dist', "initial_state.pos_d_ft",
     "wrong unit 'ft'"),
    ('control_rate_hz = 250.0\n', '', "scenario", "missing key(s) ['control_rate_hz']"),
    ('duration_s = 1.0', 'duration_s = nan', "scenario.duration_s", "finite"),
    ('amplitude = 0.1', 'amplitude = inf', "disturbance[0].amplitude", "finite"),
    ('amplitude = 0.1', 'amplitude = "0.1"', "disturbance[0]", "expected a number"),
    ('amplitude = 0.1', 'amplitude = [0.1, 0.2]', "disturbance[0]", "expected 1 or 8 values"),
    ('freq_radps = 1.0', 'freq_radps = 1.0\ngain = 2.0', "disturbance[0]", "gain: unknown key"),
    ('plant_rate_hz = 1000.0', 'plant_rate_hz = 300.0', "scenario.plant_rate_hz", "whole-microsecond"),
    ('plant_rate_hz = 1000.0', 'plant_rate_hz = 400.0', "scenario.plant_rate_hz", "divide"),
    ('preset = "light95"', 'preset = "heavy"', "plant.preset", "not one of"),
    ('model = "six_dof"', 'model = "quadrotor"', "", "unknown model"),
    ('hi = -2.0', 'hi = [{ kind = "ramp" }]', "constraints.pos_d_m.hi[0]", "unknown kind"),
    ('[reference]\npos_d_m', '[reference]\naltitude_m', "reference.altitude_m", "unknown channel"),
])
def test_each_kind_of_bad_file_names_the_file_the_key_and_the_expectation(tmp_path, old, new,
                                                                          key, expected):
    assert old in GOOD
    path = _write(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(ScenarioError) as exc:
        load_scenario(path)
    msg = str(exc.value)
    assert str(path) in msg and key in msg and expected in msg, msg


def test_not_toml_and_missing_file_are_clear_errors(tmp_path):
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(_write(tmp_path, "[scenario\nname="))
    with pytest.raises(ScenarioError, match="no such scenario file.*ma2023_cave"):
        load_scenario("no_such_scenario")


def test_nothing_is_half_loaded(tmp_path):
    # GIVEN a file whose last section is broken
    path = _write(tmp_path, GOOD.replace("hi = -2.0", "hi = nan"))
    # WHEN it is loaded THEN nothing is returned, and the same loader still loads the good file
    # to exactly what a fresh load gives (no state leaks from the failed attempt)
    with pytest.raises(ScenarioError):
        load_scenario(path)
    good = _write(tmp_path, GOOD)
    a, b = load_scenario(good), load_scenario(good)
    np.testing.assert_array_equal(a.x0, b.x0)
    assert a.params == b.params and a.limits.hi.tolist() == b.limits.hi.tolist()

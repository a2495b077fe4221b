"""One loader of scenario files for every process (``autopilot.mavlink.scenario_file``): the
plant (``sitl_plant.scenario``), the autopilot (``python -m autopilot --scenario-file``) and the
ground tools (``heli-gcs fly-scenario``) read the same rates, reference and bounds from a file,
and a bad file is the same clear error wherever it is read."""

from __future__ import annotations

import argparse
import fnmatch
import tomllib
from pathlib import Path

import numpy as np
import pytest

from autopilot.__main__ import scenario_settings
from autopilot.mavlink.codec import DIALECT_XML
from autopilot.mavlink.scenario_file import (SCENARIO_DIR, ScenarioError, find_scenario,
                                             read_scenario_file, scenario_names)
from gcs_tools.scenario_flight import load_reference
from sitl_plant import scenario as plant_scenario
from sitl_plant.launcher import build_commands
from sitl_plant.scenario import load_scenario

TIMES_S = (0.0, 0.37, 2.0, 4.1, 16.0, 25.0, 55.0)


@pytest.mark.parametrize("name", scenario_names())
def test_plant_autopilot_and_ground_read_the_same_scenario(name):
    path = SCENARIO_DIR / f"{name}.toml"
    plant = load_scenario(path)
    shared = read_scenario_file(path)
    ap = scenario_settings(str(path), None, None)
    # the rates: the plant's control period is the autopilot's CTL_RATE_HZ
    assert ap.model == shared.model == plant.model.name
    assert ap.control_rate_hz == shared.control_rate_hz == plant.control_rate_hz
    assert shared.control_period_us == plant.control_period_us
    assert shared.plant_dt_us == plant.plant_dt_us and shared.duration_s == plant.duration_s
    # the bounds and the reference, evaluated, value and derivatives
    ground = load_reference(str(path)) if shared.reference else None
    for t in TIMES_S:
        if plant.trajectory.bounds:
            a, b = plant.trajectory.bounds_at(t), ap.bounds.bounds_at(t)
            assert a.names == b.names
            for field in ("lo", "hi", "lo_rate", "hi_rate"):
                np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
        else:
            assert ap.bounds is None
        if ground is not None:
            want = plant.trajectory.at(t)
            got = ap.attitude_reference.at(t)
            np.testing.assert_array_equal(want.euler_rad, got.euler_rad)
            np.testing.assert_array_equal(want.euler_acc_radps2, got.euler_acc_radps2)
            streamed = ground.at(t)
            np.testing.assert_array_equal(want.pos_ned_m, [streamed[c][0] for c in
                                                           ("pos_n_m", "pos_e_m", "pos_d_m")])
            np.testing.assert_array_equal(want.euler_rate_radps,
                                          [streamed[c][1] for c in
                                           ("phi_rad", "theta_rad", "psi_rad")])


def test_the_papers_rates():
    assert read_scenario_file(SCENARIO_DIR / "cja2018_flapping.toml").control_rate_hz == 1000.0
    assert read_scenario_file(SCENARIO_DIR / "ma2023_cave.toml").control_rate_hz == 250.0


def test_an_explicit_rate_overrides_the_scenarios_and_the_model_must_match():
    path = str(SCENARIO_DIR / "cja2018_flapping.toml")
    assert scenario_settings(path, None, 500.0).control_rate_hz == 500.0
    assert scenario_settings(path, "flapping_attitude", None).control_rate_hz == 1000.0
    with pytest.raises(ValueError, match="--model six_dof does not match .*flapping_attitude"):
        scenario_settings(path, "six_dof", None)
    no_file = scenario_settings(None, None, None)
    assert (no_file.model, no_file.control_rate_hz, no_file.bounds) == ("six_dof", None, None)


BAD_RATE = (SCENARIO_DIR / "cja2018_flapping.toml").read_text().replace(
    "control_rate_hz = 1000.0", "control_rate_hz = 300.0")


def test_a_bad_file_is_the_same_clear_error_in_every_process(tmp_path):
    path = tmp_path / "bad_rate.toml"
    path.write_text(BAD_RATE)
    messages = []
    for read in (load_scenario, read_scenario_file, lambda p: scenario_settings(str(p), None, None),
                 lambda p: load_reference(str(p))):
        with pytest.raises(ScenarioError) as exc:
            read(path)
        messages.append(str(exc.value))
    assert len(set(messages)) == 1, messages
    assert str(path) in messages[0] and "scenario.control_rate_hz" in messages[0]
    assert "whole-microsecond" in messages[0]
    assert plant_scenario.ScenarioError is ScenarioError  # one error type to catch


def test_the_launcher_passes_an_explicit_rate_to_both_processes_and_none_otherwise():
    args = argparse.Namespace(lockstep=True, speedup=1.0, instance=3, seed=None, home=None,
                              identity="generic", controller=None, control_rate_hz=None)
    cmds = build_commands(args, "x.toml", "flapping_attitude")
    assert not any("--control-rate-hz" in c for c in cmds.values())
    args.control_rate_hz = 500.0
    cmds = build_commands(args, "x.toml", "flapping_attitude")
    for cmd in cmds.values():
        assert cmd[cmd.index("--control-rate-hz") + 1] == "500.0"


def test_a_scenario_says_whether_it_starts_in_flight_else_its_height_does(tmp_path):
    """``[scenario] start``: the papers' files say "in_flight" (the 2018 one starts at z = 0,
    which the height rule would call a ground start); without it, more than 0.5 m above the
    ground plane is a start in flight. The plant process and the launcher (which arms the
    autopilot at its first state) read this one property."""
    assert load_scenario("cja2018_flapping").starts_in_flight
    assert load_scenario("ma2023_cave").starts_in_flight
    assert load_scenario("hover_gusts").starts_in_flight  # 10 m up, the file does not say
    assert not load_scenario("sitl_six_dof").starts_in_flight  # on the ground at home
    text = (SCENARIO_DIR / "cja2018_flapping.toml").read_text()
    no_key = tmp_path / "no_start.toml"
    no_key.write_text("\n".join(ln for ln in text.splitlines() if not ln.startswith("start =")))
    assert read_scenario_file(no_key).start is None
    assert not load_scenario(no_key).starts_in_flight  # z(0) = 0: by height, the ground
    bad = tmp_path / "bad_start.toml"
    bad.write_text(text.replace('start = "in_flight"', 'start = "hovering"'))
    with pytest.raises(ScenarioError, match=r"scenario\.start: 'hovering' is not one of"):
        load_scenario(bad)


def test_a_scenario_is_found_by_name_the_same_way_by_every_process(tmp_path, monkeypatch):
    """``find_scenario`` is the one rule: an existing file is itself, a bare name (``.toml``
    optional) is a shipped scenario; the plant and the ground tool both find through it."""
    cave = SCENARIO_DIR / "ma2023_cave.toml"
    assert find_scenario("ma2023_cave") == cave == find_scenario("ma2023_cave.toml")
    own = tmp_path / "ma2023_cave.toml"
    own.write_text(cave.read_text())
    assert find_scenario(own) == own  # a path is the file it names
    monkeypatch.chdir(tmp_path)
    assert find_scenario("ma2023_cave.toml") == Path("ma2023_cave.toml")  # here, not shipped
    assert load_reference("cja2018_flapping").duration_s == load_scenario(
        "cja2018_flapping").duration_s
    for missing in ("nowhere", "sub/ma2023_cave", "nowhere.toml"):
        with pytest.raises(ScenarioError, match=r"no such scenario file \(shipped scenarios: "
                                                r".*'ma2023_cave'"):
            find_scenario(missing)


def test_the_shipped_files_the_loaders_read_are_package_data():
    """An installed (not editable) tree has the shipped scenarios and the dialect: every file
    the loaders read from the package matches a package-data pattern of pyproject.toml."""
    root = Path(__file__).resolve().parents[2]
    data = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"][
        "package-data"]
    patterns = [f"{pkg}/{pattern}" for pkg, pats in data.items() for pattern in pats]
    files = sorted(SCENARIO_DIR.glob("*.toml")) + [DIALECT_XML]
    assert len(files) >= 6
    for f in files:
        rel = f.relative_to(root).as_posix()
        assert any(fnmatch.fnmatchcase(rel, p) for p in patterns), f"{rel} is not package data"

"""The parameter table and its store: validation, atomic persistence, a damaged file, the
cross-field rules."""

import math
import os

import pytest

from autopilot import params
from autopilot.params import TABLE, ParamRejected, ParamStore, check


def test_table_is_well_formed():
    # GIVEN the declarative table
    names = [p.name for p in TABLE]
    # THEN names are unique, MAVLink-sized ASCII, indices stable and sorted, defaults in range
    assert len(set(names)) == len(names)
    assert all(len(n) <= 16 and n.isascii() and n == n.upper() for n in names)
    idx = [p.index for p in TABLE]
    assert idx == sorted(idx) and len(set(idx)) == len(idx)
    assert not set(idx) & {i for i, _ in params.RETIRED}
    for p in TABLE:
        assert p.type in ("float", "int")
        assert p.lo <= p.default <= p.hi, p.name
        assert p.description and p.group
    for name in ("CTL_RATE_HZ", "CTL_CONTROLLER", "MIS_TAKEOFF_ALT", "RTL_RETURN_ALT",
                 "MPC_XY_CRUISE", "MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_DN", "NAV_ACC_RAD",
                 "COM_OF_LOSS_T", "LND_SPEED", "COM_DISARM_LAND"):
        assert name in names
    s = ParamStore()
    assert (s.get("CTL_RATE_HZ"), s.get("MIS_TAKEOFF_ALT"), s.get("RTL_RETURN_ALT"),
            s.get("NAV_ACC_RAD"), s.get("LND_SPEED")) == (250, 10, 15, 2, 0.7)
    assert check(s, "six_dof") == [] and check(s, "flapping_attitude") == []


def test_controller_lists_name_registered_controllers():
    from autopilot.control.registry import controller_names
    for model, names in params.CONTROLLERS.items():
        assert sorted(names) == controller_names(model)
    assert params.CONTROLLERS["six_dof"][0] == "safe_sodo"
    assert params.CONTROLLERS["flapping_attitude"][0] == "ppc_nn"
    s = ParamStore()
    s.set("CTL_CONTROLLER", params.controller_index("six_dof", "hover"))
    assert params.controller_name(s, "six_dof") == "hover"
    assert check(s, "flapping_attitude")  # index 5 has no controller for the small model
    with pytest.raises(ValueError):
        params.controller_index("six_dof", "backstepping")


@pytest.mark.parametrize("name, value, kind", [
    ("CTL_RATE_HZ", 100, ParamRejected.OUT_OF_RANGE),
    ("CTL_RATE_HZ", 250.5, ParamRejected.WRONG_TYPE),
    ("LND_SPEED", math.nan, ParamRejected.NOT_FINITE),
    ("LND_SPEED", math.inf, ParamRejected.NOT_FINITE),
    ("NO_SUCH_PARAM", 1.0, ParamRejected.UNKNOWN),
])
def test_refused_values_leave_the_store_unchanged(name, value, kind):
    s = ParamStore()
    before = s.values()
    with pytest.raises(ParamRejected) as e:
        s.set(name, value)
    assert e.value.kind == kind and str(e.value)
    assert s.values() == before


def test_float32_rounded_bounds_are_accepted():
    # GIVEN a client that echoes a bound as float32 (0.2 -> 0.200000003, 3.0 exact)
    import numpy as np
    s = ParamStore()
    assert s.set("LND_SPEED", float(np.float32(0.2))) == pytest.approx(0.2)
    assert s.set("CTL_RATE_HZ", 2000.0) == 2000


def test_values_persist_across_a_restart(tmp_path):
    path = tmp_path / "params.txt"
    s = ParamStore(path=path)
    s.set("MIS_TAKEOFF_ALT", 25.0)
    s.set("CTL_RATE_HZ", 500)
    s2 = ParamStore(path=path)
    assert s2.get("MIS_TAKEOFF_ALT") == 25.0 and s2.get("CTL_RATE_HZ") == 500
    assert s2.load_problems == []
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]


def test_a_kill_between_write_and_rename_keeps_the_old_file(tmp_path, monkeypatch):
    # GIVEN a saved value
    path = tmp_path / "params.txt"
    s = ParamStore(path=path)
    s.set("MIS_TAKEOFF_ALT", 25.0)
    old = path.read_bytes()

    # WHEN the process dies after writing the temporary file, before the rename
    def killed(src, dst):
        raise OSError("killed before rename")

    monkeypatch.setattr(params.os, "replace", killed)
    with pytest.raises(params.ParamNotPersisted):
        s.set("MIS_TAKEOFF_ALT", 30.0)
    monkeypatch.undo()

    # THEN the file is the old one, complete, and loads
    assert path.read_bytes() == old
    assert ParamStore(path=path).get("MIS_TAKEOFF_ALT") == 25.0


def test_a_damaged_file_is_reported_and_ignored_entry_by_entry(tmp_path):
    path = tmp_path / "params.txt"
    path.write_text("# comment\nMIS_TAKEOFF_ALT 12.5\nGARBAGE LINE WITH WORDS\n"
                    "NOT_A_PARAM 3\nCTL_RATE_HZ 99999\nLND_SPEED abc\nRTL_RETURN_ALT 40\n"
                    "\x00\xff\n")
    s = ParamStore(path=path)
    assert s.get("MIS_TAKEOFF_ALT") == 12.5 and s.get("RTL_RETURN_ALT") == 40
    assert s.get("CTL_RATE_HZ") == 250 and s.get("LND_SPEED") == 0.7
    text = "\n".join(s.load_problems)
    assert "GARBAGE" in text and "NOT_A_PARAM" in text and "CTL_RATE_HZ" in text
    assert "LND_SPEED" in text and len(s.load_problems) == 5


def test_cross_field_rule_landing_speed_within_descent_limit():
    s = ParamStore()
    s.set("MPC_Z_VEL_MAX_DN", 0.5)
    problems = check(s)
    assert len(problems) == 1 and "LND_SPEED" in problems[0]


def test_generated_docs_list_every_parameter():
    text = params.table_markdown()
    assert all(f"| {p.name} |" in text for p in TABLE)


def test_the_vehicle_reads_parameter_changes_through_the_store():
    # GIVEN the store the node hands to the vehicle core, WHEN a parameter is set,
    # THEN the vehicle's reader sees the new value (not the table default)
    from autopilot.params import ParamStore
    from autopilot.vehicle import ParamReader
    store = ParamStore()
    reader = ParamReader(store)
    assert reader["MPC_XY_CRUISE"] == 5.0
    store.set("MPC_XY_CRUISE", 7.5)
    assert reader["MPC_XY_CRUISE"] == 7.5

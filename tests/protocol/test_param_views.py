"""The parameter table as the one source: every name the code reads is declared, the typed views
take their defaults from the table and follow a PARAM_SET, a reboot-required parameter is
announced, a combination an ``on_set`` rule forbids is refused as the server refuses a range
error, and the exported metadata carries the reboot flag."""

import ast
import importlib
import json
import math
import pkgutil
from pathlib import Path

import pytest

import autopilot
from autopilot import params
from autopilot.failsafe import FailsafeParams
from autopilot.guidance.setpoint_filter import ShaperLimits
from autopilot.mavlink.codec import dialect as d
from autopilot.param_views import VIEWS, ParamReader, TypedView, param
from autopilot.params import TABLE, ParamRejected, ParamStore
from autopilot.protocol.param_server import ParamServer
from protocol_link import link, make_link  # noqa: F401  (fixtures)

REAL32 = d.MAV_PARAM_TYPE_REAL32
ROOT = Path(autopilot.__file__).resolve().parent.parent
DECLARED = {p.name for p in TABLE}
# a string that looks like a parameter name: subsystem prefix, underscore, upper case
LOOKS_LIKE_PARAM = __import__("re").compile(r"^[A-Z][A-Z0-9]{0,5}_[A-Z0-9_]{2,}$")
# calls whose string arguments are parameter names: the store's methods (on something named
# *param*/*store*), and the reader's, the ground client's and the examples' helpers
STORE_CALLS = {"get", "get_int", "set", "spec", "validate", "index_of"}
PARAM_CALLS = {"param", "get_param", "set_param", "_param", "_set_param"}


def _all_autopilot_modules():
    for info in pkgutil.walk_packages(autopilot.__path__, "autopilot."):
        if info.name != "autopilot.__main__":
            importlib.import_module(info.name)


def _param_reads(path: Path):
    """(line, name) of every string literal read as a parameter in ``path``: the index of a
    subscript on something named ``*param*``/``*store*``, or an argument of a call in
    ``PARAM_CALLS`` or of a store method (``STORE_CALLS``) on such a thing."""
    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        strings = []
        if isinstance(node, ast.Subscript) and isinstance(node.slice, ast.Constant):
            owner = ast.unparse(node.value).lower()
            if "param" in owner or "store" in owner:
                strings.append(node.slice)
        elif isinstance(node, ast.Call):
            f = node.func
            fname = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
            owner = ast.unparse(f.value).lower() if isinstance(f, ast.Attribute) else ""
            if fname in PARAM_CALLS or (fname in STORE_CALLS and ("param" in owner
                                                                   or "store" in owner)):
                strings += [a for a in node.args if isinstance(a, ast.Constant)]
        for s in strings:
            if isinstance(s.value, str) and LOOKS_LIKE_PARAM.match(s.value):
                yield s.lineno, s.value


def test_every_parameter_name_read_in_the_code_is_declared_in_the_table():
    # GIVEN every Python file of the flight software, the ground tools, the plant, the examples
    files = [p for d_ in ("autopilot", "gcs_tools", "sitl_plant", "examples", "benchmarks")
             for p in sorted((ROOT / d_).rglob("*.py"))]
    reads = {(str(f.relative_to(ROOT)), line, name) for f in files
             for line, name in _param_reads(f)}
    # THEN the scan sees the reads we know of (it cannot pass by finding nothing) ...
    names_read = {name for _, _, name in reads}
    assert {"LND_SPEED", "MIS_TAKEOFF_ALT", "CTL_RATE_HZ", "MAV_SIGN_REQ", "NAV_ACC_RAD",
            "COM_OF_LOSS_T", "CTL_CONTROLLER", "MPC_XY_CRUISE"} <= names_read
    # ... and every one of them is a row of the table
    undeclared = sorted((f, line, name) for f, line, name in reads if name not in DECLARED)
    assert undeclared == []


def test_every_cross_field_rule_reads_only_its_declared_names():
    # GIVEN each rule, evaluated with a getter that refuses any name the rule does not list
    for rule in params.RULES:
        assert set(rule.names) <= DECLARED, rule.names

        def get(name, rule=rule):
            assert name in rule.names, f"{rule.problem.__name__} reads {name} undeclared"
            return float(params.ParamStore().spec(name).default)
        # THEN at the defaults it is satisfied for every model, and reads only its names
        for model in (None, *params.CONTROLLERS):
            assert not rule.problem(get, model)
    assert params.check(ParamStore(), "nonexistent_model")  # an unknown model is a problem


def test_every_view_reads_only_declared_names_and_has_no_default_of_its_own():
    # GIVEN every typed view of the autopilot (all modules imported: each registers its views)
    _all_autopilot_modules()
    assert {FailsafeParams, ShaperLimits} <= set(VIEWS)
    store = ParamStore()
    for view in VIEWS:
        fields_ = view.param_fields()
        assert fields_, f"{view.__name__} reads no parameter"
        built, default = view.from_params(store), view()
        for field_name, (name, convert) in fields_.items():
            # THEN each field names a declared parameter, and its default is the table's
            assert name in DECLARED, (view.__name__, name)
            spec = store.spec(name)
            assert getattr(default, field_name) == convert(spec.default), (view, field_name)
            assert getattr(built, field_name) == convert(store.get(name))
    # and a view cannot be written with an undeclared name, nor a reader read one
    with pytest.raises(KeyError, match="NO_SUCH_PARAM"):
        param("NO_SUCH_PARAM")
    with pytest.raises(KeyError, match="MPC_XY_CRUSE"):
        ParamReader(store)["MPC_XY_CRUSE"]


def test_typed_views_follow_a_param_set_and_are_rebuilt_only_after_a_change(link, tmp_path):
    # GIVEN the store, its parameter server on a link, and a reader with its two views
    store = ParamStore(path=tmp_path / "params.txt", model="six_dof")
    server = ParamServer(store, link.send)
    reader = ParamReader(store)
    limits, failsafe = reader.view(ShaperLimits), reader.view(FailsafeParams)
    assert (limits.cruise_mps, failsafe.dl_loss_t_s) == (5.0, 10.0)
    assert reader.view(ShaperLimits) is limits  # nothing changed: the same object
    # WHEN a GCS sets a shaper limit, a yaw rate in deg/s and a failsafe action
    for name, value in (("MPC_XY_CRUISE", 7.5), ("MPC_YAWRAUTO_MAX", 90.0),
                        ("NAV_DLL_ACT", 2.0), ("COM_DL_LOSS_T", 4.0)):
        server.on_message(0.0, link.encode("param_set", 1, 1, name.encode(), value, REAL32))
    assert [m.param_id for m in link.take("PARAM_VALUE")] == [
        "MPC_XY_CRUISE", "MPC_YAWRAUTO_MAX", "NAV_DLL_ACT", "COM_DL_LOSS_T"]
    # THEN the views read the new values, converted once (deg/s -> rad/s, an int action)
    limits2, failsafe2 = reader.view(ShaperLimits), reader.view(FailsafeParams)
    assert limits2 is not limits and limits2.cruise_mps == 7.5
    assert limits2.yaw_rate_radps == pytest.approx(math.pi / 2)
    assert failsafe2.dll_act == 2 and isinstance(failsafe2.dll_act, int)
    assert failsafe2.dl_loss_t_s == 4.0
    # and a refused set changes nothing, so the views stay what they were
    server.on_message(0.0, link.encode("param_set", 1, 1, b"MPC_XY_CRUISE", 99.0, REAL32))
    assert link.take("PARAM_ERROR") and reader.view(ShaperLimits) is limits2


@pytest.fixture
def two_links(link, make_link, tmp_path):
    """A flapping_attitude store (CTL_CONTROLLER 0..2 name controllers) behind a server whose
    broadcast reaches the sender's link and a second GCS link."""
    store = ParamStore(path=tmp_path / "params.txt", model="flapping_attitude")
    other = make_link()

    def broadcast(msg):
        link.send(msg)
        other.send(msg)

    return store, ParamServer(store, link.send, broadcast), other


def test_setting_a_reboot_required_parameter_says_so_on_every_link(link, two_links):
    store, server, other = two_links
    assert store.spec("CTL_CONTROLLER").reboot_required
    assert "CTL_CONTROLLER" in [p.name for p in TABLE if p.reboot_required]
    # WHEN a GCS selects another controller (hover, index 2 of flapping_attitude's list)
    server.on_message(0.0, link.encode("param_set", 1, 1, b"CTL_CONTROLLER", 2.0, REAL32))
    # THEN every link gets the warning, then the new value
    for gcs in (link, other):
        got = gcs.take()
        assert [m.get_type() for m in got] == ["STATUSTEXT", "PARAM_VALUE"]
        assert got[0].text == "CTL_CONTROLLER: reboot required to apply"
        assert got[0].severity == d.MAV_SEVERITY_WARNING
        assert got[1].param_id == "CTL_CONTROLLER" and got[1].param_value == 2.0
    assert store.get("CTL_CONTROLLER") == 2
    # an unchanged value and an ordinary parameter bring no such warning
    server.on_message(0.0, link.encode("param_set", 1, 1, b"CTL_CONTROLLER", 2.0, REAL32))
    server.on_message(0.0, link.encode("param_set", 1, 1, b"MPC_XY_CRUISE", 6.0, REAL32))
    assert link.take("STATUSTEXT") == [] and len(link.take("PARAM_VALUE")) == 2


def test_a_combination_an_on_set_rule_forbids_is_refused_like_a_range_error(link, two_links,
                                                                             tmp_path):
    store, server, other = two_links
    server.on_message(0.0, link.encode("param_set", 1, 1, b"MIS_TAKEOFF_ALT", 20.0, REAL32))
    link.take(), other.take()
    file_before = (tmp_path / "params.txt").read_bytes()
    values_before = store.values()
    # WHEN a GCS sets CTL_CONTROLLER 5: in the table's range (six_dof's list), but
    # flapping_attitude has fewer controllers
    assert store.spec("CTL_CONTROLLER").hi >= 5 > len(params.CONTROLLERS["flapping_attitude"])
    server.on_message(1.0, link.encode("param_set", 1, 1, b"CTL_CONTROLLER", 5.0, REAL32))
    # THEN the sender gets PARAM_ERROR VALUE_OUT_OF_RANGE, the reason, the unchanged value
    (err,) = link.take("PARAM_ERROR")
    assert err.param_id == "CTL_CONTROLLER" and err.param_index == -1
    assert err.error == d.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE
    assert (err.target_system, err.target_component) == (245, 190)
    text = "".join(t.text for t in link.take("STATUSTEXT"))
    assert "CTL_CONTROLLER 5" in text and "ppc_nn, backstepping, hover" in text
    (echo,) = link.take("PARAM_VALUE")
    assert echo.param_value == 0.0 and link.take() == []
    # and nothing changed anywhere: not the value, the file, nor the other link
    assert other.take() == [] and store.values() == values_before
    assert (tmp_path / "params.txt").read_bytes() == file_before
    # an arming-only rule is accepted on set and reported by check (edits go one at a time)
    store.set("MPC_Z_VEL_MAX_DN", 0.5)
    assert any("LND_SPEED" in p for p in params.check(store, "flapping_attitude"))


def test_a_file_entry_an_on_set_rule_forbids_is_reported_and_the_default_kept(tmp_path):
    # GIVEN a file written for six_dof (controller 5, hover) loaded for flapping_attitude
    path = tmp_path / "params.txt"
    path.write_text("CTL_CONTROLLER 5\nMIS_TAKEOFF_ALT 12\n")
    store = ParamStore(path=path, model="flapping_attitude")
    # THEN the start goes on with the model's default controller and says why
    assert store.get("CTL_CONTROLLER") == 0 and store.get("MIS_TAKEOFF_ALT") == 12
    assert len(store.load_problems) == 1 and "CTL_CONTROLLER 5" in store.load_problems[0]
    assert params.controller_name(store, "flapping_attitude") == "ppc_nn"
    assert ParamStore(path=path, model="six_dof").get("CTL_CONTROLLER") == 5


def test_the_exported_metadata_carries_ranges_and_the_reboot_flag(tmp_path):
    meta = params.metadata()
    rows = {r["name"]: r for r in meta["parameters"]}
    assert meta["version"] == 1 and set(rows) == DECLARED
    assert rows["CTL_CONTROLLER"]["rebootRequired"] is True
    assert [n for n, r in rows.items() if r.get("rebootRequired")] == [
        p.name for p in TABLE if p.reboot_required]
    lnd = rows["LND_SPEED"]
    assert (lnd["type"], lnd["units"], lnd["default"], lnd["min"], lnd["max"]) == (
        "Float", "m/s", 0.7, 0.2, 3.0)
    assert rows["NAV_DLL_ACT"]["type"] == "Int32"
    hi = max(len(names) for names in params.CONTROLLERS.values()) - 1
    assert f"| CTL_CONTROLLER | int | 0 | 0 .. {hi} |  | control | yes |" in params.table_markdown()
    # the autopilot's command line writes the same as JSON
    from autopilot.__main__ import main
    out = tmp_path / "parameters.json"
    assert main(["--param-metadata", str(out)]) == 0
    assert json.loads(out.read_text()) == json.loads(json.dumps(meta))


def test_a_view_of_a_plain_mapping_takes_the_table_default_for_a_missing_name():
    assert ShaperLimits.from_params({"MPC_XY_CRUISE": 3.0}).cruise_mps == 3.0
    assert ShaperLimits.from_params({}).descent_mps == store_default("MPC_Z_VEL_MAX_DN")
    assert FailsafeParams.from_params(None) == FailsafeParams()
    # and a plain mapping's value outside the table's range is a problem the reader names
    problems = ParamReader({"MPC_XY_CRUISE": 0.0, "NOT_A_PARAM": 1}).problems()
    assert any("MPC_XY_CRUISE" in p and "outside" in p for p in problems)
    assert any("NOT_A_PARAM" in p for p in problems)


def store_default(name: str) -> float:
    return ParamStore().spec(name).default


def test_a_view_class_is_a_frozen_dataclass_registered_once():
    assert VIEWS.count(ShaperLimits) == 1 and issubclass(ShaperLimits, TypedView)
    with pytest.raises(Exception):
        ShaperLimits().cruise_mps = 1.0  # frozen
    with pytest.raises(ParamRejected):
        ParamStore(model="flapping_attitude").set(
            "CTL_CONTROLLER", len(params.CONTROLLERS["flapping_attitude"]))  # one past its list


def test_the_vehicle_flies_with_limits_that_follow_a_param_set(link):
    # GIVEN a vehicle core on the node's kind of store, armed and climbing to 20 m
    import numpy as np

    from autopilot.control.base import ActuatorCmd, Diag, VehicleState
    from autopilot.snapshot import GeoOrigin
    from autopilot.vehicle import Vehicle

    class Recorder:  # a controller that records what the vehicle asks of it
        def __init__(self):
            self.refs = []

        def reset(self, t_s, x):
            pass

        def update(self, t_s, x, ref):
            self.refs.append(ref)
            return ActuatorCmd(np.array([5886.0, 250.0, 0.0, 0.0]), ("t_mr_n", "t_tr_n",
                                                                       "cyc_a", "cyc_b")), Diag({})

    store = ParamStore(model="six_dof")
    store.set("H_RSC_RUNUP_TIME", 0.0)
    server = ParamServer(store, link.send)
    v = Vehicle("six_dof", "hover", store, GeoOrigin(47.0, 8.0, 500.0))
    v.controller = rec = Recorder()
    at_rest = VehicleState(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(2))
    t_us = 4000
    v.tick(t_us, at_rest)
    assert v.arm() == (0, "") and v.takeoff(20.0)[0] == 0

    def climb_rate_after(n_ticks):
        nonlocal t_us
        for _ in range(n_ticks):
            t_us += 4000
            v.tick(t_us, at_rest)
        return -rec.refs[-1].vel_ned_mps[2]

    # THEN the reference climbs at MPC_Z_VEL_MAX_UP (3 m/s), the same limits object each tick
    assert climb_rate_after(1000) == pytest.approx(3.0, rel=0.02)
    limits = v.shaper.limits
    climb_rate_after(10)
    assert v.shaper.limits is limits and limits.climb_mps == 3.0
    # WHEN a GCS lowers the climb rate, THEN the next ticks climb at the new rate
    server.on_message(0.0, link.encode("param_set", 1, 1, b"MPC_Z_VEL_MAX_UP", 1.0, REAL32))
    assert link.take("PARAM_VALUE")[0].param_value == 1.0
    assert climb_rate_after(750) == pytest.approx(1.0, rel=0.02)
    assert v.shaper.limits.climb_mps == 1.0

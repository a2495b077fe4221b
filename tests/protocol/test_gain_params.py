"""The controllers' main gains as parameters (``autopilot/params_gains.py``,
``autopilot/control/gain_params.py``): their defaults are the papers' values the controllers
flew before, every row is read by a controller's view, a value outside a row's range or a
combination a stability rule forbids is refused over MAVLink with the old value kept, the
registry builds a controller with the store's gains, and a set gain reaches the running
controller's compiled record in place, without recompiling, while a reboot-required one waits.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from autopilot.control.backstepping import BacksteppingGains
from autopilot.control.base import Reference, VehicleState
from autopilot.control.gain_params import GainView, LiveGains
from autopilot.control.ppc_nn import PpcNnGains
from autopilot.control.ppc_nn_6dof import PpcNn6DofGains
from autopilot.control.registry import make_controller, registered
from autopilot.control.safe_sodo import SafeSodoGains
from autopilot.mavlink.codec import dialect as d
from autopilot.param_views import VIEWS, ParamReader
from autopilot.params import ParamRejected, ParamStore
from autopilot.params_gains import GAIN_RULES, GAIN_TABLE
from autopilot.protocol.param_server import ParamServer
from protocol_link import link, make_link  # noqa: F401  (fixtures)

REAL32 = d.MAV_PARAM_TYPE_REAL32
GAIN_VIEWS = [v for v in VIEWS if issubclass(v, GainView)]

# The papers' values as the controllers used them before the gains became parameters (spec
# paper-cja2018-flapping-ppc.md 4.5 and 6, paper-ma2023-spa-sodo.md 9; the 6-DOF combination's
# own): written out here, on purpose, so that a changed table default fails this test.
PAPER = {
    PpcNnGains: dict(k_a_ps=(2.0, 3.0, 3.0, 2.0), k_vr_ps=(3.0, 5.0), k_pq_ps=(10.0, 10.0),
                     k_ab_ps=(20.0, 20.0), cmd_filter_tau_s=0.01, do_gain_vr_ps=10.0,
                     do_gain_pq_ps=10.0, do_gain_ab_ps=20.0, nn_gain_vr=2.0, nn_gain_pq=2.0,
                     nn_gain_ab=0.5, rho0_z_m=15.0, rho0_att_rad=(15.0, 15.0, 15.0),
                     rho_inf_z_m=1.0, rho_inf_att_rad=(1.0, 1.0, 1.0), ppf_decay_per_s=1.0),
    BacksteppingGains: dict(k_a_ps=(2.0, 3.0, 3.0, 2.0), k_vr_ps=(3.0, 5.0),
                            k_pq_ps=(10.0, 10.0), k_ab_ps=(20.0, 20.0), cmd_filter_tau_s=0.01),
    SafeSodoGains: dict(k1_ps=(1.0, 1.0, 1.2), k2_ps=(2.0, 2.0, 2.5), k3_ps=(3.0, 3.0, 3.0),
                        k4_ps=(10.0, 10.0, 8.0), k5_ps=(40.0, 40.0), k_lambda1_ps=5.0,
                        k_lambda2_ps=15.0, k_lambda3_ps=20.0, k_lambda4_ps=60.0,
                        k_lambda5_ps=120.0, kappa11_ps=12.0, kappa12_ps2=36.0,
                        kappa21_ps=20.0, kappa22_ps2=100.0, kappa31_ps=40.0,
                        kappa32_ps2=400.0),
    # OURS (ppc_nn_6dof: the 2023 outer loop's values, its own inner loop's)
    PpcNn6DofGains: dict(k1_ps=(1.0, 1.0, 1.2), k2_ps=(2.0, 2.0, 2.5), k_lambda1_ps=5.0,
                         k_lambda2_ps=15.0, k_lambda3_ps=20.0, k_lambda4_ps=60.0,
                         k_lambda5_ps=120.0, k_a_ps=(3.0, 3.0, 3.0),
                         k_omega_ps=(10.0, 10.0, 8.0), k_ab_ps=(40.0, 40.0),
                         do_gain_vel_ps=6.0, do_gain_omega_ps=10.0, do_gain_flap_ps=20.0,
                         rho0_rad=(0.3, 0.3, 0.3), rho_inf_rad=(0.1, 0.1, 0.1),
                         ppf_decay_per_s=1.0),
}


def _live_controllers():
    """(name, model) of every registered controller whose gains are parameters."""
    return [(n, m) for n, m in registered()
            if getattr(make_controller(n, m), "gain_view", None) is not None]


@pytest.mark.parametrize("gains_type", list(PAPER), ids=lambda t: t.__name__)
def test_the_gains_defaults_are_the_papers_values_and_come_from_the_table(gains_type):
    g = gains_type()
    # THEN each gain the controller flew with before is the paper's value, exactly
    for name, value in PAPER[gains_type].items():
        assert getattr(g, name) == value, name
    # AND those defaults are the default view's (the table's), field by field
    view = next(v for v in GAIN_VIEWS if set(v().changes()) == set(PAPER[gains_type]))
    assert view().changes() == {k: getattr(g, k) for k in view().changes()}


def test_every_gain_row_is_read_by_a_view_and_sits_inside_its_range():
    read = {name for v in GAIN_VIEWS for name, _ in v.param_fields().values()}
    rows = {p.name for p in GAIN_TABLE}
    assert GAIN_VIEWS and read and read <= rows
    assert rows - read == {"CTL_GAIN_RAMP_T"}  # the one row about how, not what, to apply
    for p in GAIN_TABLE:
        assert len(p.name) <= 16 and p.lo <= p.default <= p.hi and p.lo < p.hi, p
        assert p.description and p.unit is not None
    # every rule holds at the defaults (the papers' values satisfy their own conditions)
    store = ParamStore()
    assert [r.problem(store.get, None) for r in GAIN_RULES] == [None] * len(GAIN_RULES)


def test_the_registry_builds_each_controller_with_the_stores_gains():
    live = _live_controllers()
    assert live
    for name, model in live:
        view_type = make_controller(name, model).gain_view
        store = ParamStore(model=model)
        default = make_controller(name, model, store)
        # at the defaults: the same gains and the same compiled record, bit for bit
        assert default.gains == make_controller(name, model).gains
        # WHEN one live gain row is moved inside its range (its rules kept)
        fields = view_type.param_fields()
        field, (pname, _) = next((f, v) for f, v in fields.items()
                                 if f not in view_type.reboot_fields())
        spec = store.spec(pname)
        store.set(pname, spec.default + 0.25 * (spec.hi - spec.default))
        built = make_controller(name, model, store)
        # THEN the controller is built with it
        want = view_type.from_params(store).changes()
        assert {k: getattr(built.gains, k) for k in want} == want
        assert built.gains != default.gains


def _refused_over_mavlink(link, store, name, value):
    """PARAM_SET name = value through a server on ``link``: (PARAM_ERROR, echoed value)."""
    server = ParamServer(store, link.send)
    link.take()
    server.on_message(0.0, link.encode("param_set", 1, 1, name.encode(), value, REAL32))
    errors, echo = link.take("PARAM_ERROR"), link.take("PARAM_VALUE")
    return errors, [m.param_value for m in echo]


def test_a_gain_outside_its_range_is_refused_with_the_old_value_kept(link):
    store = ParamStore(model="six_dof")
    for p in GAIN_TABLE:
        for bad in (p.hi + 0.5 * (p.hi - p.lo), p.lo - 0.5 * (p.hi - p.lo) - 1.0):
            before = store.values()
            errors, echo = _refused_over_mavlink(link, store, p.name, bad)
            assert len(errors) == 1 and errors[0].error == d.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE
            assert echo == [pytest.approx(p.default)] and store.values() == before


def _breaking_pair(rule):
    """(first set, second set) in range that break ``rule`` when applied in order, the first
    set alone keeping it: searched over the rows' range ends and values just beside the other
    rows' defaults."""
    spec = {p.name: p for p in GAIN_TABLE}
    ends = [(n, v) for n in rule.names
            for v in (spec[n].lo, spec[n].hi, *(f * spec[o].default for o in rule.names
                                                for f in (0.99, 1.01) if o != n))
            if spec[n].lo <= v <= spec[n].hi]
    for (a, va), (b, vb) in itertools.permutations(ends, 2):
        if a == b:
            continue
        store = ParamStore()
        try:
            store.set(a, va)
        except ParamRejected:  # this end alone breaks a rule already
            continue
        if rule.problem(store.get, None):
            continue
        values = dict(store.values(), **{b: vb})
        if rule.problem(values.__getitem__, None):
            return (a, va), (b, vb)
    raise AssertionError(f"no in-range combination breaks {rule.names}")


@pytest.mark.parametrize("rule", GAIN_RULES, ids=lambda r: r.names[0])
def test_a_gain_combination_a_stability_rule_forbids_is_refused(link, rule):
    assert rule.on_set
    (a, va), (b, vb) = _breaking_pair(rule)
    store = ParamStore(model="six_dof")
    store.set(a, va)
    before = store.values()
    # WHEN a GCS sets the second gain so that the pair breaks the paper's condition
    errors, echo = _refused_over_mavlink(link, store, b, vb)
    # THEN PARAM_ERROR, the old value echoed, nothing changed
    assert len(errors) == 1 and errors[0].error == d.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE
    assert echo == [pytest.approx(before[b])] and store.values() == before


def _hover_state():
    return VehicleState(np.array([0.0, 0.0, -10.0]), np.zeros(3), np.zeros(3), np.zeros(3),
                        np.zeros(2))


def _hover_ref():
    z = np.zeros(3)
    return Reference(np.array([0.0, 0.0, -10.0]), z, z, z, z, z)


def test_a_set_gain_reaches_the_running_compiled_record_in_place_without_recompiling():
    store = ParamStore(model="six_dof")
    reader = ParamReader(store)
    ctrl = make_controller("safe_sodo", "six_dof", store)
    live = LiveGains(ctrl, reader)
    ctrl.reset(0.0, _hover_state())
    ctrl.update(0.004, _hover_state(), _hover_ref())
    spec = ctrl.compiled_loop(())
    n_signatures = len(spec.kernels.one.signatures)
    # WHEN a GCS sets the position gain and the ramp time 0 (a step), at the next tick
    store.set("CTL_GAIN_RAMP_T", 0.0)
    store.set("SSODO_K1_XY", 2.0)
    assert live.refresh(reader, 0.008) is None
    ctrl.update(0.008, _hover_state(), _hover_ref())
    # THEN the record a compiled loop already holds has it, and nothing was recompiled
    assert tuple(spec.record[0]["k1_ps"]) == (2.0, 2.0, 1.2)
    assert len(spec.kernels.one.signatures) == n_signatures


def _safe_sodo_k5_raised_to_80():
    """A safe_sodo with live gains on a fresh store, SSODO_K5 just set 40 -> 80."""
    store = ParamStore(model="six_dof")
    reader = ParamReader(store)
    ctrl = make_controller("safe_sodo", "six_dof", store)
    live = LiveGains(ctrl, reader)
    store.set("SSODO_K5", 80.0)
    return store, reader, ctrl, live, store.get("CTL_GAIN_RAMP_T")


def test_a_gain_change_ramps_over_the_ramp_time_to_exactly_the_new_value():
    store, reader, ctrl, live, ramp_s = _safe_sodo_k5_raised_to_80()
    seen = []
    for t in np.arange(0.0, ramp_s + 0.1, 0.004):
        assert live.refresh(reader, float(t)) is None
        seen.append(ctrl.gains.k5_ps[0])
    # THEN it starts from the old value, rises smoothly (a quintic: no step in the gain nor in
    # its rate; 40 over 500 ticks, at most 1.875 x the mean step) and ends exactly at the new
    assert seen[0] == 40.0 and seen[-1] == 80.0
    steps = np.diff(seen)
    assert np.all(steps >= 0.0) and steps.max() < 1.9 * 40.0 / 500 and steps[0] < 1e-3


def test_a_ramp_keeps_its_time_when_the_ramp_time_changes_and_restarts_with_the_clock():
    store, reader, ctrl, live, ramp_s = _safe_sodo_k5_raised_to_80()
    ts = np.arange(0.0, ramp_s + 0.1, 0.004)
    seen = []
    for k, t in enumerate(ts):
        if k == len(ts) // 2:
            store.set("CTL_GAIN_RAMP_T", 30.0)  # mid-ramp: this ramp keeps its 2 s
        assert live.refresh(reader, float(t)) is None
        seen.append(ctrl.gains.k5_ps[0])
    steps = np.diff(seen)
    assert np.all(steps >= 0.0) and steps.max() < 1.9 * 40.0 / 500 and seen[-1] == 80.0
    # a new change ramps over the new 30 s; the controller's clock going back (a restart)
    # restarts the ramp from the gains in use instead of freezing it
    store.set("SSODO_K5", 60.0)
    live.refresh(reader, 10.0)
    live.refresh(reader, 25.0)
    mid = ctrl.gains.k5_ps[0]
    assert 60.0 < mid < 80.0
    live.refresh(reader, 0.0)
    live.refresh(reader, 15.0)
    assert 60.0 < ctrl.gains.k5_ps[0] < mid


def test_a_reboot_required_funnel_parameter_waits_for_the_next_start(link):
    store = ParamStore(model="flapping_attitude")
    reader = ParamReader(store)
    ctrl = make_controller("ppc_nn", "flapping_attitude", store)
    live = LiveGains(ctrl, reader)
    reboot = [p.name for p in GAIN_TABLE if p.reboot_required]
    assert "PPC_RHO0_Z" in reboot
    server = ParamServer(store, link.send)
    server.on_message(0.0, link.encode("param_set", 1, 1, b"PPC_RHO0_Z", 20.0, REAL32))
    assert "PPC_RHO0_Z: reboot required to apply" in [m.text for m in link.take("STATUSTEXT")]
    store.set("PPC_KPQ", 12.0)  # and a live one beside it
    for t in np.arange(0.0, 3.0, 0.004):
        live.refresh(reader, float(t))
    assert ctrl.gains.rho0_z_m == 15.0 and ctrl.gains.k_pq_ps == (12.0, 12.0)
    # the next start builds it with the new funnel
    assert make_controller("ppc_nn", "flapping_attitude", store).gains.rho0_z_m == 20.0

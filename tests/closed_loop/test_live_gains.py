"""A gain set while a papers' controller flies its scenario changes the flight from then on,
through the same path a PARAM_SET takes to the vehicle (``ParamStore`` -> ``ParamReader`` ->
``gain_params.LiveGains`` at each tick boundary, ramped over CTL_GAIN_RAMP_T), without a bump
and without resetting the controller: a higher position bandwidth of the 2023 controller cuts
its tracking error on the cave's 2 m/s ramp (the lag of lambda_P behind P_d, about 2 / K_lambda1 m, spec ma2023 section 6),
and a step of an observer gain leaves the observer's estimate continuous (its state is
re-expressed; left as it was, the estimate would jump by the gain step times the observed
state).
"""

from __future__ import annotations

import numpy as np
import pytest

from autopilot.control.gain_params import LiveGains
from autopilot.control.nominal import six_dof_actuator_limits
from autopilot.control.registry import make_controller
from autopilot.param_views import ParamReader
from autopilot.params import ParamStore
from sitl_plant.scenario import load_scenario

T_CHANGE_S = 10.0


def _fly(scenario, controller, model, changes, t_end_s, diag_name, observed=None):
    """Fly ``controller`` on ``scenario`` to ``t_end_s``, setting ``changes`` (name -> value,
    in order) in the store at ``T_CHANGE_S``; per tick: t, |position - reference|, command,
    the diagnostic ``diag_name`` and, if given, ``observed(state)``."""
    sc = load_scenario(scenario)
    plant, traj, period_us = sc.make_plant(), sc.trajectory, sc.control_period_us
    store = ParamStore(model=model)
    reader = ParamReader(store)
    ctrl = make_controller(controller, model, store)
    live = LiveGains(ctrl, reader)
    ctrl.reset(plant.t_s, plant.vehicle_state())
    rows, pending = [], dict(changes)
    while plant.t_s < t_end_s:
        t = plant.t_s
        if pending and t >= T_CHANGE_S:
            for name, value in pending.items():
                store.set(name, value)
            pending = {}
        assert live.refresh(reader, t) is None
        s, ref = plant.vehicle_state(), traj.at(t)
        cmd, diag = ctrl.update(t, s, ref)
        rows.append((t, float(np.linalg.norm(s.pos_ned_m - ref.pos_ned_m)), np.array(cmd.u),
                     np.array(diag.values[diag_name], dtype=float),
                     None if observed is None else observed(s)))
        plant.step(cmd.u, period_us)
    t, err, u, dg, obs = zip(*rows)
    return np.array(t), np.array(err), np.array(u), np.array(dg), obs


def test_a_higher_position_bandwidth_set_in_flight_cuts_the_tracking_error_without_a_bump():
    # GIVEN the 2023 controller without its SPA (the reference is the desired trajectory)
    # flying the cave, once as it is and once with the position filter and gain raised at 10 s
    args = ("ma2023_cave", "safe_sodo_nospa", "six_dof")
    t, err0, u0, _, _ = _fly(*args, {}, 25.0, "e1_pos_ned_m")
    _, err1, u1, _, _ = _fly(*args, {"SSODO_KLAM1": 15.0, "SSODO_K1_XY": 2.0,
                                     "SSODO_K1_Z": 2.0}, 25.0, "e1_pos_ned_m")
    before, settled = t < T_CHANGE_S, t > 15.0
    # THEN the flights agree to the bit until the change (the defaults are the paper's) ...
    assert np.array_equal(u0[before], u1[before])
    # ... and once the new gains are in, the tracking error is well below the old one's
    assert err1[settled].mean() < 0.5 * err0[settled].mean(), (err0[settled].mean(),
                                                                err1[settled].mean())
    # AND through the change no command moves by more than 1 % of its range per tick (a
    # step, or a plain linear ramp, of K_lambda1 puts a spike of tens of cyclic units there)
    lo, hi, _ = six_dof_actuator_limits(600.0, 9.81)
    window = (t >= T_CHANGE_S - 0.1) & (t <= 15.0)
    step1 = np.abs(np.diff(u1[window], axis=0)).max(axis=0)
    assert np.all(step1 <= 0.01 * (np.array(hi) - np.array(lo))), step1


def _jump_ratio(t, est):
    """The estimate's change over the tick of the change against its largest per-tick change
    over the 50 ticks before."""
    i = int(np.searchsorted(t, T_CHANGE_S))
    typical = np.abs(np.diff(est[i - 50:i], axis=0)).max()
    return np.abs(est[i] - est[i - 1]).max() / typical


def test_a_step_of_an_observer_gain_leaves_its_estimate_continuous():
    # GIVEN the 2023 controller on the cave; WHEN SODO-1's pole is doubled at 10 s as a step
    vel = lambda s: np.array(s.vel_ned_mps)  # noqa: E731
    t, _, _, dhat, v = _fly("ma2023_cave", "safe_sodo", "six_dof",
                            {"CTL_GAIN_RAMP_T": 0.0, "SSODO_DO1_W": 12.0}, 11.0,
                            "dhat1_ned_mps2", vel)
    i = int(np.searchsorted(t, T_CHANGE_S))
    # THEN d_hat1 moves over that tick as over any tick before, where the state left as it
    # was would have jumped by delta kappa11 x V (kappa11 12 -> 24, V about 2 m/s)
    assert _jump_ratio(t, dhat) < 3.0
    assert np.abs(dhat[i] - dhat[i - 1]).max() < 1e-3 * 12.0 * np.abs(v[i - 1]).max()


@pytest.mark.parametrize("scenario, controller, model, name, value, diag", [
    ("cja2018_flapping", "ppc_nn", "flapping_attitude", "PPC_DO_PQ", 20.0, "dhat_pq_radps2"),
    ("ma2023_cave", "ppc_nn", "six_dof", "PPC6_DO_OMG", 20.0, "dhat2_frd_radps2"),
], ids=["ppc_nn", "ppc_nn-six_dof"])
def test_a_step_of_a_2018_observer_gain_leaves_its_estimate_continuous(
        scenario, controller, model, name, value, diag):
    # GIVEN a controller with the 2018 observers on its scenario; WHEN an observer gain is
    # doubled at 10 s as a step
    t, _, _, dhat, _ = _fly(scenario, controller, model, {"CTL_GAIN_RAMP_T": 0.0, name: value},
                            11.0, diag)
    # THEN its estimate moves over that tick as over the ticks before
    assert _jump_ratio(t, dhat) < 3.0

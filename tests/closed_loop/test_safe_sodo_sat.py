"""The saturation-aware safe tracker (``safe_sodo_sat``) through the 2023 cave with the
disturbances scaled (the campaign engine's disturbance scale, ``sitl_plant.campaign.sampling``),
against the paper's controller (``safe_sodo``), which loses the aircraft at x2.

Measured (80 s each, 250 Hz): safe_sodo_sat holds every bound at x1, x2, x2.5 and x3 (Y margin
2.12 m, Z 1.14 m at each); at x4 it cannot hold Y (11.2 m for 12.5 s from 63.5 s) and warns
2.9 s before; Z, roll, yaw and flapping are held, pitch leaves its bound by 0.009 rad for
0.21 s (at 41.7 s).
"""

import numpy as np
import pytest

from autopilot.control.registry import make_controller
from autopilot.control.safe_sodo_sat import NO_CROSSING
from autopilot.crossing_warning import CrossingWarner
from autopilot.mavlink.scenario_file import SCENARIO_DIR, read_toml
from sitl_plant.campaign.sampling import draw_sample, sample_scenario
from sitl_plant.campaign.spec import Campaign, Dist, Metrics
from sitl_plant.closed_loop import ExitStatus, run_closed_loop
from sitl_plant.scenario import load_scenario

SCENARIO = "ma2023_cave"
HELD_FIRST = ("phi_rad", "theta_rad", "psi_rad", "flap_a_rad", "flap_b_rad")


def scaled_cave(scale: float):
    """The cave with every disturbance times ``scale``, as a campaign sample flies it."""
    c = Campaign(name="scaled", source="test", scenario_name=SCENARIO,
                 scenario_data=read_toml(SCENARIO_DIR / f"{SCENARIO}.toml"),
                 controllers=("safe_sodo_sat",), samples=1, seed=0, duration_s=None,
                 chunk_size=1, output="unused", params={}, uncertainty_scale=None,
                 disturbance_scale=Dist("fixed", (scale,)), gusts=None, initial_state={},
                 metrics=Metrics())
    return sample_scenario(c, draw_sample(c, 0), load_scenario(SCENARIO))


def fly(name: str, scale: float, duration_s=None, x0=None):
    sc, _ = scaled_cave(scale)
    return run_closed_loop(sc.make_plant(x0), make_controller(name, "six_dof"), sc.trajectory,
                           sc.duration_s if duration_s is None else duration_s,
                           sc.control_period_us, scenario=sc.name)


def first_violation_s(res, channel):
    k = res.bound_names.index(channel)
    v = res.vehicle(channel)
    out = (v < res.bounds_lo[:, k]) | (v > res.bounds_hi[:, k])
    return res.t_s[np.argmax(out)] if np.any(out) else np.inf


def first_warning_s(res, channel):
    from autopilot.control.safe_sodo import STATE_CHANNELS
    warned = res.diag["warn_channel"] == STATE_CHANNELS.index(channel)
    return res.t_s[np.argmax(warned)] if np.any(warned) else np.inf


@pytest.fixture(scope="module", params=[2.0, 2.5, 3.0])
def hard(request):
    return request.param, fly("safe_sodo_sat", request.param)


def test_the_papers_controller_loses_the_aircraft_at_twice_the_disturbance():
    # GIVEN the paper's proposed scheme (no anti-windup, spec section 13 item 6) at x2
    res = fly("safe_sodo", 2.0)
    # THEN Y leaves its bound and then roll/pitch run to 90 deg: the run stops (issue 15)
    assert res.exit is ExitStatus.ATTITUDE_LIMIT
    assert first_violation_s(res, "pos_e_m") < first_violation_s(res, "phi_rad") < 65.0


def test_at_the_papers_disturbance_it_keeps_the_papers_claims():
    res = fly("safe_sodo_sat", 1.0)
    assert res.exit is ExitStatus.COMPLETED, res.message
    m = res.constraint_margins()
    for name, v in m.items():
        assert v["violated_s"] == 0.0 and v["min_margin"] > 0.0, (name, v)
    assert m["pos_d_m"]["min_margin"] >= 1.0 and m["pos_e_m"]["min_margin"] > 1.5
    # and nothing is predicted where every bound is held with room to spare
    assert np.all(res.diag["warn_channel"] == -1)
    assert np.all(res.diag["predicted_crossing_s"] == NO_CROSSING)


def test_under_harder_disturbances_it_degrades_without_losing_the_aircraft(hard):
    scale, res = hard
    # GIVEN the cave at x2 (where the paper's scheme is lost), x2.5 and x3
    assert res.exit is ExitStatus.COMPLETED, res.message
    assert np.all(np.isfinite(res.x))
    assert np.degrees(np.max(np.abs(res.ned["euler_rad"][:, :2]))) < 60.0
    m = res.constraint_margins()
    # THEN attitude and flapping (held first) and Z (next) stay inside their bounds
    for name in HELD_FIRST + ("pos_d_m",):
        assert m[name]["violated_s"] == 0.0, (scale, name, m[name])
    assert m["pos_d_m"]["min_margin"] >= 1.0
    # AND a Y violation, if any, was warned of before it happened
    t_viol = first_violation_s(res, "pos_e_m")
    if np.isfinite(t_viol):
        assert first_warning_s(res, "pos_e_m") < t_viol
    # AND the allocation really limited X (the windup the auxiliary system absorbs)
    assert np.max(np.abs(res.diag["alloc_delta_ned_mps2"][:, 0])) > 1.0
    assert np.max(np.abs(res.diag["xi1_ned_m"][:, 0])) > 1.0


def test_where_y_cannot_be_held_it_warns_seconds_ahead_and_keeps_attitude_and_z():
    # GIVEN x4, where the tilt the attitude SPA allows cannot hold Y against the side gust
    res = fly("safe_sodo_sat", 4.0)
    assert res.exit is ExitStatus.COMPLETED, res.message
    t_viol, t_warn = first_violation_s(res, "pos_e_m"), first_warning_s(res, "pos_e_m")
    # THEN Y is crossed, but the controller predicted it at least 1 s before (measured 2.9 s)
    assert np.isfinite(t_viol)
    assert t_warn <= t_viol - 1.0, (t_warn, t_viol)
    m = res.constraint_margins()
    for name in ("phi_rad", "psi_rad", "flap_a_rad", "flap_b_rad", "pos_d_m"):
        assert m[name]["violated_s"] == 0.0, (name, m[name])
    # pitch at x4 (not yet held, left for later): 0.009 rad over its bound for 0.21 s at 41.7 s
    assert m["theta_rad"]["min_margin"] > -0.02 and m["theta_rad"]["violated_s"] < 0.5


def test_the_command_respects_the_declared_actuator_limits_and_the_observers_see_it():
    # GIVEN the x2.5 run (default model limits: cyclic +-2.5 at 10 units/s)
    res = fly("safe_sodo_sat", 2.5, duration_s=70.0)
    ctrl = make_controller("safe_sodo_sat", "six_dof")
    lo, hi, rate = ctrl.gains.actuator_limits()
    u = res.u_cmd
    # THEN every command is within magnitude and slew limits, so the plant applies it as sent
    assert np.all(u >= np.array(lo)) and np.all(u <= np.array(hi))
    assert np.all(np.abs(np.diff(u, axis=0)) <= np.array(rate) * 0.004 * (1 + 1e-9))
    # (u_applied[k]: the actuators at the start of period k, where command k - 1 took them;
    # from 0.2 s on: the first command starts from no knowledge of the plant's trim inputs)
    np.testing.assert_allclose(res.u_applied[51:], u[50:-1], rtol=1e-9, atol=1e-9)


def test_a_batch_of_three_equals_three_single_controllers(rng):
    sc, _ = scaled_cave(2.5)
    x0 = sc.x0 + 0.05 * rng.standard_normal((3, sc.model.n_state))
    batch = fly("safe_sodo_sat", 2.5, duration_s=1.5, x0=x0)
    for i in range(3):
        single = fly("safe_sodo_sat", 2.5, duration_s=1.5, x0=x0[i])
        np.testing.assert_array_equal(batch.u_cmd[:, i], single.u_cmd)
        np.testing.assert_array_equal(batch.x[:, i], single.x)
        for name, value in single.diag.items():
            np.testing.assert_array_equal(batch.diag[name][:, i], value, err_msg=name)


def test_the_warner_speaks_once_per_episode():
    w = CrossingWarner(clear_s=1.0)
    texts = [w.update(0.004 * k, ("pos_e_m", 2.0) if 10 <= k < 300 or 320 <= k < 400 else None)
             for k in range(1000)]
    # a 80 ms gap is the same episode; a 1 s gap ends it; a new prediction is a new episode
    sent = [t for t in texts if t]
    assert len(sent) == 1 and "pos_e_m" in sent[0]
    assert w.update(10.0, ("pos_e_m", 1.0)) is not None and w.episodes == 2
    assert w.update(10.004, ("pos_d_m", 1.0)) is not None and w.episodes == 3


def test_bound_warning_names_the_predicted_crossing_of_the_last_update():
    # GIVEN the controller at the cave's start, its reference with the cave's bounds
    import dataclasses
    from autopilot.control.safe_sodo import STATE_CHANNELS
    sc = load_scenario(SCENARIO)
    x, ref = sc.make_plant().vehicle_state(), sc.trajectory.at(0.0)
    ctrl = make_controller("safe_sodo_sat", "six_dof")
    ctrl.reset(0.0, x)
    assert ctrl.bound_warning() is None  # no update yet
    # WHEN it is at rest, then moving east towards the Y bound 4.5 m away, faster each update
    seen = []
    for k, vel_e_mps in enumerate((0.0, 5.0, 10.0, 20.0)):
        moving = dataclasses.replace(x, vel_ned_mps=np.array([0.0, vel_e_mps, 0.0]))
        _, diag = ctrl.update(0.004 * (k + 1), moving, ref)
        seen.append(ctrl.bound_warning())
        # THEN the warning is the soonest crossing its diagnostics predict, or None
        c = int(diag.values["warn_channel"])
        assert seen[-1] == ((STATE_CHANNELS[c], float(diag.values["warn_in_s"])) if c >= 0
                            else None)
    assert seen[0] is None
    assert [s[0] for s in seen[1:]] == ["pos_e_m"] * 3
    assert seen[1][1] > seen[2][1] > seen[3][1] > 0.0  # sooner the faster it goes
    # AND a batch has no single warning
    batch = type(x)(*(np.stack([getattr(x, f.name)] * 2) for f in dataclasses.fields(x)))
    ctrl.reset(0.0, batch)
    ctrl.update(0.004, batch, ref)
    assert ctrl.bound_warning() is None

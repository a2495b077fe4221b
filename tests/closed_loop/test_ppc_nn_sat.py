"""The saturation-aware variant of the 2018 controller (``ppc_nn_sat``) on the 2018 scenario.

At the paper's z_d = 10 m no bound needs widening and the variant flies exactly as ``ppc_nn``;
at z_d = 12 m (the same scenario file, a larger step) the collective saturates, ppc_nn's height
error leaves its prescribed bound, and the variant keeps it inside a bound that widens only
while the input saturates, reports the widening and lets it return to zero. Each run once
(module-scoped fixtures); errors are computed from the plant's state and the reference.
"""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np
import pytest

from autopilot.control import _compiled
from autopilot.control.nominal import FlappingNominalModel
from autopilot.control.ppc_nn import NominalMatrices, PpcNnGains
from autopilot.control.ppc_nn_sat import WIDEN_KEYS, PpcNnSatController, PpcNnSatGains
from autopilot.control.registry import make_controller
from autopilot.mavlink.scenario_file import SCENARIO_DIR, read_toml
from sitl_plant.closed_loop import ExitStatus, RunResult, run_closed_loop
from sitl_plant.figures import _table_2018
from sitl_plant.scenario import load_scenario, scenario_from_data

SCENARIO = "cja2018_flapping"
FLAP_BOUND_RAD = 0.3  # Theorem 1: abar + alpha_b
CHANNELS = ("z", "phi", "theta", "psi")


def scenario(z_d_m: float):
    """The 2018 scenario with the altitude step ``z_d_m`` (the file's is 10 m)."""
    data = read_toml(SCENARIO_DIR / f"{SCENARIO}.toml")
    data["reference"]["pos_d_m"] = -z_d_m
    return scenario_from_data(data, f"{SCENARIO} (z_d = {z_d_m} m)")


def run(name: str, z_d_m: float) -> RunResult:
    sc = scenario(z_d_m)
    res = run_closed_loop(sc.make_plant(), make_controller(name, sc.model.name), sc.trajectory,
                          sc.duration_s, sc.control_period_us, scenario=sc.name,
                          controller_name=name)
    assert res.exit is ExitStatus.COMPLETED, res.message
    return res


def errors(res: RunResult) -> np.ndarray:
    """vartheta = x1 - x1d (z up), from the plant's state, (K, 4)."""
    z, z_d = -res.vehicle("pos_d_m"), -res.ref[:, 2]
    euler = np.stack([res.vehicle(c) for c in ("phi_rad", "theta_rad", "psi_rad")], -1)
    return np.concatenate([(z - z_d)[:, None], euler - res.ref[:, 3:6]], -1)


def rho(res: RunResult) -> np.ndarray:
    """The paper's rho(t) at the samples, (K, 4) (diag rho_* is checked against it)."""
    return np.stack([res.diag[f"rho_{c}_{'m' if c == 'z' else 'rad'}"] for c in CHANNELS], -1)


def widening(res: RunResult) -> np.ndarray:
    return np.stack([res.diag[k] for k in WIDEN_KEYS], -1)


@pytest.fixture(scope="module")
def paper_12() -> RunResult:
    return run("ppc_nn", 12.0)


@pytest.fixture(scope="module")
def sat_12() -> RunResult:
    return run("ppc_nn_sat", 12.0)


@pytest.fixture(scope="module")
def paper_10() -> RunResult:
    return run("ppc_nn", 10.0)


@pytest.fixture(scope="module")
def sat_10() -> RunResult:
    return run("ppc_nn_sat", 10.0)


def test_a_12m_step_takes_ppc_nn_out_of_its_prescribed_bound(paper_12):
    # GIVEN the paper's controller on a 12 m step WHEN the height error is compared with rho
    ratio = np.abs(errors(paper_12)[:, 0]) / rho(paper_12)[:, 0]
    # THEN it leaves the bound for a measurable time (the issue: 1.17 for 0.74 s) while the
    # collective sits at its limit, and the transform's guard acts
    assert ratio.max() > 1.1 and np.sum(ratio > 1.0) * 1e-3 > 0.5
    assert np.any(paper_12.diag["ppf_clipped"])


def test_at_12m_the_variant_keeps_the_error_inside_the_widened_bound(sat_12):
    # GIVEN the variant on the 12 m step
    e, w, r = errors(sat_12), widening(sat_12), rho(sat_12)
    # THEN at every control instant every error is inside rho + widening (with margin), the
    # transform's guard never acts, and the controller's own ratio agrees with the plant's
    ratio = np.abs(e) / (r + w)
    assert ratio.max() < 0.95, dict(zip(CHANNELS, ratio.max(0)))
    assert not np.any(sat_12.diag["ppf_clipped"])
    diag_ratio = np.stack([sat_12.diag[f"ratio_{c}"] for c in CHANNELS], -1)
    np.testing.assert_allclose(diag_ratio, ratio, rtol=1e-9, atol=1e-12)
    # AND the bound really widened where the paper's alone would have been left
    assert np.max(np.abs(e[:, 0]) / r[:, 0]) > 1.0
    assert w[:, 0].max() > 0.5


def test_at_12m_the_widening_grows_only_while_saturated_and_returns_to_zero(sat_12):
    w = widening(sat_12)
    saturated = np.asarray(sat_12.diag["saturated"]) != 0
    # GIVEN the widening and the controller's saturation flag at each update
    # THEN a widening grows only over a period after an update with a saturated input
    grows = np.any(np.diff(w, axis=0) > 0.0, axis=1)
    assert np.all(saturated[:-1][grows])
    # AND it is nonzero while the collective is saturated and back to exactly zero after:
    # zero over the last 3 s, on every channel
    excess_col = sat_12.diag["sat_excess_rad"][:, 0]
    assert np.all(w[(np.abs(excess_col) > 0.05) & (sat_12.t_s > 0.5), 0] > 0.0)
    assert np.all(w[sat_12.t_s >= 7.0] == 0.0)
    # AND no widening is ever negative
    assert np.all(w >= 0.0)


def test_at_12m_the_flapping_bound_holds(sat_12):
    flap = np.abs(np.stack([sat_12.vehicle("flap_a_rad"), sat_12.vehicle("flap_b_rad")], -1))
    assert flap.max() < FLAP_BOUND_RAD
    for name, m in sat_12.constraint_margins().items():
        assert m["min_margin"] > 0.0 and m["violated_s"] == 0.0, name
    assert np.min(sat_12.diag["blf_margin_rad"]) > 0.0


def test_the_paper_scenario_saturates_but_the_variant_flies_it_as_ppc_nn(paper_10, sat_10):
    # GIVEN both controllers on the paper's scenario (z_d = 10 m)
    # THEN the inputs saturate beyond the dead zone (the collective during the climb, the
    # desired flapping at the switches)
    saturated = np.asarray(sat_10.diag["saturated"]) != 0
    assert np.sum(saturated) * 1e-3 > 0.5
    # BUT no error gets near its bound, no bound widens, and the run is ppc_nn's bit for bit
    assert np.all(widening(sat_10) == 0.0)
    np.testing.assert_array_equal(sat_10.u_cmd, paper_10.u_cmd)
    np.testing.assert_array_equal(sat_10.x, paper_10.x)
    for name, value in paper_10.diag.items():
        np.testing.assert_array_equal(sat_10.diag[name], value, err_msg=name)
    # AND so every figure of the paper's table is unchanged (well within 1 %)
    table = _table_2018({"paper": paper_10, "variant": sat_10})
    for key, a in table["paper"].items():
        b = table["variant"][key]
        assert b == pytest.approx(a, rel=0.01, abs=1e-12, nan_ok=True), key


def test_the_saturation_the_variant_knows_is_inside_the_plants_limits():
    # GIVEN the input limits the variant saturates against (trim +- l_col, l_ped of its gains,
    # the trim of its nominal model) and those the plant applies (the scenario's and the
    # model's defaults)
    g = PpcNnSatGains()
    nom = NominalMatrices(g)
    col = (nom.col_trim_rad - g.col_limit_rad, nom.col_trim_rad + g.col_limit_rad)
    ped = (nom.ped_trim_rad - g.ped_limit_rad, nom.ped_trim_rad + g.ped_limit_rad)
    sc = load_scenario(SCENARIO)
    names = sc.model.input_names
    for limits in (sc.limits, sc.model.default_limits(sc.params)):
        # THEN the plant never clips the collective or pedal further: the variant's excess is
        # the whole saturation
        for band, name in ((col, "delta_col_rad"), (ped, "delta_ped_rad")):
            i = names.index(name)
            assert limits.lo[i] < band[0] and band[1] < limits.hi[i], name


def test_the_variant_keeps_ppc_nns_gains_and_nominal_model():
    base, sat = PpcNnGains(), PpcNnSatGains()
    for f in dataclasses.fields(PpcNnGains):
        assert getattr(sat, f.name) == getattr(base, f.name), f.name
    assert issubclass(PpcNnSatGains, FlappingNominalModel)


@pytest.mark.parametrize("gains", [PpcNnSatGains(widen_gain=-1.0),
                                   PpcNnSatGains(widen_ratio_gate=float("nan")),
                                   PpcNnSatGains(widen_return_factor=0.0)])
def test_invalid_widening_gains_are_refused(gains):
    with pytest.raises(ValueError):
        PpcNnSatController(gains)


@pytest.mark.parametrize("threads", ["serial", "parallel"])
def test_batch_members_equal_single_controllers(threads, monkeypatch):
    # GIVEN one variant on a batch of 3 members of a 12 m climb and 3 on one each
    if threads == "parallel":
        monkeypatch.setattr(_compiled, "PARALLEL_MIN_MEMBERS", 1)
    sc = scenario(12.0)
    plants = [sc.make_plant() for _ in range(3)]
    rng = np.random.default_rng(5)
    batch, singles = PpcNnSatController(), [PpcNnSatController() for _ in range(3)]

    def states():
        xs = [p.vehicle_state() for p in plants]
        return [dataclasses.replace(x, pos_ned_m=x.pos_ned_m + rng.normal(0.0, 2.0, 3))
                for x in xs]

    def stack(xs):
        return type(xs[0])(**{k: np.stack([getattr(x, k) for x in xs]) for k in vars(xs[0])})

    x0 = states()
    batch.reset(0.0, stack(x0))
    for c, x in zip(singles, x0):
        c.reset(0.0, x)
    # WHEN all are updated over 300 steps of the climb (the collective saturates, the bound
    # widens) THEN each member's command and diagnostics equal its single's bit for bit
    widened = False
    for k in range(300):
        t_s = k * 1e-3
        xs, ref = states(), sc.trajectory.at(t_s)
        cmd_b, diag_b = batch.update(t_s, stack(xs), ref)
        for i, (c, x) in enumerate(zip(singles, xs)):
            cmd_i, diag_i = c.update(t_s, x, ref)
            np.testing.assert_array_equal(cmd_b.u[i], cmd_i.u)
            for name, value in diag_i.values.items():
                np.testing.assert_array_equal(diag_b.values[name][i], value, err_msg=name)
            widened = widened or diag_i.values["widen_z_m"] > 0.0
            plants[i].step(cmd_i.u, sc.control_period_us)
    assert widened


# The reference runs, recorded with the code of main at 2c5d049 (before ppc_nn_sat's member was
# folded into ppc_nn's), numba 0.68.1, numpy 2.4.6, Python 3.11.7, x86-64: the commands at a few
# steps as exact hex floats, and the SHA-256 of the whole run's commands and plant states
# (u_cmd (10000, 4), x (10000, 10), little-endian float64). Computed by running that code, not
# by the code under test. Another libm or CPU may round exp/tanh/sin differently in the last
# bit; then these tests show it (the steps' values tell by how much).
REFERENCE = {
    ("ppc_nn", 10.0): dict(
        u_sha256="f99601af71f3e7e4199379249b1f05505d7955f5573408a3197ca2e992ff172c",
        x_sha256="c4907b45bc2e1f99c92ca0cd4b9fd4431041fd796fc218ac878a9b62e1728d9a",
        steps={
            0: ("-0x1.6c63c31ca8de2p-3", "-0x1.1aef176a653f3p-7", "0x1.3368a3c951112p-2",
                "0x1.f0a886fb0ef0ep-6"),
            1: ("-0x1.bc6d05fb304fdp-4", "0x1.6305751825a61p-3", "0x1.335bb0e40c2c4p-2",
                "0x1.d11d71d56149ap-6"),
            100: ("-0x1.c9eb7e7b2e594p-6", "-0x1.29ba3267fae42p-4", "0x1.2f2fbfd9052cfp-2",
                  "0x1.04c01c2607535p-5"),
            1000: ("0x1.c068dd0cdd6e3p-11", "-0x1.4c13c885ed749p-7", "0x1.bc76e52b759e4p-4",
                   "0x1.b1ef293c8f343p-7"),
            9999: ("-0x1.ee42c348bdc07p-10", "0x1.b616c3e34fef8p-11", "0x1.b4a7203c9bdbfp-4",
                   "0x1.ef07c6ab7c464p-7")}),
    ("ppc_nn_sat", 12.0): dict(
        u_sha256="c635a3989e2871911495e5e4cddcfe307e43757efe2f197970daa5a9c442ddd8",
        x_sha256="1bb36953b086fe207862b499149513d6b03eea6be9aaaa45657ee91f3e153de3",
        steps={
            0: ("-0x1.6c63c31ca8de2p-3", "-0x1.1aef176a653f3p-7", "0x1.3372231745ed9p-2",
                "0x1.f0becab41f91ap-6"),
            1: ("-0x1.bc6d05fb1704fp-4", "0x1.63057517f3cc1p-3", "0x1.33580915cca8ep-2",
                "0x1.d114d45728474p-6"),
            100: ("-0x1.c9ec2b1a6ef2ep-6", "-0x1.29ba14389711ap-4", "0x1.13a87ad967c6ep-2",
                  "0x1.c814f0017488fp-6"),
            1000: ("0x1.be7ae89074e2cp-11", "-0x1.4bf7547f1d3c4p-7", "0x1.35479fc748c11p-3",
                   "0x1.415eb706f16b1p-6"),
            9999: ("-0x1.ee42af57c5f48p-10", "0x1.b6169e388b607p-11", "0x1.b4a73162d664ap-4",
                   "0x1.ef07dc3d2feadp-7")}),
}


def sha256(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a, dtype="<f8").tobytes()).hexdigest()


@pytest.mark.parametrize("case", [("ppc_nn", 10.0), ("ppc_nn_sat", 12.0)],
                         ids=["ppc_nn_10m", "ppc_nn_sat_12m"])
def test_runs_equal_the_recorded_reference_bit_for_bit(case, request):
    # GIVEN the paper's controller on its scenario, or the variant on the 12 m step
    res = request.getfixturevalue({("ppc_nn", 10.0): "paper_10",
                                   ("ppc_nn_sat", 12.0): "sat_12"}[case])
    ref = REFERENCE[case]
    # THEN its commands at the recorded steps are those of the recorded code, to the bit
    for k, hexes in ref["steps"].items():
        assert tuple(float(v).hex() for v in res.u_cmd[k]) == hexes, k
    # AND so are the whole run's commands and plant states
    assert sha256(res.u_cmd) == ref["u_sha256"]
    assert sha256(res.x) == ref["x_sha256"]

"""Disturbance profiles: the papers' values, seeded gusts, and clear errors."""

import numpy as np
import pytest

from sitl_plant.disturbances import combine, make_profile


def test_cja2018_profile_has_the_spec_values():
    d = make_profile("cja2018", 6, np.random.default_rng(0)).sample(np.array([0.0, np.pi]))
    np.testing.assert_allclose(d[0], [0.3, 0.0, 0.5, 0.2, 0.0, 0.1], atol=1e-15)
    # at t = pi: dv = 0.3 + 0.5 sin(pi/2), dq = 0.5 cos(pi), db = 0.1 cos(2 pi)
    np.testing.assert_allclose(d[1], [0.8, 0.0, -0.5, 0.2, 0.0, 0.1], atol=1e-12)


def test_ma2023_profile_has_the_spec_values_and_scales():
    d = make_profile("ma2023", 8, np.random.default_rng(0), scale=2.0).sample(np.array([0.0]))
    np.testing.assert_allclose(d[0], 2 * np.array([0, 0.5, 1.5, 0, 0.4, 0, 0, 0.03]), atol=1e-15)


def test_gusts_are_reproducible_from_the_seed_and_have_the_requested_rms():
    t = np.linspace(0.0, 2000.0, 200_001)
    a = make_profile("gusts", 2, np.random.default_rng(7), rms=[1.0, 0.5], corner_radps=1.0)
    b = make_profile("gusts", 2, np.random.default_rng(7), rms=[1.0, 0.5], corner_radps=1.0)
    c = make_profile("gusts", 2, np.random.default_rng(8), rms=[1.0, 0.5], corner_radps=1.0)
    np.testing.assert_array_equal(a.sample(t[:1000]), b.sample(t[:1000]))
    assert not np.allclose(a.sample(t[:1000]), c.sample(t[:1000]))
    rms = np.sqrt(np.mean(a.sample(t) ** 2, axis=0))
    np.testing.assert_allclose(rms, [1.0, 0.5], rtol=0.1)
    # same instants sampled in another order give the same values (a function of time)
    np.testing.assert_array_equal(a.sample(t[10:20])[::-1], a.sample(t[10:20][::-1]))


def test_step_sinusoid_constant_and_sum():
    rng = np.random.default_rng(0)
    step = make_profile("step", 2, rng, at_s=1.0, after=[1.0, 2.0])
    sine = make_profile("sinusoid", 2, rng, amplitude=1.0, freq_radps=[1.0, 2.0], offset=0.5)
    const = make_profile("constant", 2, rng, value=-0.5)
    both = combine([step, sine, const], 2)
    t = np.array([0.5, 1.5])
    np.testing.assert_allclose(both.sample(t), step.sample(t) + sine.sample(t) - 0.5)
    np.testing.assert_array_equal(step.sample(t), [[0, 0], [1, 2]])


@pytest.mark.parametrize("name,params,message", [
    ("sinusoid", {"amplitude": 1.0}, "missing key"),
    ("sinusoid", {"amplitude": 1.0, "freq_radps": 1.0, "gain": 2}, "gain: unknown key"),
    ("constant", {"value": float("nan")}, "must be finite"),
    ("gusts", {"rms": 1.0, "corner_radps": -1.0}, "corner_radps"),
    ("cja2018", {}, "has 6 channels"),
    ("breeze", {}, "unknown disturbance profile"),
])
def test_bad_profile_parameters_are_refused_clearly(name, params, message):
    dim = 8 if name == "cja2018" else 2
    with pytest.raises(ValueError, match=message):
        make_profile(name, dim, np.random.default_rng(0), **params)


def test_compiled_gusts_are_numpys_sum_of_modes_bit_for_bit():
    # GIVEN seeded gusts, sampled at one plant step's substep times and over a long run
    g = make_profile("gusts", 3, np.random.default_rng(11), rms=[0.5, 1.0, 0.2],
                     corner_radps=2.0)
    for t in (np.array([1.0, 1.0005, 1.001]), np.linspace(0.0, 300.0, 30001)):
        # WHEN the compiled sum is compared with numpy's array form of the same formula
        ref = g.rms * (g.weight * np.sin(g.freq_radps * t[:, None, None] + g.phase_rad)).sum(1)
        # THEN they agree to the last bit
        assert g.sample(t).tobytes() == ref.tobytes()

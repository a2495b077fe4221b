"""Reference signals: exact derivatives, the papers' shapes, and clear errors."""

import numpy as np
import pytest

from autopilot.guidance.reference import trajectory_from_spec
from autopilot.mavlink.signals import FilteredSquare, Gaussian, Sine, SmoothRamp, signal_from_spec

SIGNALS = [FilteredSquare(0.2, 4.0, 10.0), SmoothRamp(2.0, 5.0), Gaussian(-7.0, 55.0, 7.0),
           Sine(2.5, 0.1, 0.3, 1.0)]


@pytest.mark.parametrize("signal", SIGNALS, ids=lambda s: type(s).__name__)
def test_derivatives_match_finite_differences(signal):
    h = 1e-5
    for t in np.linspace(0.05, 59.9, 96):  # none on a switch instant of the square wave
        y_m, yd_m, _ = signal.eval(t - h)
        y, yd, ydd = signal.eval(t)
        y_p, yd_p, _ = signal.eval(t + h)
        assert yd == pytest.approx((y_p - y_m) / (2 * h), rel=1e-5, abs=1e-7)
        assert ydd == pytest.approx((yd_p - yd_m) / (2 * h), rel=1e-5, abs=1e-5)


def test_filtered_square_starts_at_rest_and_settles_on_the_square_wave():
    sq = FilteredSquare(0.2, 4.0, 10.0)
    # from rest: zero value and rate; the acceleration jumps to omega^2 A as the step hits
    assert sq.eval(0.0) == (0.0, 0.0, pytest.approx(20.0))
    assert sq.eval(1.99)[0] == pytest.approx(0.2, abs=1e-6)
    assert sq.eval(3.99)[0] == pytest.approx(-0.2, abs=1e-6)
    assert sq.eval(7.99)[0] == pytest.approx(-0.2, abs=1e-6)
    # the initial reference acceleration after a switch is 0.4 omega^2 = 40 rad/s^2 (spec 5)
    assert sq.eval(2.0 + 1e-9)[2] == pytest.approx(-40.0, rel=1e-6)
    # long runs keep the value exact (old switches are summed into the square wave)
    np.testing.assert_allclose(sq.eval(1000.5), sq.eval(8.5), rtol=1e-9, atol=1e-12)


def test_trajectory_channels_and_bounds():
    traj = trajectory_from_spec(
        {"pos_d_m": -10.0, "pos_e_m": [{"kind": "sine", "amplitude": 2.5, "freq_radps": 0.1}]},
        {"pos_d_m": {"lo": -16.0, "hi": [{"kind": "constant", "value": -4.0},
                                          {"kind": "gaussian", "height": -7.0,
                                           "center_s": 55.0, "width_s": 7.0}]}}, "test")
    ref = traj.at(55.0)
    assert ref.pos_ned_m[2] == -10.0
    assert ref.pos_ned_m[1] == pytest.approx(2.5 * np.sin(5.5))
    assert ref.bounds.names == ("pos_d_m",)
    assert ref.bounds.hi[0] == pytest.approx(-11.0)
    assert ref.bounds.lo[0] == -16.0


@pytest.mark.parametrize("spec,message", [
    ([{"kind": "wiggle"}], "unknown kind"),
    ([{"kind": "sine", "amplitude": 1.0}], "missing key"),
    ([{"kind": "sine", "amplitude": 1.0, "freq_radps": 1.0, "tilt": 2}], "unknown key"),
    ([{"kind": "gaussian", "height": 1.0, "center_s": 1.0, "width_s": 0.0}], "positive"),
    ([{"kind": "constant", "value": float("inf")}], "finite"),
    ("ten", "expected a number or a list"),
])
def test_bad_signal_specs_are_refused_with_where_and_why(spec, message):
    with pytest.raises(ValueError, match=message) as exc:
        signal_from_spec(spec, "file.toml: reference.pos_d_m")
    assert "reference.pos_d_m" in str(exc.value)

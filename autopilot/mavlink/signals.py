"""Time signals as data: the language scenario files use for reference trajectories and
time-varying bounds, published with the MAVLink interface so that a ground station can stream
the same reference the autopilot's guidance evaluates (``heli-gcs fly-scenario``).

Every signal returns its value and first two time derivatives, exactly (the controllers of both
papers need the reference's derivatives, Assumption 1 of the 2018 paper). A channel is a sum of
terms described as data:
``[{"kind": "constant", "value": -10.0}, {"kind": "sine", "amplitude": 2.5, ...}]``.

The terms cover both papers' scenarios (RECONSTRUCTED there, see each spec):

* ``filtered_square``: the 2018 paper's square wave smoothed by a critically damped
  second-order prefilter (spec cja2018 section 5), in closed form;
* ``smooth_ramp``: X_d = v (t - tau (1 - e^(-t/tau))), the 2023 cave scenario's start;
* ``gaussian``: h exp(-((t - c)/w)^2), the cave's floor and ceiling bumps;
* ``sine``: offset + A sin(w t + phase); ``constant``.

Channel names (NED, SI): ``REF_CHANNELS`` for references, ``BOUND_CHANNELS`` for bounds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .spec_check import check_keys, number

REF_CHANNELS = ("pos_n_m", "pos_e_m", "pos_d_m", "phi_rad", "theta_rad", "psi_rad")
BOUND_CHANNELS = REF_CHANNELS + ("flap_a_rad", "flap_b_rad")


# The math of each term kind, as plain functions of time and the term's parameters (in its
# dataclass's field order): the dataclasses below evaluate through them, and
# ``autopilot.guidance.compiled_reference`` compiles these same functions with numba.

def constant_math(t_s, value):
    return value, 0.0, 0.0


def sine_math(t_s, amplitude, freq_radps, phase_rad, offset):
    arg = freq_radps * t_s + phase_rad
    a, w = amplitude, freq_radps
    return offset + a * math.sin(arg), a * w * math.cos(arg), -a * w * w * math.sin(arg)


def gaussian_math(t_s, height, center_s, width_s):
    s = (t_s - center_s) / width_s
    g = height * math.exp(-s * s)
    w = width_s
    return g, g * (-2.0 * s / w), g * (4.0 * s * s - 2.0) / (w * w)


def smooth_ramp_math(t_s, speed, tau_s):
    e = math.exp(-t_s / tau_s)
    v, tau = speed, tau_s
    return v * (t_s - tau * (1.0 - e)), v * (1.0 - e), v * e / tau


def filtered_square_math(t_s, amplitude, period_s, omega_f_radps):
    if t_s < 0.0:
        return 0.0, 0.0, 0.0
    half = 0.5 * period_s
    w = omega_f_radps
    k_now = int(t_s // half)
    # switches older than 60/w contribute below e^-60; skip them
    k_first = max(0, k_now - int(60.0 / (w * half)) - 1)
    y = amplitude if k_now % 2 == 0 else -amplitude
    yd = ydd = 0.0
    for k in range(k_first, k_now + 1):
        jump = amplitude if k == 0 else (2.0 * amplitude * (-1.0 if k % 2 else 1.0))
        tau = t_s - k * half
        e = math.exp(-w * tau)
        y -= jump * (1.0 + w * tau) * e
        yd += jump * w * w * tau * e
        ydd += jump * w * w * e * (1.0 - w * tau)
    return y, yd, ydd


@dataclass(frozen=True)
class Constant:
    value: float

    def eval(self, t_s: float) -> tuple[float, float, float]:
        return constant_math(t_s, self.value)


@dataclass(frozen=True)
class Sine:
    amplitude: float
    freq_radps: float
    phase_rad: float = 0.0
    offset: float = 0.0

    def eval(self, t_s):
        return sine_math(t_s, self.amplitude, self.freq_radps, self.phase_rad, self.offset)


@dataclass(frozen=True)
class Gaussian:
    height: float
    center_s: float
    width_s: float

    def eval(self, t_s):
        return gaussian_math(t_s, self.height, self.center_s, self.width_s)


@dataclass(frozen=True)
class SmoothRamp:
    """v (t - tau (1 - e^(-t/tau))) for t >= 0: starts at rest, reaches speed v."""

    speed: float
    tau_s: float

    def eval(self, t_s):
        return smooth_ramp_math(t_s, self.speed, self.tau_s)


@dataclass(frozen=True)
class FilteredSquare:
    """A square wave of +-amplitude and ``period_s`` (high first, from t = 0), through
    omega^2 / (s + omega)^2 with zero initial state; closed form, exact derivatives."""

    amplitude: float
    period_s: float
    omega_f_radps: float

    def eval(self, t_s):
        return filtered_square_math(t_s, self.amplitude, self.period_s, self.omega_f_radps)


@dataclass(frozen=True)
class SignalSum:
    terms: tuple

    def eval(self, t_s):
        y = yd = ydd = 0.0
        for term in self.terms:
            a, b, c = term.eval(t_s)
            y += a
            yd += b
            ydd += c
        return y, yd, ydd


TERM_MATH = ((Constant, constant_math), (Sine, sine_math), (Gaussian, gaussian_math),
             (SmoothRamp, smooth_ramp_math), (FilteredSquare, filtered_square_math))
"""Each term class and its math function; a term's code is its index here."""


_KINDS: dict[str, tuple[type, tuple[str, ...], dict[str, float]]] = {
    "constant": (Constant, ("value",), {}),
    "sine": (Sine, ("amplitude", "freq_radps"), {"phase_rad": 0.0, "offset": 0.0}),
    "gaussian": (Gaussian, ("height", "center_s", "width_s"), {}),
    "smooth_ramp": (SmoothRamp, ("speed", "tau_s"), {}),
    "filtered_square": (FilteredSquare, ("amplitude", "period_s", "omega_f_radps"), {}),
}
_POSITIVE = {"width_s", "tau_s", "period_s", "omega_f_radps"}


def term_parameters(kind: str) -> dict[str, float | None]:
    """A term kind's parameters: required ones map to None, optional ones to their default
    (KeyError for an unknown kind)."""
    _, required, optional = _KINDS[kind]
    return {**{k: None for k in required}, **optional}


def signal_from_spec(terms: Any, where: str = "signal") -> SignalSum:
    """Build a channel from its data description (a number, or a list of term tables).

    Raises ValueError naming ``where``, the term and the problem: unknown kind or parameter,
    missing parameter, non-finite or non-positive value.
    """
    if isinstance(terms, (int, float)) and not isinstance(terms, bool):
        terms = [{"kind": "constant", "value": terms}]
    if not isinstance(terms, list):
        raise ValueError(f"{where}: expected a number or a list of terms, got {terms!r}")
    built = []
    for i, term in enumerate(terms):
        at = f"{where}[{i}]"
        if not isinstance(term, dict) or "kind" not in term:
            raise ValueError(f"{at}: expected a table with a 'kind' key, got {term!r}")
        kind = term["kind"]
        if kind not in _KINDS:
            raise ValueError(f"{at}: unknown kind {kind!r}; known: {sorted(_KINDS)}")
        cls, required, optional = _KINDS[kind]
        params = {k: v for k, v in term.items() if k != "kind"}
        check_keys(params, f"{at} ({kind})", required, optional)
        values = {**optional, **params}
        for k, v in values.items():
            values[k] = number(v, f"{at}.{k}", positive=k in _POSITIVE)
        built.append(cls(**{k: float(v) for k, v in values.items()}))
    return SignalSum(tuple(built))


def channels_from_spec(reference: dict, where: str) -> dict[str, SignalSum]:
    """The channels of a scenario's ``[reference]`` table (missing ones are left out)."""
    if not isinstance(reference, dict):
        raise ValueError(f"{where}: reference: expected a table of channels, got {reference!r}")
    channels = {}
    for name, terms in reference.items():
        if name not in REF_CHANNELS:
            raise ValueError(f"{where}: reference.{name}: unknown channel; expected one of "
                             f"{list(REF_CHANNELS)}")
        channels[name] = signal_from_spec(terms, f"{where}: reference.{name}")
    return channels


def bounds_from_spec(constraints: dict, where: str) -> dict[str, tuple[SignalSum, SignalSum]]:
    """The bounds of a scenario's ``[constraints.<channel>]`` tables: channel -> (lo, hi)."""
    if not isinstance(constraints, dict):
        raise ValueError(f"{where}: constraints: expected tables [constraints.<channel>], got "
                         f"{constraints!r}")
    bounds = {}
    for name, box in constraints.items():
        at = f"{where}: constraints.{name}"
        if name not in BOUND_CHANNELS:
            raise ValueError(f"{at}: unknown channel; expected one of {list(BOUND_CHANNELS)}")
        if not isinstance(box, dict) or set(box) != {"lo", "hi"}:
            raise ValueError(f"{at}: expected a table with exactly the keys 'lo' and 'hi', "
                             f"got {box!r}")
        bounds[name] = (signal_from_spec(box["lo"], f"{at}.lo"),
                        signal_from_spec(box["hi"], f"{at}.hi"))
    return bounds

"""External disturbance profiles d(t): objects chosen by name and parameters.

Each profile is a pure function of time with ``dim`` channels (the model's ``Disturbance``
layout): ``sample(t_s)`` maps times of shape ``(k,)`` to values ``(k, dim)``. Randomness is an
argument: ``RandomGusts`` draws its modes from the ``np.random.Generator`` it is given, once,
so the same seed gives the same gust at any sampling.

The papers' profiles (both RECONSTRUCTED, the papers' own functions were lost):
``cja2018`` is spec ``paper-cja2018-flapping-ppc.md`` section 3, ``ma2023`` is spec
``paper-ma2023-spa-sodo.md`` section 4.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from autopilot.mavlink.spec_check import check_keys


class Profile(Protocol):
    dim: int

    def sample(self, t_s: np.ndarray) -> np.ndarray: ...


def _vec(name: str, value, dim: int) -> np.ndarray:
    """A parameter as a vector over the channels: a number, or one number per channel."""
    items = value if isinstance(value, (list, tuple, np.ndarray)) else [value]
    if any(isinstance(v, (bool, str)) or not isinstance(v, (int, float, np.number))
           for v in items):
        raise ValueError(f"disturbance parameter {name!r}: expected a number or a list of "
                         f"numbers, got {value!r}")
    try:
        a = np.broadcast_to(np.asarray(value, dtype=float), (dim,)).copy()
    except ValueError:
        raise ValueError(f"disturbance parameter {name!r}: expected 1 or {dim} values, got "
                         f"{value!r}") from None
    if not np.all(np.isfinite(a)):
        raise ValueError(f"disturbance parameter {name!r} must be finite, got {value!r}")
    return a


@dataclass(frozen=True)
class Constant:
    """d(t) = value."""

    value: np.ndarray

    @property
    def dim(self) -> int:
        return len(self.value)

    def sample(self, t_s):
        return np.broadcast_to(self.value, (len(t_s), self.dim)).copy()


@dataclass(frozen=True)
class Sinusoid:
    """d(t) = offset + amplitude sin(freq t + phase), per channel."""

    amplitude: np.ndarray
    freq_radps: np.ndarray
    phase_rad: np.ndarray
    offset: np.ndarray

    @property
    def dim(self) -> int:
        return len(self.amplitude)

    def sample(self, t_s):
        arg = np.multiply.outer(t_s, self.freq_radps)
        arg += self.phase_rad
        return self.offset + self.amplitude * np.sin(arg)


@dataclass(frozen=True)
class Step:
    """d(t) = before for t < at_s, after from then on (not smooth: a test input)."""

    at_s: float
    before: np.ndarray
    after: np.ndarray

    @property
    def dim(self) -> int:
        return len(self.after)

    def sample(self, t_s):
        t = np.asarray(t_s, dtype=float)[:, None]
        return np.where(t < self.at_s, self.before, self.after)


@dataclass(frozen=True)
class RandomGusts:
    """Seeded smooth gusts: a sum of ``n_modes`` sinusoids per channel whose frequencies follow a
    first-order (Dryden-like) spectrum with corner ``corner_radps``, with random phases, scaled
    so that each channel's RMS is ``rms`` (OURS). Smooth, with bounded derivatives of every
    order, as the papers' assumptions on disturbances require."""

    rms: np.ndarray
    freq_radps: np.ndarray  # (n_modes, dim)
    phase_rad: np.ndarray  # (n_modes, dim)
    weight: np.ndarray  # (n_modes, dim)

    @classmethod
    def draw(cls, rng: np.random.Generator, rms, corner_radps: float, dim: int,
             n_modes: int = 16) -> "RandomGusts":
        if not (np.isfinite(corner_radps) and corner_radps > 0):
            raise ValueError(f"gust corner_radps must be > 0, got {corner_radps!r}")
        if n_modes < 1:
            raise ValueError(f"gust n_modes must be >= 1, got {n_modes!r}")
        rms = _vec("rms", rms, dim)
        # frequencies by inverse-CDF sampling of a Lorentzian spectrum truncated at 10 corners
        u = rng.uniform(0.0, 1.0, size=(n_modes, dim))
        freq = corner_radps * np.tan(u * np.arctan(10.0))
        phase = rng.uniform(0.0, 2.0 * np.pi, size=(n_modes, dim))
        weight = np.full((n_modes, dim), np.sqrt(2.0 / n_modes))  # unit RMS per channel
        return cls(rms=rms, freq_radps=freq, phase_rad=phase, weight=weight)

    @property
    def dim(self) -> int:
        return len(self.rms)

    def sample(self, t_s):
        t = np.ascontiguousarray(t_s, dtype=float).reshape(-1)
        out = np.empty((t.size, self.dim))
        _gusts()(t, self.freq_radps, self.phase_rad, self.weight, self.rms, out)
        return out


def _gusts_math(t_s, freq, phase, weight, rms, out):
    """``out[k, j] = rms[j] sum_i weight[i, j] sin(freq[i, j] t_s[k] + phase[i, j])``, the
    modes summed in order (numpy's sum over the modes' axis, bit for bit: tested). Compiled:
    on numpy, one step's nine substep times cost 28 us, most of the plant's step."""
    for k in range(t_s.size):
        for j in range(rms.size):
            acc = weight[0, j] * math.sin(freq[0, j] * t_s[k] + phase[0, j])
            for i in range(1, freq.shape[0]):
                acc += weight[i, j] * math.sin(freq[i, j] * t_s[k] + phase[i, j])
            out[k, j] = rms[j] * acc


@functools.cache
def _gusts():
    """``_gusts_math`` compiled (on first use)."""
    from autopilot.control.kernels import jit
    return jit(_gusts_math)


@dataclass(frozen=True)
class Sum:
    """The sum of several profiles of the same dimension."""

    parts: tuple = field(default_factory=tuple)
    dim_: int = 0

    @property
    def dim(self) -> int:
        return self.dim_

    def sample(self, t_s):
        out = np.zeros((len(t_s), self.dim))
        for part in self.parts:
            out += part.sample(t_s)
        return out


def cja2018(dim: int = 6, scale: float = 1.0) -> Sinusoid:
    """Spec cja2018 section 3: dv = 0.3 + 0.5 sin 0.5t, dp = 0.5 sin t, dq = 0.5 cos t,
    dr = 0.2 + 0.2 sin t, da = 0.1 sin 2t, db = 0.1 cos 2t (paper signs, z up)."""
    _require_dim("cja2018", dim, 6)
    half_pi = 0.5 * np.pi
    return Sinusoid(amplitude=scale * np.array([0.5, 0.5, 0.5, 0.2, 0.1, 0.1]),
                    freq_radps=np.array([0.5, 1.0, 1.0, 1.0, 2.0, 2.0]),
                    phase_rad=np.array([0.0, 0.0, half_pi, 0.0, 0.0, half_pi]),
                    offset=scale * np.array([0.3, 0.0, 0.0, 0.2, 0.0, 0.0]))


def ma2023(dim: int = 8, scale: float = 1.0) -> Sinusoid:
    """Spec ma2023 section 4: d1 (NED) = [0.6 sin 0.3t, 0.5 cos 0.25t, 1.5 + sin 0.4t],
    d2 = [0.3 sin 0.5t, 0.4 cos 0.4t, 0.2 sin 0.3t], d3 = [0.03 sin 0.8t, 0.03 cos 0.6t]."""
    _require_dim("ma2023", dim, 8)
    h = 0.5 * np.pi
    return Sinusoid(amplitude=scale * np.array([0.6, 0.5, 1.0, 0.3, 0.4, 0.2, 0.03, 0.03]),
                    freq_radps=np.array([0.3, 0.25, 0.4, 0.5, 0.4, 0.3, 0.8, 0.6]),
                    phase_rad=np.array([0.0, h, 0.0, 0.0, h, 0.0, 0.0, h]),
                    offset=scale * np.array([0.0, 0.0, 1.5, 0.0, 0.0, 0.0, 0.0, 0.0]))


def _require_dim(name: str, dim: int, expected: int) -> None:
    if dim != expected:
        raise ValueError(f"disturbance profile {name!r} has {expected} channels, the model "
                         f"has {dim}")


def make_profile(name: str, dim: int, rng: np.random.Generator, **params) -> Profile:
    """Build a profile by name. Parameters (vectors broadcast to ``dim`` channels):

    - ``none``: no parameters
    - ``constant``: value
    - ``sinusoid``: amplitude, freq_radps, phase_rad (default 0), offset (default 0)
    - ``step``: at_s, after, before (default 0)
    - ``gusts``: rms, corner_radps, n_modes (default 16); draws from ``rng``
    - ``cja2018``, ``ma2023``: scale (default 1)
    """
    def take(required: tuple[str, ...], optional: dict[str, object]) -> dict:
        check_keys(params, f"disturbance profile {name!r}", required, optional)
        return {**optional, **params}

    if name == "none":
        take((), {})
        return Constant(np.zeros(dim))
    if name == "constant":
        a = take(("value",), {})
        return Constant(_vec("value", a["value"], dim))
    if name == "sinusoid":
        a = take(("amplitude", "freq_radps"), {"phase_rad": 0.0, "offset": 0.0})
        return Sinusoid(*(_vec(k, a[k], dim) for k in ("amplitude", "freq_radps", "phase_rad",
                                                      "offset")))
    if name == "step":
        a = take(("at_s", "after"), {"before": 0.0})
        return Step(float(a["at_s"]), _vec("before", a["before"], dim),
                    _vec("after", a["after"], dim))
    if name == "gusts":
        a = take(("rms", "corner_radps"), {"n_modes": 16})
        return RandomGusts.draw(rng, a["rms"], float(a["corner_radps"]), dim, int(a["n_modes"]))
    if name in PAPER_PROFILES:
        a = take((), {"scale": 1.0})
        return PAPER_PROFILES[name](dim, float(a["scale"]))
    raise ValueError(f"unknown disturbance profile {name!r}; known: {sorted(PROFILE_NAMES)}")


PAPER_PROFILES = {"cja2018": cja2018, "ma2023": ma2023}
PROFILE_NAMES = ("none", "constant", "sinusoid", "step", "gusts", *PAPER_PROFILES)


def combine(profiles: list[Profile], dim: int) -> Profile:
    """One profile from several (their sum); no profile means zero disturbance."""
    for p in profiles:
        if p.dim != dim:
            raise ValueError(f"disturbance profile has {p.dim} channels, the model has {dim}")
    if not profiles:
        return Constant(np.zeros(dim))
    if len(profiles) == 1:
        return profiles[0]
    return Sum(tuple(profiles), dim)

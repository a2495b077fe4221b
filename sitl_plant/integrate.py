"""Fixed-step RK4 with substeps and actuator slew/magnitude limits, compiled once per model.

The step is written once, in plain Python over 1-D arrays, and compiled with numba around the
model's component-first ``rates`` (the single source of the model's math). A batch steps each
member through the same compiled step (in parallel threads), so a batch run equals the single
runs exactly.

Disturbances enter as samples: ``d_samples[2k]``, ``[2k+1]``, ``[2k+2]`` hold the disturbance at
the start, middle and end of substep k, so RK4 keeps its 4th order on time-varying
disturbances without calling Python inside the kernel. Inputs are held (zero-order hold) over
each substep after the slew limit has moved them toward the command.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Callable

import numba
import numpy as np


@lru_cache(maxsize=64)
def _half_steps(h_s: float, n_sub: int) -> np.ndarray:
    return 0.5 * h_s * np.arange(2 * n_sub + 1)


def substep_times_s(t0_s: float, h_s: float, n_sub: int) -> np.ndarray:
    """The 2 n_sub + 1 instants at which ``d_samples`` are taken."""
    return t0_s + _half_steps(h_s, n_sub)


@dataclass(frozen=True)
class Stepper:
    """Compiled stepping of one model.

    ``one(t0_s, x, u_cmd, u_act, lo, hi, rate, d_samples, p, h_s, n_sub) -> (x, u_act)``:
    x (n,), inputs (m,), d_samples (2 n_sub + 1, nd).
    ``batch(...)``: the same with x (B, n), inputs (B, m), d_samples (2 n_sub + 1, B, nd).
    ``py_one``: the uncompiled ``one`` (same source), for checking the compiled path.
    """

    one: Callable
    batch: Callable
    py_one: Callable


_STEPPERS: dict[Callable, Stepper] = {}


def compile_stepper(rates: Callable) -> Stepper:
    """Compile (once per process and model) the RK4 substepping kernel around ``rates``."""
    if rates in _STEPPERS:
        return _STEPPERS[rates]
    f = numba.njit(rates)

    def one(t0_s, x, u_cmd, u_act, lo, hi, rate, d_samples, p, h_s, n_sub):
        x = x.copy()
        u_act = u_act.copy()
        step_max = rate * h_s
        t_s = t0_s
        for k in range(n_sub):
            du = np.minimum(np.maximum(u_cmd - u_act, -step_max), step_max)
            u_act = np.minimum(np.maximum(u_act + du, lo), hi)
            d0 = d_samples[2 * k]
            dm = d_samples[2 * k + 1]
            d1 = d_samples[2 * k + 2]
            k1 = np.array(f(t_s, x, u_act, d0, p))
            k2 = np.array(f(t_s + 0.5 * h_s, x + (0.5 * h_s) * k1, u_act, dm, p))
            k3 = np.array(f(t_s + 0.5 * h_s, x + (0.5 * h_s) * k2, u_act, dm, p))
            k4 = np.array(f(t_s + h_s, x + h_s * k3, u_act, d1, p))
            x = x + (h_s / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            t_s = t0_s + (k + 1) * h_s
        return x, u_act

    one_c = numba.njit(one)

    def batch(t0_s, x, u_cmd, u_act, lo, hi, rate, d_samples, p, h_s, n_sub):
        x_out = np.empty_like(x)
        u_out = np.empty_like(u_act)
        for i in numba.prange(x.shape[0]):  # members are independent: one thread each
            xi, ui = one_c(t0_s, x[i], u_cmd[i], u_act[i], lo, hi, rate, d_samples[:, i, :],
                           p, h_s, n_sub)
            x_out[i] = xi
            u_out[i] = ui
        return x_out, u_out

    stepper = Stepper(one=one_c, batch=numba.njit(parallel=True)(batch), py_one=one)
    _STEPPERS[rates] = stepper
    return stepper

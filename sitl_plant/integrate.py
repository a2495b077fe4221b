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

from autopilot.control.kernels import jit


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
    ``rates``: the model's rates compiled, as ``one`` evaluates them (one call from Python
    costs a few microseconds where the Python source on numpy takes 15).
    """

    one: Callable
    batch: Callable
    py_one: Callable
    rates: Callable


_STEPPERS: dict[Callable, Stepper] = {}


def compile_stepper(rates: Callable) -> Stepper:
    """Compile (once per process and model; cached on disk by ``autopilot.control.kernels``'
    ``jit``) the RK4 substepping kernel around ``rates``."""
    if rates in _STEPPERS:
        return _STEPPERS[rates]
    f = jit(rates)

    def one(t0_s, x, u_cmd, u_act, lo, hi, rate, d_samples, p, h_s, n_sub):
        # element by element into two work vectors: no array is made per substep (the
        # per-substep temporaries of the array form were most of a control period's cost)
        x = x.copy()
        u_act = u_act.copy()
        x_mid = np.empty_like(x)
        t_s = t0_s
        for k in range(n_sub):
            for j in range(u_act.shape[0]):
                step_max = rate[j] * h_s
                du = np.minimum(np.maximum(u_cmd[j] - u_act[j], -step_max), step_max)
                u_act[j] = np.minimum(np.maximum(u_act[j] + du, lo[j]), hi[j])
            d0 = d_samples[2 * k]
            dm = d_samples[2 * k + 1]
            d1 = d_samples[2 * k + 2]
            k1 = f(t_s, x, u_act, d0, p)
            for i in range(x.shape[0]):
                x_mid[i] = x[i] + (0.5 * h_s) * k1[i]
            k2 = f(t_s + 0.5 * h_s, x_mid, u_act, dm, p)
            for i in range(x.shape[0]):
                x_mid[i] = x[i] + (0.5 * h_s) * k2[i]
            k3 = f(t_s + 0.5 * h_s, x_mid, u_act, dm, p)
            for i in range(x.shape[0]):
                x_mid[i] = x[i] + h_s * k3[i]
            k4 = f(t_s + h_s, x_mid, u_act, d1, p)
            for i in range(x.shape[0]):
                x[i] = x[i] + (h_s / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
            t_s = t0_s + (k + 1) * h_s
        return x, u_act

    one_c = jit(one)

    def batch(t0_s, x, u_cmd, u_act, lo, hi, rate, d_samples, p, h_s, n_sub):
        x_out = np.empty_like(x)
        u_out = np.empty_like(u_act)
        for i in numba.prange(x.shape[0]):  # members are independent: one thread each
            xi, ui = one_c(t0_s, x[i], u_cmd[i], u_act[i], lo, hi, rate, d_samples[:, i, :],
                           p, h_s, n_sub)
            x_out[i] = xi
            u_out[i] = ui
        return x_out, u_out

    stepper = Stepper(one=one_c, batch=jit(batch, parallel=True), py_one=one, rates=f)
    _STEPPERS[rates] = stepper
    return stepper

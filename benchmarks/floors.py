"""The floor a closed-loop figure is read against, measured in the same run: the plant alone,
stepped by its own compiled RK4 step in one compiled loop (no controller, no Python between
periods), under its hover-trim input and no disturbance, for the same periods and members.

    plant_floor(scenario, sim_s, batch) -> helicopter-seconds per wall second

The best of three runs. A closed loop can at best match it (its plant does the same work, plus
a controller update per period); ``loop / floor`` says how much of the loop's time the plant
takes.
"""

from __future__ import annotations

import time

import numba
import numpy as np

from sitl_plant.scenario import load_scenario

_LOOPS: dict = {}


def _plant_loop(one, parallel: bool):
    """A compiled loop that steps each of B members ``n`` control periods with ``one``
    (members in parallel threads if ``parallel``, as the closed loop flies a batch)."""
    if (one, parallel) in _LOOPS:
        return _LOOPS[one, parallel]

    def fly(n, t0_s, period_s, x, u, lo, hi, rate, d, p, h_s, n_sub):
        for i in numba.prange(x.shape[0]):
            xi, ui = x[i].copy(), u[i].copy()
            for k in range(n):
                xi, ui = one(t0_s + k * period_s, xi, u[i], ui, lo, hi, rate, d, p, h_s, n_sub)
            x[i] = xi
        return x

    _LOOPS[one, parallel] = fly = numba.njit(parallel=parallel)(fly)
    return fly


def plant_floor(scenario: str, sim_s: float, batch: int) -> float:
    """Helicopter-seconds per wall second of the plant alone (compile excluded)."""
    sc = load_scenario(scenario)
    plant = sc.make_plant(np.tile(sc.x0, (batch, 1)))
    period_us = sc.control_period_us
    n_sub, h_s = period_us // plant.plant_dt_us, plant.plant_dt_us * 1e-6
    lim = plant.limits
    d = np.zeros((2 * n_sub + 1, sc.model.n_dist))
    fly = _plant_loop(plant.stepper.one, batch > 1)
    args = (plant.x.copy(), plant.u_applied.copy(), lim.lo, lim.hi, lim.rate_per_s, d,
            plant.kernel_params, h_s, n_sub)
    fly(2, 0.0, period_us * 1e-6, *args)  # compile
    n = max(1, int(round(sim_s * 1e6 / period_us)))
    walls = []
    for _ in range(3):  # the best of three: a floor
        t0 = time.perf_counter()
        fly(n, 0.0, period_us * 1e-6, *args)
        walls.append(time.perf_counter() - t0)
    return n * period_us * 1e-6 * batch / min(walls)

"""Scenarios as data: TOML files (shipped: ``autopilot.mavlink.scenario_file.SCENARIO_DIR``),
validated on load.

A scenario names a model, its true parameters, initial state, actuator limits, disturbances,
reference and time-varying constraints, duration and rates. Loading either returns a complete
``Scenario`` or raises ``ScenarioError`` naming the file, the key and what was expected (an
unknown key, a missing field, a wrong unit, a non-finite number); nothing is half-loaded.

What the autopilot and the ground tools read too (the ``[scenario]`` table with the rates, the
reference, the constraints) is read by the one loader they share,
``autopilot.mavlink.scenario_file``; this module builds the simulator's part on top of it: the
model, its parameters and uncertainty, the initial state, actuator limits and disturbances.
Where the shipped files live and what a scenario name means are that module's too
(``find_scenario``, ``scenario_names``).

Keys carry their unit as a suffix (``duration_s``); a key whose stem matches an expected key but
whose unit differs (``duration_ms``) is reported as a wrong unit. See ``README.md`` for the
format; the papers' scenarios are ``cja2018_flapping.toml`` and ``ma2023_cave.toml``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from autopilot.guidance.reference import Trajectory
from autopilot.mavlink.scenario_file import (ScenarioError, ScenarioFile, find_scenario,
                                             read_toml, scenario_file_from_data)
from autopilot.mavlink.spec_check import check_keys, number

from .disturbances import PROFILE_NAMES, Profile, combine, make_profile
from .models import Model, get_model
from .models.model import ActuatorLimits
from .models.six_dof import PRESETS as SIX_DOF_PRESETS
from .plant import Plant

PRESETS = {"flapping_attitude": {}, "six_dof": SIX_DOF_PRESETS}


DEFAULT_CONTROLLER = "hover"
"""The in-process loop's controller for a scenario whose file names none."""

AIRBORNE_START_M = 0.5
"""A scenario that does not say how it starts (``[scenario] start``) starts in flight when its
initial height is more than this above home's ground plane (down 0), else on the ground."""

__all__ = ["AIRBORNE_START_M", "DEFAULT_CONTROLLER", "PRESETS", "Scenario", "ScenarioError",
           "load_scenario", "scenario_from_data"]


@dataclass(frozen=True)
class Scenario:
    """A loaded, validated scenario (see the module docstring)."""

    name: str
    source: str
    description: str
    model: Model
    params: Any
    uncertainty: Any
    x0: np.ndarray
    u0: np.ndarray
    limits: ActuatorLimits
    disturbance: Profile
    trajectory: Trajectory
    duration_s: float
    control_period_us: int
    plant_dt_us: int
    seed: int
    controller: str
    start: str | None = None  # the file's [scenario] start, or None (derived)

    @property
    def control_rate_hz(self) -> float:
        return 1e6 / self.control_period_us

    @property
    def starts_in_flight(self) -> bool:
        """Whether the run begins flying: the rotor at the initial inputs (the hover trim),
        the autopilot armed at its first state, nothing levelled or held by the ground; else
        it begins at rest on the ground, rotor stopped. What the file says (``start``), else
        more than AIRBORNE_START_M above down 0. The in-process loop always flies from
        ``x0``; a SITL plant and autopilot start a scenario in flight exactly there too
        (the 2018 paper's starts in flight at z = 0, so its file says so)."""
        if self.start is not None:
            return self.start == "in_flight"
        return float(self.x0[self.model.state_names.index("pos_d_m")]) < -AIRBORNE_START_M

    def kernel_params(self):
        return self.model.kernel_params(self.params, self.uncertainty)

    def make_plant(self, x0: np.ndarray | None = None) -> Plant:
        """A fresh plant at the scenario's initial state (or ``x0``, e.g. a batch ``(B, n)``)."""
        return Plant(self.model, self.kernel_params(), self.x0 if x0 is None else x0, self.u0,
                     self.limits, self.plant_dt_us, self.disturbance)


def _check_keys(table: Any, where: str, required: set[str], optional: set[str]) -> None:
    try:
        check_keys(table, where, required, optional)
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None


def _number(value: Any, where: str, positive: bool = False) -> float:
    try:
        return number(value, where, positive)
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None


def _string(value: Any, where: str, choices=None) -> str:
    if not isinstance(value, str):
        raise ScenarioError(f"{where}: expected a string, got {value!r}")
    if choices is not None and value not in choices:
        raise ScenarioError(f"{where}: {value!r} is not one of {sorted(choices)}")
    return value


def load_scenario(name_or_path: str | Path, seed: int | None = None) -> Scenario:
    """Load a scenario by path or by the name of a shipped one (``find_scenario``); ``seed``
    replaces the file's seed (it drives every random disturbance)."""
    path = find_scenario(name_or_path)
    return scenario_from_data(read_toml(path), str(path), seed)


def scenario_from_data(data: dict, source: str, seed: int | None = None) -> Scenario:
    """A scenario from already-parsed TOML data (e.g. a campaign's per-sample variant of a
    file); ``source`` names it in error messages."""
    common = scenario_file_from_data(data, source)  # what every process reads
    try:
        return _build(common, seed)
    except ScenarioError:
        raise
    except ValueError as exc:  # from the signal, profile and model builders
        msg = str(exc)
        raise ScenarioError(msg if msg.startswith(source) else f"{source}: {msg}") from None


_TRIMS: dict = {}


def _hover_trim(model, params) -> tuple[np.ndarray, np.ndarray]:
    """``model.hover_trim(params)``, remembered per model and parameters (a Newton solve: a
    campaign builds each sample's scenario twice, and every chunk its nominal one); copies."""
    key = (model.hover_trim, params)
    try:
        hash(key)
    except TypeError:  # parameters that do not hash: solve each time
        return model.hover_trim(params)
    if key not in _TRIMS:
        if len(_TRIMS) > 256:
            _TRIMS.clear()
        _TRIMS[key] = model.hover_trim(params)
    x0, u0 = _TRIMS[key]
    return x0.copy(), u0.copy()


def _build(common: ScenarioFile, seed_override: int | None) -> Scenario:
    data, src = common.data, common.source
    try:
        model = get_model(common.model)
    except ValueError as exc:
        raise ScenarioError(f"{src}: scenario.model: {exc}") from None
    seed = common.seed if seed_override is None else seed_override
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f"{src}: seed: expected a non-negative integer, got {seed!r}")
    rng = np.random.default_rng(seed)

    # plant: parameters, uncertainty, initial state, actuator limits
    pl = data["plant"]
    w = f"{src}: plant"
    _check_keys(pl, w, set(), {"preset", "params", "uncertainty", "uncertainty_scale",
                               "initial_state", "actuator_limits"})
    presets = PRESETS[model.name]
    preset = _string(pl.get("preset", "default"), f"{w}.preset", {"default", *presets})
    params = presets[preset]() if preset != "default" else model.params_type()
    overrides = pl.get("params", {})
    _check_keys(overrides, f"{w}.params", set(), {f.name for f in fields(model.params_type)})
    params = replace(params, **{k: _number(v, f"{w}.params.{k}") for k, v in overrides.items()})
    unc_name = _string(pl.get("uncertainty", "none"), f"{w}.uncertainty",
                       {"none", *model.uncertainties})
    unc_scale = _number(pl.get("uncertainty_scale", 1.0), f"{w}.uncertainty_scale")
    uncertainty = None if unc_name == "none" else model.uncertainties[unc_name](unc_scale)
    model.kernel_params(params, uncertainty)  # the model's own consistency checks

    x0, u0 = _hover_trim(model, params)
    init = pl.get("initial_state", {})
    _check_keys(init, f"{w}.initial_state", set(), set(model.state_names))
    for k, v in init.items():
        x0[model.state_names.index(k)] = _number(v, f"{w}.initial_state.{k}")

    limits = model.default_limits(params)
    lim_tab = pl.get("actuator_limits", {})
    _check_keys(lim_tab, f"{w}.actuator_limits", set(), set(model.input_names))
    changes: dict[str, dict[str, float]] = {"lo": {}, "hi": {}, "rate_per_s": {}}
    for inp, tab in lim_tab.items():
        wl = f"{w}.actuator_limits.{inp}"
        _check_keys(tab, wl, set(), {"lo", "hi", "rate_per_s"})
        for k, v in tab.items():
            changes[k][inp] = _number(v, f"{wl}.{k}", positive=(k == "rate_per_s"))
    try:
        limits = limits.replace(model.input_names, **changes)
    except ValueError as exc:
        raise ScenarioError(f"{w}.actuator_limits: {exc}") from None

    # disturbances, summed
    dist_list = data.get("disturbance", [])
    if not isinstance(dist_list, list):
        raise ScenarioError(f"{src}: disturbance: expected an array of tables [[disturbance]]")
    profiles = []
    for i, tab in enumerate(dist_list):
        wd = f"{src}: disturbance[{i}]"
        if not isinstance(tab, dict) or "profile" not in tab:
            raise ScenarioError(f"{wd}: missing key(s) ['profile']")
        prof = _string(tab["profile"], f"{wd}.profile", set(PROFILE_NAMES))
        try:
            profiles.append(make_profile(prof, model.n_dist, rng,
                                         **{k: v for k, v in tab.items() if k != "profile"}))
        except ValueError as exc:
            raise ScenarioError(f"{wd}: {exc}") from None
    disturbance = combine(profiles, model.n_dist)

    trajectory = Trajectory(channels=common.reference, bounds=common.bounds)
    return Scenario(name=common.name, source=src, description=common.description,
                    model=model, params=params, uncertainty=uncertainty, x0=x0, u0=u0,
                    limits=limits, disturbance=disturbance, trajectory=trajectory,
                    duration_s=common.duration_s, control_period_us=common.control_period_us,
                    plant_dt_us=common.plant_dt_us, seed=seed,
                    controller=common.controller or DEFAULT_CONTROLLER, start=common.start)

"""Scenarios as data: TOML files under ``sitl_plant/scenarios/``, validated on load.

A scenario names a model, its true parameters, initial state, actuator limits, disturbances,
reference and time-varying constraints, duration and rates. Loading either returns a complete
``Scenario`` or raises ``ScenarioError`` naming the file, the key and what was expected (an
unknown key, a missing field, a wrong unit, a non-finite number); nothing is half-loaded.

Keys carry their unit as a suffix (``duration_s``); a key whose stem matches an expected key but
whose unit differs (``duration_ms``) is reported as a wrong unit. See ``README.md`` for the
format; the papers' scenarios are ``cja2018_flapping.toml`` and ``ma2023_cave.toml``.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from autopilot.guidance.reference import Trajectory, trajectory_from_spec
from autopilot.spec_check import check_keys, number

from .disturbances import PROFILE_NAMES, Profile, combine, make_profile
from .models import Model, get_model
from .models.model import ActuatorLimits
from .models.six_dof import PRESETS as SIX_DOF_PRESETS
from .plant import Plant

SCENARIO_DIR = Path(__file__).with_name("scenarios")
PRESETS = {"flapping_attitude": {}, "six_dof": SIX_DOF_PRESETS}


class ScenarioError(ValueError):
    """A scenario file is invalid; the message names the file, the key and the expectation."""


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


def _finite_tree(value: Any, where: str) -> None:
    """Every number anywhere in the file must be finite (TOML allows nan and inf)."""
    if isinstance(value, dict):
        for k, v in value.items():
            _finite_tree(v, f"{where}.{k}")
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _finite_tree(v, f"{where}[{i}]")
    elif isinstance(value, float) and not math.isfinite(value):
        raise ScenarioError(f"{where}: expected a finite number, got {value!r}")


def _period_us(rate_hz: float, where: str) -> int:
    period = 1e6 / rate_hz
    if abs(period - round(period)) > 1e-6:
        raise ScenarioError(f"{where}: {rate_hz} Hz has no whole-microsecond period")
    return int(round(period))


def load_scenario(name_or_path: str | Path, seed: int | None = None) -> Scenario:
    """Load a scenario by name (a file in ``sitl_plant/scenarios/``) or by path; ``seed``
    replaces the file's seed (it drives every random disturbance)."""
    path = Path(name_or_path)
    if not path.suffix:
        path = SCENARIO_DIR / f"{name_or_path}.toml"
    if not path.is_file():
        known = sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))
        raise ScenarioError(f"{path}: no such scenario file (known scenarios: {known})")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    return scenario_from_data(data, str(path), seed)


def scenario_from_data(data: dict, source: str, seed: int | None = None) -> Scenario:
    """A scenario from already-parsed TOML data (e.g. a campaign's per-sample variant of a
    file); ``source`` names it in error messages."""
    try:
        return _build(data, source, seed)
    except ScenarioError:
        raise
    except ValueError as exc:  # from the signal, profile and model builders
        msg = str(exc)
        raise ScenarioError(msg if msg.startswith(source) else f"{source}: {msg}") from None


def _build(data: dict, src: str, seed_override: int | None) -> Scenario:
    _finite_tree(data, src)
    _check_keys(data, src, {"scenario", "plant"},
                {"disturbance", "reference", "constraints"})
    sc = data["scenario"]
    w = f"{src}: scenario"
    _check_keys(sc, w, {"name", "model", "duration_s", "control_rate_hz", "plant_rate_hz"},
                {"description", "paper", "seed", "controller"})
    name = _string(sc["name"], f"{w}.name")
    model = get_model(_string(sc["model"], f"{w}.model"))
    duration_s = _number(sc["duration_s"], f"{w}.duration_s", positive=True)
    control_us = _period_us(_number(sc["control_rate_hz"], f"{w}.control_rate_hz", True),
                            f"{w}.control_rate_hz")
    plant_us = _period_us(_number(sc["plant_rate_hz"], f"{w}.plant_rate_hz", True),
                          f"{w}.plant_rate_hz")
    if control_us % plant_us:
        raise ScenarioError(f"{w}.plant_rate_hz: the plant step ({plant_us} us) must divide the "
                            f"control period ({control_us} us) exactly")
    seed = sc.get("seed", 0) if seed_override is None else seed_override
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f"{w}.seed: expected a non-negative integer, got {seed!r}")
    controller = _string(sc.get("controller", "hover"), f"{w}.controller")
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

    x0, u0 = model.hover_trim(params)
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

    trajectory = trajectory_from_spec(data.get("reference", {}), data.get("constraints", {}),
                                      src)
    return Scenario(name=name, source=src, description=str(sc.get("description", "")),
                    model=model, params=params, uncertainty=uncertainty, x0=x0, u0=u0,
                    limits=limits, disturbance=disturbance, trajectory=trajectory,
                    duration_s=duration_s, control_period_us=control_us, plant_dt_us=plant_us,
                    seed=seed, controller=controller)


def scenario_names() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))

"""Scenario files as every process reads them: one loader of what the SITL's plant, the
autopilot and the ground tools all take from a scenario TOML.

A scenario file (format: the README's "Scenario files"; the papers' and the SITL's are
shipped in ``autopilot/mavlink/scenarios/``, see below) holds

* ``[scenario]``: name, model, ``duration_s``, ``control_rate_hz``, ``plant_rate_hz`` (the
  plant step divides the control period), optional seed, controller, description, paper, and
  ``start`` (``"in_flight"`` or ``"on_ground"``; absent: from the initial height, see
  ``sitl_plant.scenario.Scenario.starts_in_flight``);
* ``[reference]``: the reference channels, and ``[constraints.<channel>]``: the time-varying
  bounds (signals of ``autopilot.mavlink.signals``);
* ``[plant]`` and ``[[disturbance]]``: the true helicopter, which only the simulator reads
  (``sitl_plant.scenario`` builds them on top of this loader, from ``ScenarioFile.data``).

``read_scenario_file`` returns a complete ``ScenarioFile`` or raises ``ScenarioError`` naming
the file, the key and what was expected (unknown key, missing field, wrong unit such as
``duration_ms``, non-finite number anywhere in the file); nothing is half-loaded. It lives with
the published MAVLink interface, beside the signals, because the autopilot (control rate,
bounds, attitude reference) and a ground station (the reference it streams) read the same file
as the simulator: one parser, not three.

Where the shipped scenario files live, and finding one by name (``SCENARIO_DIR``,
``scenario_names``, ``find_scenario``), is here too: the only place that knows the folder. The
files are package data beside this loader (``pyproject.toml``), not in ``sitl_plant``: every
process reads them through this module, and a ground tool may load nothing of ours but
``autopilot.mavlink``, so with the files in the simulator's package either the ground tool or
this published interface would have to reach into the simulator's folder. A name is looked up
as the simulator, the autopilot and ``heli-gcs fly-scenario`` all take it: a path to an
existing file is that file, else a bare name (``.toml`` optional) is a shipped scenario.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .spec_check import check_keys, number

from .signals import SignalSum, bounds_from_spec, channels_from_spec

TOP_LEVEL = ({"scenario", "plant"}, {"disturbance", "reference", "constraints"})
SCENARIO_KEYS = ({"name", "model", "duration_s", "control_rate_hz", "plant_rate_hz"},
                 {"description", "paper", "seed", "controller", "start"})
SCENARIO_DIR = Path(__file__).with_name("scenarios")
"""The shipped scenario files (package data; see the module docstring)."""
STARTS = ("in_flight", "on_ground")
"""Values of ``[scenario] start``: the run begins flying (rotor at the trim, armed) or at rest."""


class ScenarioError(ValueError):
    """A scenario file is invalid; the message names the file, the key and the expectation."""


@dataclass(frozen=True)
class ScenarioFile:
    """What a scenario file says that more than one process reads (see the module docstring);
    ``data`` is the whole parsed file, every number in it checked finite."""

    source: str
    name: str
    model: str
    description: str
    duration_s: float
    control_period_us: int
    plant_dt_us: int
    seed: int
    controller: str | None  # None: the file names none
    start: str | None  # "in_flight", "on_ground", or None: the file does not say
    reference: dict[str, SignalSum]
    bounds: dict[str, tuple[SignalSum, SignalSum]]
    data: dict

    @property
    def control_rate_hz(self) -> float:
        return 1e6 / self.control_period_us

    @property
    def plant_rate_hz(self) -> float:
        return 1e6 / self.plant_dt_us


def period_us(rate_hz: float, where: str) -> int:
    """The whole-microsecond period of ``rate_hz``; ScenarioError naming ``where`` if none."""
    period = 1e6 / rate_hz
    if abs(period - round(period)) > 1e-6:
        raise ScenarioError(f"{where}: {rate_hz} Hz has no whole-microsecond period")
    return int(round(period))


def scenario_names() -> list[str]:
    """The shipped scenarios' names (their file stems), sorted."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def find_scenario(name_or_path: str | Path) -> Path:
    """The scenario file ``name_or_path`` means: an existing file itself, else the shipped
    ``<name>.toml`` of a bare name (``.toml`` optional); ScenarioError naming the shipped ones
    otherwise."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    if path.parent == Path("."):
        shipped = SCENARIO_DIR / f"{path.name.removesuffix('.toml')}.toml"
        if shipped.is_file():
            return shipped
    raise ScenarioError(f"{name_or_path}: no such scenario file (shipped scenarios: "
                        f"{scenario_names()})")


def read_toml(path: str | Path) -> dict:
    """A scenario file's parsed TOML; ScenarioError when absent or not TOML."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read the scenario file: {exc.strerror or exc}"
                            ) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None


def read_scenario_file(path: str | Path) -> ScenarioFile:
    """Load and validate the scenario file at ``path``."""
    return scenario_file_from_data(read_toml(path), str(path))


def scenario_file_from_data(data: dict, source: str) -> ScenarioFile:
    """A ScenarioFile from already-parsed TOML data (e.g. a campaign's per-sample variant of a
    file); ``source`` names it in error messages."""
    try:
        return _build(data, source)
    except ScenarioError:
        raise
    except ValueError as exc:  # from the checks and the signal builders
        msg = str(exc)
        raise ScenarioError(msg if msg.startswith(source) else f"{source}: {msg}") from None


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


def _string(value: Any, where: str) -> str:
    if not isinstance(value, str):
        raise ScenarioError(f"{where}: expected a string, got {value!r}")
    return value


def _build(data: dict, src: str) -> ScenarioFile:
    _finite_tree(data, src)
    check_keys(data, src, *TOP_LEVEL)
    sc = data["scenario"]
    w = f"{src}: scenario"
    check_keys(sc, w, *SCENARIO_KEYS)
    name = _string(sc["name"], f"{w}.name")
    model = _string(sc["model"], f"{w}.model")
    duration_s = number(sc["duration_s"], f"{w}.duration_s", positive=True)
    control_us = period_us(number(sc["control_rate_hz"], f"{w}.control_rate_hz", True),
                           f"{w}.control_rate_hz")
    plant_us = period_us(number(sc["plant_rate_hz"], f"{w}.plant_rate_hz", True),
                         f"{w}.plant_rate_hz")
    if control_us % plant_us:
        raise ScenarioError(f"{w}.plant_rate_hz: the plant step ({plant_us} us) must divide the "
                            f"control period ({control_us} us) exactly")
    seed = sc.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f"{w}.seed: expected a non-negative integer, got {seed!r}")
    controller = (_string(sc["controller"], f"{w}.controller") if "controller" in sc
                  else None)
    start = _string(sc["start"], f"{w}.start") if "start" in sc else None
    if start is not None and start not in STARTS:
        raise ScenarioError(f"{w}.start: {start!r} is not one of {list(STARTS)}")
    reference = channels_from_spec(data.get("reference", {}), src)
    bounds = bounds_from_spec(data.get("constraints", {}), src)
    return ScenarioFile(source=src, name=name, model=model,
                        description=str(sc.get("description", "")), duration_s=duration_s,
                        control_period_us=control_us, plant_dt_us=plant_us, seed=seed,
                        controller=controller, start=start, reference=reference,
                        bounds=bounds, data=data)

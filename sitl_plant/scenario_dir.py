"""Where the scenario files live and how a name finds one: the part of ``sitl_plant.scenario``
that needs neither numpy nor the models (``heli-sitl`` resolves a name before it starts the
processes, and its start-up must not wait for numba)."""

from __future__ import annotations

from pathlib import Path

from autopilot.mavlink.scenario_file import ScenarioError

SCENARIO_DIR = Path(__file__).with_name("scenarios")


def scenario_names() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def scenario_path(name_or_path: str | Path) -> Path:
    """The file of a scenario name (one in ``sitl_plant/scenarios/``) or path; ScenarioError
    listing the known names if there is none."""
    path = Path(name_or_path)
    if not path.suffix:
        path = SCENARIO_DIR / f"{name_or_path}.toml"
    if not path.is_file():
        raise ScenarioError(f"{path}: no such scenario file (known scenarios: {scenario_names()})")
    return path

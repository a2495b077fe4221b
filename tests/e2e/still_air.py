"""The SITL's default scenario (``sitl_six_dof``) without its gusts: still air, for flights
whose exact path is compared or measured (a gust profile is a function of simulated time, so
it would differ with the tick a ground command arrives at)."""

from __future__ import annotations

import re
from pathlib import Path

from sitl_plant.disturbances import Constant
from autopilot.mavlink.scenario_file import SCENARIO_DIR
from sitl_plant.scenario import load_scenario


def still_air_scenario(tmp_path: Path) -> Path:
    """A copy of ``sitl_six_dof.toml`` without its ``[[disturbance]]`` table, in ``tmp_path``."""
    text = (SCENARIO_DIR / "sitl_six_dof.toml").read_text()
    still, n = re.subn(r"(?ms)^\[\[disturbance\]\].*?(?=^\[)", "", text)
    assert n == 1
    path = Path(tmp_path) / "sitl_still_air.toml"
    path.write_text(still.replace('name = "sitl_six_dof"', 'name = "sitl_still_air"'))
    dist = load_scenario(path).disturbance
    assert isinstance(dist, Constant) and not dist.value.any()
    return path

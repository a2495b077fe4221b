"""Helpers for the campaign tests: campaign files derived from the shipped ones (shorter, fewer
samples) written into the test's directory."""

import tomllib
from pathlib import Path

import pytest

from sitl_plant.campaign.sampling import to_toml

CAMPAIGNS = Path(__file__).resolve().parents[2] / "campaigns"


def derive(tmp_path: Path, name: str, **changes) -> Path:
    """``campaigns/<name>.toml`` with ``[campaign]`` keys changed, written to ``tmp_path``."""
    data = tomllib.loads((CAMPAIGNS / f"{name}.toml").read_text())
    data["campaign"].update(changes)
    path = tmp_path / f"{name}.toml"
    path.write_text(to_toml(data))
    return path


@pytest.fixture
def derived(tmp_path):
    return lambda name, **changes: derive(tmp_path, name, **changes)

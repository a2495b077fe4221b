"""Campaign files are validated on load with errors naming the file, the key and what was
expected; per-sample draws depend only on the campaign seed and the sample number."""

import tomllib

import numpy as np
import pytest

from sitl_plant.campaign.sampling import draw_sample, sample_scenario, to_toml
from sitl_plant.campaign.spec import CampaignError, load_campaign, load_campaigns
from sitl_plant.scenario import load_scenario

from .conftest import CAMPAIGNS

BASE = """
[campaign]
name = "t"
scenario = "ma2023_cave"
controllers = ["safe_sodo"]
samples = 4
"""


def _load(tmp_path, text):
    path = tmp_path / "c.toml"
    path.write_text(text)
    return load_campaign(path)


@pytest.mark.parametrize("extra,expect", [
    ("[campaign.extra]\n", "campaign.extra: unknown key"),
    ("[params.mass_g]\ndist = 'uniform'\nlo = 0\nhi = 1\n", "params.mass_g: wrong unit"),
    ("[params.wing_area_m]\ndist = 'uniform'\nlo = 0\nhi = 1\n", "params.wing_area_m: unknown key"),
    ("[params.mass_kg]\ndist = 'beta'\n", "params.mass_kg.dist: 'beta' is not one of"),
    ("[params.mass_kg]\ndist = 'uniform'\nlo = 0.1\nhi = -0.1\n", "expected lo <= hi"),
    ("[params.mass_kg]\ndist = 'normal'\nmean = 0\n", "missing key(s) ['std']"),
    ("[disturbance.scale]\ndist = 'grid'\nvalues = []\n", "disturbance.scale.values"),
    ("[disturbance.gusts]\nrms = [1, 2]\ncorner_radps = 1\n", "expected 1 or 8 values"),
    ("[initial_state.pos_x_m]\ndist = 'fixed'\nvalue = 1\n", "initial_state.pos_x_m: unknown key"),
    ("[uncertainty_scale]\ndist = 'fixed'\nvalue = 1\n", "has no uncertainty set"),
    ("[metrics]\nsettling_band = { phi_rad = 0.1 }\n", "settling_band.phi_rad: unknown key"),
])
def test_a_bad_campaign_names_the_file_and_the_key(tmp_path, extra, expect):
    with pytest.raises(CampaignError) as err:
        _load(tmp_path, BASE + extra)
    assert str(tmp_path / "c.toml") in str(err.value) and expect in str(err.value)


@pytest.mark.parametrize("old,new,expect", [
    ('controllers = ["safe_sodo"]', 'controllers = ["backstepping"]', "no controller 'backstepping' for model 'six_dof'"),
    ('samples = 4', 'samples = 0', "campaign.samples: expected an integer >= 1"),
    ('scenario = "ma2023_cave"', 'scenario = "nowhere"', "no scenario 'nowhere'"),
])
def test_bad_campaign_values_are_refused(tmp_path, old, new, expect):
    with pytest.raises(CampaignError, match=expect):
        _load(tmp_path, BASE.replace(old, new))


def test_the_shipped_campaigns_load():
    for path in sorted(CAMPAIGNS.glob("*.toml")):
        for c in load_campaigns(path):  # one, or one per [[set]]
            assert c.samples > 0 and c.controllers


def test_a_sample_draws_the_same_alone_and_depends_only_on_seed_and_index():
    c = load_campaign(CAMPAIGNS / "smoke.toml")
    all_draws = [draw_sample(c, i) for i in range(c.samples)]
    assert draw_sample(c, 37) == all_draws[37]  # drawn alone, later, the same
    # the children of SeedSequence(seed).spawn, as documented
    child = np.random.SeedSequence(c.seed).spawn(c.samples)[37]
    assert np.random.default_rng(child).uniform(-0.1, 0.1) == all_draws[37].values["param_mass_kg"]
    # different samples differ, and the grid of the comparison is stratified
    assert len({d.scenario_seed for d in all_draws}) == c.samples
    cmp = load_campaign(CAMPAIGNS / "ma2023_comparison.toml")
    assert [draw_sample(cmp, i).values["scale"] for i in range(5)] == [0.5, 1.0, 1.5, 2.0, 0.5]


def test_the_sample_scenario_round_trips_through_toml_as_the_sitl_loads_it(tmp_path):
    # GIVEN a sample's scenario data written as TOML (what the SITL mode's plant loads)
    c = load_campaign(CAMPAIGNS / "smoke.toml")
    nominal = load_scenario("ma2023_cave")
    sc, data = sample_scenario(c, draw_sample(c, 3), nominal)
    path = tmp_path / "s.toml"
    path.write_text(to_toml(data))
    assert tomllib.loads(path.read_text()) == data
    # THEN the loaded scenario is the same plant: parameters, state, disturbance
    again = load_scenario(path)
    assert again.params == sc.params and np.array_equal(again.x0, sc.x0)
    t = np.linspace(0.0, 2.0, 50)
    assert np.array_equal(again.disturbance.sample(t), sc.disturbance.sample(t))
    assert sc.params.mass_kg == nominal.params.mass_kg * (1 + draw_sample(c, 3).values["param_mass_kg"])

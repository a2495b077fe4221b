"""The campaign's compiled batch (``sitl_plant.campaign.compiled``) gives exactly the rows of
its Python loop (``simulate(..., compiled=False)``): the same metrics, statuses, stop times
and messages, members lost mid-flight included, for the cave's own reshaped trajectories and
the 2018 model's controller that reads no bounds."""

import math

import pytest

from sitl_plant.campaign import load_campaigns
from sitl_plant.campaign.runner import _sample_columns
from sitl_plant.campaign.simulate import simulate

from .conftest import CAMPAIGNS


def _same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(
        a[k] == b[k] or (isinstance(a[k], float) and math.isnan(a[k]) and math.isnan(b[k]))
        for k in a)


@pytest.mark.parametrize("set_name,controller,samples,duration_s,lost", [
    ("cave2023", "safe_sodo_rbp", 4, 4.0, 2),  # samples 1 and 3 pass 60 deg of tilt
    ("flapping2018", "ppc_nn", 3, 1.0, 0),
])
def test_the_compiled_batch_gives_the_python_loops_rows(set_name, controller, samples,
                                                        duration_s, lost):
    # GIVEN members of the robustness campaign, each with its own plant, disturbance,
    # reshaped bounds and reference
    c = next(c for c in load_campaigns(CAMPAIGNS / "robustness.toml") if c.name.endswith(
        set_name))
    scs = [_sample_columns(c, i)[1] for i in range(samples)]
    args = (scs, controller, duration_s, c.metrics.transient_s, c.metrics.settling_band, c.loss)
    # WHEN the batch flies compiled and in the Python loop
    fast, slow = simulate(*args), simulate(*args, compiled=False)
    # THEN every row is the same, and the lost members were lost in both
    assert sum(r["lost"] for r in fast) == lost
    for a, b in zip(fast, slow, strict=True):
        assert _same(a, b), (a, b)

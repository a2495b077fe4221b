"""The robustness campaign (``campaigns/robustness.toml``, issue 15) in a small configuration:
the same file and engine, fewer samples (``--samples``) and short horizons. Both models, every
registered controller; the report's numbers mean what they say (a lost aircraft is counted as
lost, each interval holds its estimate, the counts add up); in-process and 2 worker processes
give the same rows; reshaped caves and varied references reach the flight; a controller that
fails is a loss per sample, not a crash of the batch."""

import math
import tomllib
from dataclasses import replace

import numpy as np
import pytest

from autopilot.control import registry
from autopilot.control.registry import controller_names
from sitl_plant.campaign import cli, load_campaign, load_campaigns, open_results, run_campaign
from sitl_plant.campaign.report import write_reports
from sitl_plant.campaign.sampling import draw_sample, sample_scenario, to_toml
from sitl_plant.campaign.simulate import LOSS_STATUSES
from sitl_plant.campaign.spec import CampaignError
from sitl_plant.campaign.variants import narrowest_gaps
from sitl_plant.scenario import load_scenario

from .conftest import CAMPAIGNS
from .test_runs import _rows, _same_rows

SHORT = {"cave2023": 1.5, "flapping2018": 0.6}  # seconds flown per set in these tests


def _derived(tmp_path, durations=SHORT, sets=None, **set_tables):
    """robustness.toml with each set's duration shortened (and ``set_tables`` replacing whole
    tables of the named sets: {set: {table: value}})."""
    data = tomllib.loads((CAMPAIGNS / "robustness.toml").read_text())
    for st in data["set"]:
        st["duration_s"] = durations[st["name"]]
        st.update(set_tables.get(st["name"], {}))
    if sets:
        data["set"] = [st for st in data["set"] if st["name"] in sets]
    path = tmp_path / "robustness.toml"
    path.write_text(to_toml(data))
    return path


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    # GIVEN the robustness campaign with one sample per disturbance scale and set, run by the
    # command line in this process
    tmp = tmp_path_factory.mktemp("robust")
    path = _derived(tmp)
    assert cli.main(["run", str(path), "--samples", "6", "--out", str(tmp / "local"),
                     "--quiet"]) == 0
    return path, tmp


def test_the_file_holds_both_models_with_every_registered_controller():
    cs = load_campaigns(CAMPAIGNS / "robustness.toml")
    assert [c.set_name for c in cs] == ["cave2023", "flapping2018"]
    for c, model in zip(cs, ("six_dof", "flapping_attitude")):
        # controllers = "all": what the registry has for the model, now and when more join
        assert c.controllers == tuple(controller_names(model)) and len(c.controllers) >= 3
        assert c.disturbance_scale.args == (0.5, 1.0, 1.5, 2.0, 2.5, 3.0)
        assert all(d.args == (-0.2, 0.2) for d in c.params.values()) and len(c.params) >= 13
        assert c.loss.max_tilt_deg == 60.0 and c.loss.ground_contact
    assert cs[0].seed != cs[1].seed  # the sets draw independently
    with pytest.raises(CampaignError, match=r"\[\[set\]\].*load_campaigns"):
        load_campaign(CAMPAIGNS / "robustness.toml")


def test_the_report_gives_violation_and_loss_per_controller_and_scale(small):
    path, tmp = small
    s = write_reports(tmp / "local", plots=False)
    assert set(s["sets"]) == {"cave2023", "flapping2018"}
    for set_name, summary in s["sets"].items():
        c, table = open_results(tmp / "local" / set_name)
        rows = table.to_pylist()
        assert c.samples == 6 and len(rows) == 6 * len(c.controllers)
        assert set(summary["controllers"]) == set(c.controllers)
        for name, e in summary["controllers"].items():
            mine = [r for r in rows if r["controller"] == name and r["status"] != "ERROR"]
            # the counts are the rows': violated any bound, lost the aircraft
            assert e["violations"] == sum(bool(r["violated"]) for r in mine)
            assert e["losses"] == sum(r["status"] in LOSS_STATUSES for r in mine)
            assert sum(e["loss_reasons"].values()) == e["losses"]
            for p, ci in ((e["p_violation"], e["p_violation_ci95"]),
                          (e["p_loss"], e["p_loss_ci95"])):
                assert 0.0 <= ci[0] <= p <= ci[1] <= 1.0
            # one sample per scale: every scale has its cell, with the worst margins
            assert list(e["by_scale"]) == ["0.5", "1", "1.5", "2", "2.5", "3"]
            for label, b in e["by_scale"].items():
                assert b["n"] == 1 and b["ci95"][0] <= b["p_violation"] <= b["ci95"][1]
                assert b["loss_ci95"][0] <= b["p_loss"] <= b["loss_ci95"][1]
                r = next(r for r in mine if f"{r['scale']:g}" == label)
                for ch, worst in b["worst_margin"].items():
                    assert worst == r[f"min_margin_{ch}"] or math.isnan(worst)
    assert "P(loss)" in s["text"] and "== set flapping2018 ==" in s["text"]
    assert (tmp / "local" / "report.txt").is_file()
    assert (tmp / "local" / "cave2023" / "report.json").is_file()


def test_two_worker_processes_give_the_same_rows(small):
    path, tmp = small
    assert cli.main(["run", str(path), "--samples", "6", "--out", str(tmp / "workers"),
                     "--workers", "2", "--quiet"]) == 0
    for set_name in ("cave2023", "flapping2018"):
        a = _rows(open_results(tmp / "local" / set_name)[1])
        b = _rows(open_results(tmp / "workers" / set_name)[1])
        assert _same_rows(a, b)


def test_reshaped_caves_and_references_reach_the_flight(small):
    path, tmp = small
    c = load_campaigns(path)[0]
    nominal = load_scenario("ma2023_cave")
    gaps = []
    for i in range(6):
        s = draw_sample(c, i)
        sc, _ = sample_scenario(c, s, nominal)
        gap = narrowest_gaps(sc.trajectory, ["pos_d_m"], 80.0, 0.05)["pos_d_m"][0]
        gaps.append(gap)
        assert gap > 0.0  # flyable
        assert sc.trajectory.at(10.0).pos_ned_m[2] == pytest.approx(
            -10.0 * (1 + s.values["ref_pos_d_m_value"]))
    assert len(set(np.round(gaps, 6))) == 6  # every sample its own cave
    # the stored rows carry the draws, and flying differs with them
    table = open_results(tmp / "local" / "cave2023")[1].to_pylist()
    hover = [r for r in table if r["controller"] == "hover"]
    assert len({r["shape_pos_d_m_gap"] for r in hover}) == 6
    assert len({r["min_margin_pos_d_m"] for r in hover}) == 6


def test_the_cave_height_scales_about_its_midline(tmp_path):
    # GIVEN the cave 33 % lower (gap -0.33) and nothing else varied
    path = _derived(tmp_path, sets=["cave2023"], cave2023={
        "shape": {"pos_d_m": {"gap": {"dist": "fixed", "value": -0.33}}}, "reference": {}})
    c = load_campaigns(path)[0]
    nominal = load_scenario("ma2023_cave")
    sc, _ = sample_scenario(c, draw_sample(c, 0), nominal)
    # THEN every instant's floor-ceiling distance is 0.67 of the paper's, about Z = -10 m
    for t in (0.0, 25.0, 55.0, 70.0):
        b0, b = nominal.trajectory.bounds_at(t), sc.trajectory.bounds_at(t)
        i = b.names.index("pos_d_m")
        assert b.hi[i] - b.lo[i] == pytest.approx(0.67 * (b0.hi[i] - b0.lo[i]))
        # (the walls' constant parts, -16 and -4 m, have their midline at -10 m)
        assert 0.5 * (b.hi[i] + b.lo[i]) + 10.0 == pytest.approx(
            0.67 * (0.5 * (b0.hi[i] + b0.lo[i]) + 10.0))


def test_an_absurd_disturbance_loses_the_aircraft_and_is_counted(tmp_path):
    # GIVEN the 2018 set at 3000 times the paper's disturbance (and the nominal one, samples
    # alternating), 0.6 s: every controller of the model (40 times still flies)
    path = _derived(tmp_path, sets=["flapping2018"], flapping2018={
        "disturbance": {"scale": {"dist": "grid", "values": [3000.0, 1.0]}}})
    out = tmp_path / "out"
    assert cli.main(["run", str(path), "--samples", "4", "--out", str(out), "--quiet"]) == 0
    rows = open_results(out / "flapping2018")[1].to_pylist()
    # THEN every absurd sample stopped during the run with its loss and why; the batch went on
    for r in rows:
        if r["scale"] == 3000.0:
            assert r["lost"] and r["status"] in LOSS_STATUSES and r["message"], r
            assert r["stop_s"] < 0.6 and r["sim_s"] < 0.6
        else:
            assert r["status"] == "COMPLETED" and not r["lost"] and r["max_tilt_deg"] < 60
    s = write_reports(out, plots=False)["sets"]["flapping2018"]["controllers"]
    for e in s.values():
        absurd, nominal = e["by_scale"]["3000"], e["by_scale"]["1"]
        assert absurd["losses"] == absurd["n"] == 2 and absurd["p_loss"] == 1.0
        assert absurd["loss_ci95"][0] > 0.3 and nominal["losses"] == 0
        assert e["p_loss"] == 0.5


def test_the_ground_reached_in_flight_is_a_loss(tmp_path):
    # GIVEN the cave started 0.5 m above the ground and its height reference 0.2 m below it
    path = _derived(tmp_path, durations={"cave2023": 3.0, "flapping2018": 0.6},
                    sets=["cave2023"], cave2023={
                        "controllers": ["hover"], "shape": {}, "params": {},
                        "initial_state": {"pos_d_m": {"dist": "fixed", "value": 9.0}},
                        "reference": {"pos_d_m": {"value": {"dist": "fixed", "value": -1.02}}}})
    c = replace(load_campaigns(path)[0], samples=2, chunk_size=2)
    run_campaign(c, tmp_path / "out", progress=False)
    rows = open_results(tmp_path / "out")[1].to_pylist()
    for r in rows:
        assert r["status"] == "GROUND_CONTACT" and r["lost"], r
        assert "at the ground" in r["message"] and 0.0 < r["stop_s"] < 3.0


class _Broken:
    """A controller that fails: it raises once the flight is under way (a bug of the kind a
    new controller may have)."""

    input_names = ("t_mr_n", "t_tr_n", "cyc_a", "cyc_b")

    def reset(self, t_s, x):
        pass

    def update(self, t_s, x, ref):
        if t_s > 0.1:
            raise FloatingPointError("broken controller")
        raise AssertionError("never reached")


class _Unbuildable:
    def __init__(self):
        raise RuntimeError("cannot be built")


def test_a_failing_controller_is_a_loss_per_sample_not_a_crash(tmp_path, monkeypatch):
    # GIVEN two registered controllers that fail (at t = 0 and on construction) next to hover
    monkeypatch.setitem(registry._FACTORIES, ("broken", "six_dof"), _Broken)
    monkeypatch.setitem(registry._FACTORIES, ("unbuildable", "six_dof"), _Unbuildable)
    path = _derived(tmp_path, sets=["cave2023"])
    c = load_campaigns(path)[0]
    assert {"broken", "unbuildable", "hover"} <= set(c.controllers)  # "all" takes them in
    c = replace(c, samples=3, chunk_size=3, duration_s=0.5,
                controllers=("broken", "hover", "unbuildable"))
    s = run_campaign(c, tmp_path / "out", progress=False)
    assert s.rows_written == 9 and s.error_rows == 0
    rows = open_results(tmp_path / "out")[1].to_pylist()
    for r in rows:
        if r["controller"] == "hover":
            assert r["status"] == "COMPLETED"
        else:  # each sample its own CONTROLLER_ERROR, with the reason
            assert r["status"] == "CONTROLLER_ERROR" and r["lost"], r
    msgs = {r["controller"]: r["message"] for r in rows}
    assert "AssertionError" in msgs["broken"] and "cannot be built" in msgs["unbuildable"]
    e = write_reports(tmp_path / "out", plots=False)["controllers"]
    assert e["broken"]["p_loss"] == 1.0 and e["hover"]["p_loss"] == 0.0


@pytest.mark.parametrize("table,expect", [
    ({"shape": {"pos_d_m": {"heigth": {"dist": "fixed", "value": 0.1}}}},
     "no term of the scenario's pos_d_m has a parameter 'heigth'"),
    ({"shape": {"pos_x_m": {"gap": {"dist": "fixed", "value": 0.1}}}}, "shape.pos_x_m"),
    ({"reference": {"pos_d_m": {"gap": {"dist": "fixed", "value": 0.1}}}}, "reference.pos_d_m.gap"),
    ({"shape": {"pos_d_m": {"center_s": {"dist": "fixed", "value": 1, "change": "mul"}}}},
     "'mul' is not one of"),
    ({"loss": {"max_tilt_deg": 95.0}}, "less than 90 deg"),
    ({"controllers": "some"}, 'expected "all" or a non-empty list'),
])
def test_bad_robustness_tables_name_the_set_and_key(tmp_path, table, expect):
    path = _derived(tmp_path, cave2023=table)
    with pytest.raises(CampaignError) as err:
        load_campaigns(path)
    assert "set[0] (cave2023)" in str(err.value) and expect in str(err.value)


def test_a_closing_corridor_is_an_error_row_not_a_flight(tmp_path):
    # GIVEN the ceiling's bump twice as high: it reaches through the floor at t = 25 s
    path = _derived(tmp_path, durations={"cave2023": 80.0, "flapping2018": 0.6},
                    sets=["cave2023"], cave2023={
        "shape": {"pos_d_m": {"height": {"dist": "fixed", "value": 1.0}}}})
    c = replace(load_campaigns(path)[0], samples=1, chunk_size=1, controllers=("hover",))
    run_campaign(c, tmp_path / "out", progress=False)
    (row,) = open_results(tmp_path / "out")[1].to_pylist()
    assert row["status"] == "ERROR" and "pos_d_m closes" in row["message"]

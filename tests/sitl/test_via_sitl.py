"""The papers' claim figures through the MAVLink SITL agree with the in-process ones.

Each case flies one controller of one paper the way ``python -m sitl_plant.figures --via-sitl``
does (``sitl_plant/via_sitl.py``): ``heli-sitl --lockstep --wait-gcs`` (plant and autopilot,
two processes, real UDP on loopback) and ``heli-gcs fly-scenario --record`` (a third process:
the scenario from t = 0, the reference streamed, every control period recorded from MAVLink),
then computes the paper's table from the recording with the in-process table's own function
and compares every figure with the in-process run of the same horizon, within
``figures.CLAIM_TOLERANCES`` (margins 0.01 m / 0.002 rad, ratios 0.01, flapping peaks
0.005 rad, durations one control period, ...). Horizons are reduced so that each case takes a
few tens of seconds; the full sweep is ``python -m sitl_plant.figures --paper all --via-sitl``
(README, "Reproducing the papers' figures"). The 2018 scenario runs at its 1 kHz, recorded at
1 kHz. Instance 96 (or the next free one)."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from sitl_plant import figures
from sitl_plant.scenario import load_scenario
from sitl_plant.via_sitl import fly_recorded, load_recording, run_from_recording
from tests.e2e.launch import free_instance

CASES = [  # paper, run, horizon [s]: what each must show within its horizon
    ("2018", "proposed", 3.0),       # the z ratio peak (0.55 s), the flapping after a switch
    ("2018", "backstepping", 3.0),   # ... and the baseline's flapping violation (0.04 s at 2 s)
    ("2023", "proposed", 12.0),      # margins, SODO errors, inputs
    ("2023", "no_spa", 24.0),        # Z_d crosses the ceiling at 21.7 s: the violation
    ("2023", "no_sodo", 12.0),
    ("2023", "rbp", 12.0),
]


@pytest.mark.parametrize("paper, run, horizon_s", CASES)
def test_every_claim_figure_through_the_sitl_agrees_with_in_process(paper, run, horizon_s,
                                                                     tmp_path):
    spec = figures.PAPERS[paper]
    controller = spec.runs[run]
    info = fly_recorded(spec.scenario, controller, tmp_path / f"{run}.npz",
                        instance=free_instance(96), horizon_s=horizon_s,
                        messages=spec.recorded)
    sc = load_scenario(spec.scenario)
    period_us = sc.control_period_us
    arrays = load_recording(tmp_path / f"{run}.npz")
    # every control period from t = 0, at the scenario's rate (the 2018 one: 1 kHz)
    n = int(round(horizon_s * 1e6 / period_us))
    np.testing.assert_array_equal(arrays["t_us"], np.arange(n) * period_us)
    log = open(info["log"]).read()
    rate = f"{1e6 / period_us:g}"
    assert f"control {rate} Hz ({period_us} us)" in log
    assert re.search(rf"autopilot: \w+, controller {controller} at {rate} Hz", log), log
    via = spec.table({run: run_from_recording(arrays, sc, controller)})
    in_process = spec.table(figures.run_paper(paper, horizon_s, only=(run,)))
    cmp = figures.compare_tables(in_process, via, period_us * 1e-6)
    beyond = {k: c for k, c in cmp[run].items() if not c["within"]}
    assert not beyond, f"{paper} {run}: beyond tolerance: {beyond}"
    assert len(cmp[run]) == len(in_process[run])  # every figure compared
    # the claims the horizon was chosen for are there, in both
    if (paper, run) == ("2018", "backstepping"):
        assert cmp[run]["time_above_bound_a_s"]["via_sitl"] > 0.02
    if (paper, run) == ("2018", "proposed"):
        assert 0.8 < cmp[run]["max_ratio_z"]["via_sitl"] < 1.0
        assert cmp[run]["max_abs_a_rad"]["via_sitl"] < 0.3
    if (paper, run) == ("2023", "no_spa"):
        assert cmp[run]["violated_s_pos_d_m"]["via_sitl"] > 1.0
        assert cmp[run]["min_margin_pos_d_m"]["via_sitl"] < -1.0


def test_the_figures_command_via_sitl_writes_the_table_beside_the_in_process_one(tmp_path,
                                                                                 capsys):
    """``python -m sitl_plant.figures --paper 2018 --via-sitl`` (the README's command, on a
    0.3 s horizon): the in-process table, and beside it ``table_sitl.json`` / ``.txt`` with
    both values, the difference and its tolerance of every figure of every run; exit 0 when
    every figure is within its tolerance."""
    import json

    out = tmp_path / "figures"
    assert figures.main(["--paper", "2018", "--via-sitl", "--out", str(out), "--horizon-s",
                         "0.3", "--instance", str(free_instance(96))]) == 0
    folder = out / "2018"
    table = json.loads((folder / "table.json").read_text())
    cmp = json.loads((folder / "table_sitl.json").read_text())
    assert set(cmp) == set(table) == {"proposed", "backstepping"}
    for run, row in table.items():
        assert set(cmp[run]) == set(row)
        for key, value in row.items():
            c = cmp[run][key]
            assert c["within"], (run, key, c)
            if math.isnan(value):  # (z never settles within 0.3 s: NaN in both)
                assert math.isnan(c["in_process"]) and math.isnan(c["via_sitl"])
            else:
                assert c["in_process"] == value
                assert c["difference"] == pytest.approx(c["via_sitl"] - value, abs=1e-12)
    text = (folder / "table_sitl.txt").read_text()
    assert "proposed in-proc" in text and "backstepping in-proc" in text and "diff" in text
    assert (folder / "via_sitl" / "proposed.npz").is_file()
    assert "every figure within its tolerance" in capsys.readouterr().out


def test_the_vehicle_waits_for_a_reference_sample_it_lacks(tmp_path):
    """The streamed reference is part of the lockstep: streamed only one control period ahead
    (``--lead 0.001``), the vehicle lacks the next sample at almost every tick and waits for it
    (the autopilot counts the ticks that waited); the flight is still the in-process one."""
    import subprocess
    import sys

    from tests.e2e.launch import log_tail, sitl_process

    n = free_instance(96)
    record = tmp_path / "lead.npz"
    with sitl_process(n, tmp_path, "--lockstep", "--wait-gcs", "--scenario",
                      "cja2018_flapping") as proc:
        gcs = subprocess.run([sys.executable, "-m", "gcs_tools", "-I", str(n), "--timeout",
                              "90", "fly-scenario", "cja2018_flapping", "--duration", "0.5",
                              "--lead", "0.001", "--record", str(record)],
                             capture_output=True, text=True, timeout=300)
        assert gcs.returncode == 0, f"{gcs.stdout}\n{gcs.stderr}\n{log_tail(proc.log_path)}"
    log = proc.log_path.read_text()
    waited = int(re.search(r"ticks that waited for the reference stream (\d+)", log).group(1))
    assert waited > 100, log_tail(proc.log_path)  # of 500 ticks
    sc = load_scenario("cja2018_flapping")
    via = run_from_recording(load_recording(record), sc, "ppc_nn")
    ref = figures.run_paper("2018", 0.5, only=("proposed",))["proposed"]
    np.testing.assert_allclose(via.u_applied, ref.u_applied, rtol=0, atol=1e-5)
    np.testing.assert_allclose(via.ned["flap_rad"], ref.ned["flap_rad"], rtol=0, atol=1e-6)

"""Campaigns run for real: in this process (vectorized), in worker processes and on a Dask
LocalCluster with identical rows; killed and resumed without losing or repeating a row; a
sample rerun alone reproduces its row; failed samples are recorded; the 2023 comparison.
(Rows equal in Dask worker processes; the resumed run uses local worker processes.)

Horizons are short (0.4-2 s) except the comparison, which flies the cave's first 25 s: the
ceiling (Z_d crosses the bound at 21.7 s) is where the reference simulation has no-SPA leave
its bounds (test_ma2023.py) and the proposed scheme keep its full safety distance.
"""

import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from sitl_plant.campaign import cli, evaluate_samples, load_campaign, open_results, run_campaign
from sitl_plant.campaign.report import replay, write_report
from sitl_plant.campaign.simulate import metrics_of_run
from sitl_plant.campaign.results import ResultsError


def _rows(table):
    """Rows keyed by (sample, controller), without the wall time (not a result)."""
    return {(r["sample"], r["controller"]): {k: v for k, v in r.items() if k != "wall_s"}
            for r in table.to_pylist()}


def _same_rows(a: dict, b: dict) -> bool:
    assert a.keys() == b.keys()
    for key in a:
        for k, v in a[key].items():
            w = b[key][k]
            if not (v == w or (isinstance(v, float) and math.isnan(v) and math.isnan(w))):
                raise AssertionError(f"{key} {k}: {v!r} != {w!r}")
    return True


@pytest.fixture(scope="module")
def smoke_local(tmp_path_factory):
    from .conftest import derive

    tmp = tmp_path_factory.mktemp("smoke")
    c = load_campaign(derive(tmp, "smoke", duration_s=0.4))
    summary = run_campaign(c, tmp / "local", progress=False)
    return c, tmp, summary


def test_a_small_campaign_gives_identical_rows_locally_and_on_a_dask_cluster(
        smoke_local):
    from dask.distributed import Client, LocalCluster

    # GIVEN the 64-sample smoke campaign flown vectorized in this process
    c, tmp, summary = smoke_local
    assert summary.rows_written == 64 * 2 and summary.error_rows == 0
    _, local = open_results(tmp / "local")
    # WHEN it is flown again on a LocalCluster with 2 worker processes
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        s = run_campaign(c, tmp / "dask", scheduler=cluster.scheduler_address, progress=False)
    assert s.backend == "dask" and s.workers == 2
    # THEN every row is the same, bit for bit, one per sample and controller
    _, dask = open_results(tmp / "dask")
    rows = _rows(local)
    assert len(rows) == 128 and local.num_rows == 128
    assert _same_rows(rows, _rows(dask))
    # and the samples really differ (the draws reach the plant)
    assert len({r["rms_err_pos_d_m"] for (_, k), r in rows.items() if k == "safe_sodo"}) == 64


def test_a_sample_rerun_alone_reproduces_its_row(smoke_local, capsys):
    c, tmp, _ = smoke_local
    _, table = open_results(tmp / "local")
    stored = _rows(table)
    # WHEN sample 21 (in the middle of the second chunk) is flown alone
    alone, _ = evaluate_samples(c, [21])
    for row in alone:
        row.pop("wall_s")
        assert _same_rows({0: row}, {0: stored[(21, row["controller"])]})
    # and the command line says so
    assert cli.main(["rerun-sample", str(tmp / "local"), "21"]) == 0
    assert "identical to the stored row" in capsys.readouterr().out


def test_the_replay_with_every_signal_gives_the_campaign_metrics(smoke_local):
    # GIVEN a sample replayed by the project's run_closed_loop (what the report records)
    c, tmp, _ = smoke_local
    res, sc = replay(c, 9, "safe_sodo_nospa")
    row = metrics_of_run(res, sc, c.metrics.transient_s, c.metrics.settling_band)
    stored = _rows(open_results(tmp / "local")[1])[(9, "safe_sodo_nospa")]
    # THEN its metrics are the campaign's (the vectorized loop is the same closed loop)
    for k, v in row.items():
        assert v == stored[k] or (isinstance(v, float) and math.isnan(v)
                                  and math.isnan(stored[k])), k


def test_the_report_writes_a_table_plots_and_the_worst_samples(smoke_local):
    c, tmp, _ = smoke_local
    s = write_report(tmp / "local")
    for name in ("report.txt", "report.json", "margins.png", "violation_vs_scale.png",
                 "worst.png", "worst.rrd"):
        path = tmp / "local" / name
        assert path.is_file() and path.stat().st_size > 500, name
    assert (tmp / "local" / "margins.png").read_bytes()[:4] == b"\x89PNG"
    assert "P(violation)" in s["text"] and "95 % CI" in s["text"]
    assert set(s["controllers"]) == {"safe_sodo", "safe_sodo_nospa"}
    e = s["controllers"]["safe_sodo"]
    assert e["rows"] == 64 and e["p_violation_ci95"][0] == 0.0 and e["p_violation_ci95"][1] < 0.1


def test_another_campaign_in_the_same_directory_is_refused(smoke_local, derived):
    c, tmp, _ = smoke_local
    other = load_campaign(derived("smoke", duration_s=0.3))
    with pytest.raises(ResultsError, match="another campaign"):
        run_campaign(other, tmp / "local", progress=False)


def test_a_killed_campaign_resumes_with_exactly_one_row_per_sample(derived, tmp_path):
    # GIVEN a campaign of 8 chunks run by the command line, killed once 3 chunks are written
    path = derived("smoke", samples=32, chunk_size=4, duration_s=0.6)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "sitl_plant.campaign.cli", "run", str(path), "--out", str(out),
           "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    chunks = out / "chunks"
    deadline = time.monotonic() + 120
    while len(list(chunks.glob("*.parquet"))) < 3 and proc.poll() is None \
            and time.monotonic() < deadline:
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    first = {p.name: p.stat().st_mtime_ns for p in chunks.glob("*.parquet")}
    assert 3 <= len(first) < 8, first
    # WHEN it is run again, by two local worker processes
    again = subprocess.run(cmd + ["--workers", "2"], capture_output=True, text=True)
    assert again.returncode == 0, again.stderr
    assert f"({len(first)} already done)" in again.stdout
    # THEN it completes, the finished chunks untouched, one row per sample and controller
    for name, mtime in first.items():
        assert (chunks / name).stat().st_mtime_ns == mtime
    c, table = open_results(out)
    keys = list(zip(table["sample"].to_pylist(), table["controller"].to_pylist()))
    assert sorted(keys) == sorted((s, k) for s in range(32) for k in c.controllers)
    assert not list(chunks.glob("*.tmp"))


def test_a_failed_sample_is_recorded_with_its_error(derived, tmp_path):
    # GIVEN mass errors of 0 and -150 % alternating (a negative mass: no actuator range)
    path = derived("smoke", samples=6, chunk_size=6, duration_s=0.2)
    text = path.read_text().replace('dist = "uniform"\nlo = -0.1\nhi = 0.1',
                                    'dist = "grid"\nvalues = [0.0, -1.5]', 1)
    path.write_text(text)
    c = load_campaign(path)
    s = run_campaign(c, tmp_path / "out", progress=False)
    _, table = open_results(tmp_path / "out")
    rows = table.to_pylist()
    # THEN every sample has its rows; the odd ones say why they failed
    assert len(rows) == 12 and s.error_rows == 6
    for r in rows:
        if r["sample"] % 2:
            assert r["status"] == "ERROR" and "actuator limits" in r["message"], r["message"]
            assert r["param_mass_kg"] == -1.5
        else:
            assert r["status"] == "COMPLETED" and np.isfinite(r["min_margin_pos_d_m"])


def test_the_2023_comparison_proposed_holds_the_bounds_where_no_spa_does_not(derived, tmp_path):
    # GIVEN the paper's comparison over disturbance scales 0.5-2 (2 samples per scale, with
    # 5 % mass/inertia errors and initial spreads), through the cave's ceiling
    c = load_campaign(derived("ma2023_comparison", samples=8, chunk_size=8, duration_s=25.0))
    run_campaign(c, tmp_path / "out", progress=False)
    s = write_report(tmp_path / "out", plots=False)["controllers"]
    prop, nospa, rbp = s["safe_sodo"], s["safe_sodo_nospa"], s["safe_sodo_rbp"]
    # THEN the proposed scheme never violates, at every scale, and keeps about the spec's
    # 1.14 m of Z margin under the ceiling (its safety distance (Z_u - Z_l) / 4)
    assert prop["violations"] == 0 and all(b["violations"] == 0
                                           for b in prop["by_scale"].values())
    assert prop["min_margin"]["pos_d_m"]["min"] == pytest.approx(1.14, rel=0.15)
    # without SPA every sample leaves its bounds (spec: Z 1.50 m past the ceiling)
    assert nospa["violations"] == 8 and nospa["p_violation_ci95"][0] > 0.6
    assert nospa["min_margin"]["pos_d_m"]["max"] == pytest.approx(-1.50, abs=0.15)
    # and RBP stays inside, but close to the bound (spec 0.067 m)
    assert rbp["violations"] == 0 and rbp["min_margin"]["pos_d_m"]["min"] < 0.2


def test_wilson_intervals_are_newcombes_published_values():
    # R. G. Newcombe, "Two-sided confidence intervals for the single proportion", Statistics in
    # Medicine 17, 1998: its worked examples, method 3 (Wilson score), to 4 decimals
    from sitl_plant.campaign.report import wilson

    for (k, n), expected in {(81, 263): (0.2553, 0.3662), (15, 148): (0.0624, 0.1605),
                             (0, 20): (0.0, 0.1611), (1, 29): (0.0061, 0.1718)}.items():
        assert [round(v, 4) for v in wilson(k, n)] == list(expected)
    assert wilson(0, 0) == (0.0, 1.0) and wilson(0, 7)[0] == 0.0 and wilson(7, 7)[1] == 1.0

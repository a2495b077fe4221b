"""The README's benchmark command, as a user runs it (a short form: the full run takes minutes
and is a measurement, not a test): it exits 0 and writes a JSON file and a Markdown report in
which every target names its figure, its goal and a verdict, and every figure of the runs
stands beside a floor measured in the same run. Nothing here checks a speed."""

import json
import subprocess
import sys


def test_python_m_benchmarks_writes_the_report_with_floors_and_targets(tmp_path):
    # start-up (instance 37: the benchmark's own, below the tests' 40-99) and the in-process loop
    out = subprocess.run([sys.executable, "-m", "benchmarks", "--quick", "--only", "startup",
                          "closed_loop", "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    report = json.loads((tmp_path / "benchmarks.json").read_text())
    assert set(report["runs"]) == {"startup", "closed_loop"}
    assert report["targets"], "no target was checked"
    for t in report["targets"]:
        assert t["verdict"] in ("met", "MISSED"), t
        assert t["measured"] and t["goal"], t
    md = (tmp_path / "benchmarks.md").read_text()
    assert "## targets" in md and "## startup" in md and "## closed_loop" in md
    assert md.count("floor") >= len(report["targets"])

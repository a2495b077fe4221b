"""The scripts in ``examples/`` run to completion against a real SITL (lockstep) and print
what they promise."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

from gcs_tools import missions

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def run_example(name: str, sitl, *args: str) -> str:
    r = subprocess.run([sys.executable, str(EXAMPLES / name), "-I", str(sitl.instance), *args],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, f"{name}: exit {r.returncode}\n{r.stdout}\n{r.stderr}\n{sitl.tail()}"
    return r.stdout


def test_mission_square(sitl, tmp_path):
    saved = tmp_path / "square.waypoints"
    out = run_example("mission_square.py", sitl, "--side", "20", "--save", str(saved))
    assert [int(s) for s in re.findall(r"waypoint (\d) reached", out)] == [0, 1, 2, 3]
    assert "landed and disarmed" in out
    assert len(missions.load_plan(saved).mission) == 4


def test_offboard_figure_eight(sitl):
    out = run_example("offboard_figure_eight.py", sitl, "--size", "10", "--period", "30")
    rms = float(re.search(r"rms (\S+) m", out).group(1))
    assert rms < 2.0, out  # the second half of the lap, once caught up
    assert "landed and disarmed" in out


def test_param_sweep_with_plain_pymavlink(sitl):
    out = run_example("param_sweep.py", sitl, "--speeds", "3", "6")
    rows = re.findall(r"^\s+(\d+\.\d)\s+\|\s+(\S+)\s+\|\s+(\S+)$", out, re.M)
    assert [float(r[0]) for r in rows] == [3.0, 6.0]
    leg_slow, leg_fast = float(rows[0][1]), float(rows[1][1])
    assert leg_fast < leg_slow  # a higher cruise speed flies the leg sooner
    assert float(rows[0][2]) < 3.5 and float(rows[1][2]) > 4.0  # and the speeds follow it
    assert "returned, landed and disarmed" in out

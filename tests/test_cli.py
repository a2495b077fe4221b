"""The main job and the README's commands, as a user runs them."""

import re
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def test_the_closed_loop_command_runs_a_scenario_and_writes_its_file(tmp_path):
    out = subprocess.run([sys.executable, "-m", "sitl_plant.closed_loop", "--scenario",
                          "hover_gusts", "--duration-s", "1", "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "exit: completed" in out.stdout
    with np.load(tmp_path / "hover_gusts_hover.npz") as f:
        assert f["x"].shape == (250, 14)


def test_a_bad_scenario_is_a_clear_error_with_exit_code_2(tmp_path):
    out = subprocess.run([sys.executable, "-m", "sitl_plant.closed_loop", "--scenario", "nope"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert "no such scenario file" in out.stderr


def test_the_readme_main_job_is_the_sitl_launcher():
    readme = (ROOT / "README.md").read_text()
    assert "python -m pip install -e . && heli-sitl\n" in readme


def test_python_m_sitl_plant_is_the_plant_process():
    out = subprocess.run([sys.executable, "-m", "sitl_plant", "--help"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0
    assert "plant process" in out.stdout and "--speedup" in out.stdout


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```(?:sh|bash)\n(.*?)```", readme, re.S)
    commands = [line.strip() for b in blocks for line in b.splitlines() if line.strip()]
    test_cmds = [c for c in commands if "pytest" in c]
    assert len(test_cmds) == 1, test_cmds
    assert test_cmds[0] in (ROOT / ".ci" / "run").read_text()

"""The ground tools load nothing of ours but the autopilot's published interface
(``autopilot.mavlink``), as design.md asks: imported in a fresh interpreter, every gcs_tools
module leaves no other ``autopilot`` or ``sitl_plant`` module in ``sys.modules``."""

import json
import pkgutil
import subprocess
import sys

import gcs_tools


def test_gcs_tools_loads_only_autopilot_mavlink_of_ours():
    modules = sorted(f"gcs_tools.{m.name}" for m in pkgutil.iter_modules(gcs_tools.__path__)
                     if m.name != "__main__")  # __main__ runs the command line
    assert "gcs_tools.missions" in modules and "gcs_tools.cli" in modules
    code = ("import importlib, json, sys\n"
            f"for name in {modules!r}:\n"
            "    importlib.import_module(name)\n"
            "print(json.dumps(sorted(sys.modules)))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    loaded = json.loads(out.stdout.strip().splitlines()[-1])
    ours = [m for m in loaded if m.split(".")[0] in ("autopilot", "sitl_plant")]
    outside = [m for m in ours if m not in ("autopilot", "autopilot.mavlink")
               and not m.startswith("autopilot.mavlink.")]
    assert "autopilot.mavlink.mission_plan" in ours  # the plan rules gcs_tools checks with
    assert outside == [], f"gcs_tools loads {outside} (only autopilot.mavlink is published)"

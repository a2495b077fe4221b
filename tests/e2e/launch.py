"""Start the real SITL (``python -m sitl_plant.launcher``, two processes) for third-party clients
that bind the ground-station port themselves (MAVSDK, MAVProxy), so no pymavlink connection is
opened on it here. The process is always stopped (SIGINT, then kill) when the block ends."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path

from autopilot.mavlink.ports import Ports
from sitl_plant.launcher import stop_process  # noqa: F401 - the tests' stop, re-exported

# instances other test files use by fixed number (40-41 armed on the ground, 42 LAND, 43-45
# heli-sitl --count, 46 the dialect in other tools, 47 the web viewer, 60-65 ground tools, 71-74
# pymavlink, 75-77 and 87-89 real time under load, 80-86 lockstep and edges, 90-91 two
# instances, 92-93 stray datagrams, 94 fly-scenario cja2018_flapping, 95 the plant at a
# scenario's rate, 96-98 the papers through the SITL and fly-scenario from t = 0, 50-51 ppc_nn
# on the 6-DOF model, 52 a gain set in flight, 55 a .plan with a fence return point, 57 the
# boot heartbeat and the start-up benchmark, 58 the parameter rules and restart); 0-39 belong
# to other engineers' tests (39: the real-time benchmark)
_TAKEN = (set(range(40, 53)) | {55, 57, 58} | set(range(60, 70)) | set(range(71, 78))
          | set(range(80, 99)))


def free_instance(preferred: int, count: int = 1) -> int:
    """``preferred`` if all its UDP ports (and those of the ``count - 1`` instances after it)
    can be bound right now, else the first such instance in 40-99 outside the fixed ones (so a
    concurrent run of the same test on this machine does not meet our vehicle)."""
    others = [n for n in range(40, 100 - count + 1)
              if not any(k in _TAKEN for k in range(n, n + count)) and n != preferred]
    for n in [preferred] + others:
        if all(Ports(k).free() for k in range(n, n + count)):
            return n
    raise AssertionError(f"no {count} consecutive instance(s) in 40-99 with all UDP ports free")


@contextmanager
def sitl_process(instance: int, tmp_path: Path, *extra: str):
    """Run ``heli-sitl -I instance ...``; yield the Popen (its output goes to a log file in
    ``tmp_path``, named in every failure message through ``log_path``)."""
    env = dict(os.environ, HELI_SITL_STATE=str(tmp_path / "state"), MAVLINK20="1")
    log_path = tmp_path / f"sitl-{instance}.log"
    log = open(log_path, "w")
    proc = subprocess.Popen([sys.executable, "-m", "sitl_plant.launcher", "-I", str(instance),
                             *extra], stdout=log, stderr=subprocess.STDOUT, env=env)
    proc.log_path = log_path
    try:
        yield proc
    finally:
        stop_process(proc, signal.SIGINT, grace_s=20.0)
        log.close()


def log_tail(path: Path, n: int = 40) -> str:
    """The end of a SITL log, for failure messages (CI shows what the processes said)."""
    try:
        return "--- SITL log tail ---\n" + "".join(
            Path(path).read_text(errors="replace").splitlines(True)[-n:])
    except OSError as exc:
        return f"(no SITL log: {exc})"

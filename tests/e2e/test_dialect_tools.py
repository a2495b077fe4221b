"""The project dialect in other tools: after the documented command (``heli-gcs dialect
--install``), a plain pymavlink script (``mavutil.mavlink_connection(..., dialect="heli_sitl")``)
and MAVProxy (``--dialect heli_sitl``, headless) decode HELI_SAFETY_STATE, and every other
HELI_* message, from a running SITL.

The command installs into the pymavlink that its Python imports. So that the test changes
nothing in the environment it runs in, every process here imports an overlay of the installed
pymavlink (``PYTHONPATH``: a tree of symbolic links to it, with a real ``dialects/v20``
directory): the command writes into the overlay, the script and MAVProxy read from it.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pymavlink

from autopilot.mavlink import codec
from autopilot.mavlink.ports import Ports

from .launch import free_instance, log_tail, sitl_process
from .sitl import SimWaits, mavutil
from .test_mavproxy import MavProxy


def pymavlink_overlay(root: Path) -> Path:
    """A directory to put first on PYTHONPATH whose ``pymavlink`` is the installed one, but
    for ``dialects/v20``, a directory of its own (links to each installed file)."""
    real = Path(pymavlink.__file__).resolve().parent
    top = root / "pymavlink"
    for base, sub in ((real, top), (real / "dialects", top / "dialects"),
                      (real / "dialects" / "v20", top / "dialects" / "v20")):
        sub.mkdir(parents=True)
        for entry in base.iterdir():
            if sub / entry.name not in (top / "dialects", top / "dialects" / "v20"):
                (sub / entry.name).symlink_to(entry)
    return root


SCRIPT = textwrap.dedent('''
    import sys
    from pymavlink import mavutil
    conn = mavutil.mavlink_connection(sys.argv[1], dialect="heli_sitl", source_system=247)
    wanted, seen, deadline = set(sys.argv[2].split(",")), {}, __import__("time").time() + 60
    while set(seen) < wanted and __import__("time").time() < deadline:
        conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID,
                                0, 0, 0)
        m = conn.recv_match(blocking=True, timeout=0.5)
        if m is not None and m.get_type() in wanted:
            seen[m.get_type()] = m
    for name, m in sorted(seen.items()):
        print(name, m.get_msgId(), m.to_dict())
    print("IDS", sorted((i, c.msgname) for i, c in mavutil.mavlink.mavlink_map.items()
                        if 52700 <= i <= 52709))
    print("UNKNOWN" if any(k.startswith("UNKNOWN") for k in seen) else "done")
''')


def test_pymavlink_and_mavproxy_decode_the_heli_messages_after_the_documented_command(tmp_path):
    overlay = pymavlink_overlay(tmp_path / "overlay")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(overlay)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]),
        MAVLINK20="1")
    v20 = overlay / "pymavlink" / "dialects" / "v20"
    # GIVEN no heli_sitl dialect in (the overlay of) pymavlink: a plain script cannot load it
    assert codec.pymavlink_dialect_status(v20) == "absent"
    # WHEN the documented command runs
    out = subprocess.run([sys.executable, "-m", "gcs_tools", "dialect", "--install"], env=env,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    assert f"installed {v20 / 'heli_sitl.py'}" in out.stdout and "current" in out.stdout
    assert codec.pymavlink_dialect_status(v20) == "current"
    assert codec.pymavlink_dialect_status() == "absent"  # the environment itself: untouched
    check = subprocess.run([sys.executable, "-m", "gcs_tools", "dialect", "--check"], env=env,
                           capture_output=True, text=True, timeout=300)
    assert check.returncode == 0, check.stdout + check.stderr
    status = subprocess.run([sys.executable, "-m", "gcs_tools", "dialect"], env=env,
                            capture_output=True, text=True, timeout=300)
    assert status.returncode == 0 and "dialect heli_sitl: current" in status.stdout, status

    instance = free_instance(46)
    ports = Ports(instance)
    with sitl_process(instance, tmp_path, "--lockstep", "--identity", "ardupilot") as sitl:
        # armed on the ground, the safe tracker runs and its internals stream
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{ports.api_remote}",
                                          source_system=245, source_component=190)
        mp = None
        try:
            assert conn.wait_heartbeat(timeout=90) is not None, log_tail(sitl.log_path)
            w = SimWaits(conn)
            w.until(lambda m: m.onboard_control_sensors_health
                    & mavutil.mavlink.MAV_SYS_STATUS_PREARM_CHECK, "pre-arm checks passed",
                    sim_timeout_s=30, types="SYS_STATUS")
            ack = w.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            assert ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
            conn.close()
            # THEN a plain pymavlink script (on the GCS link, sending first) decodes them
            wanted = ["HELI_SAFETY_STATE", "HELI_ROTOR_STATE", "HELI_DIST_ESTIMATE"]
            script = subprocess.run(
                [sys.executable, "-c", SCRIPT, f"udpout:127.0.0.1:{ports.gcs_local}",
                 ",".join(wanted)], env=env, capture_output=True, text=True, timeout=120)
            assert script.returncode == 0, script.stderr
            lines = script.stdout.splitlines()
            assert lines[-1] == "done", script.stdout
            for name in wanted:
                line = next((ln for ln in lines if ln.startswith(name + " ")), None)
                assert line is not None, (name, script.stdout)
            # every message of dialect.xml (HELI_*, 52700-52709) is known to the script
            ids = next(ln for ln in lines if ln.startswith("IDS "))
            assert ids == f"IDS {sorted(codec.message_names().items())}", ids
            safety = next(ln for ln in lines if ln.startswith("HELI_SAFETY_STATE "))
            assert "52702" in safety and "'spa_case'" in safety, safety
            # AND MAVProxy with --dialect heli_sitl, headless, on the API link
            mp = MavProxy(f"udpin:127.0.0.1:{ports.api_remote}", tmp_path, sitl,
                          extra_args=("--dialect", codec.PYMAVLINK_NAME), env=env)
            mp.expect(rf"Detected vehicle {ports.sysid}:1", timeout_s=90)
            deadline = time.monotonic() + 30
            while True:
                mp.send("status HELI_SAFETY_STATE")
                try:
                    line = mp.expect(r"HELI_SAFETY_STATE \{", timeout_s=2.0)
                    break
                except AssertionError:
                    assert time.monotonic() < deadline, "\n".join(mp.lines[-40:])
            assert "spa_case" in line.string and "margin" in line.string, line.string
            mp.send("status UNKNOWN*")
            mp.send("status HEARTBEAT")
            mp.expect(r"HEARTBEAT \{")
            unknown = [ln for ln in mp.lines if "UNKNOWN_527" in ln]
            assert unknown == [], unknown
        finally:
            if mp is not None:
                mp.close()
            conn.close()

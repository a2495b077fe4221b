"""The ``heli-sitl`` launchers a benchmark starts: the resident memory of a process and of the
plant and autopilot a launcher started, from the kernel's own accounting
(``/proc/<pid>/status``: VmRSS now, VmHWM its high-water mark), in MB (2**20 bytes). (A
launcher is stopped with ``sitl_plant.launcher.stop_process``.)"""

from __future__ import annotations

import os


def memory_mb(pid: int) -> dict[str, float]:
    """``{"rss": VmRSS, "hwm": VmHWM}`` of ``pid`` [MB]; OSError if it is gone."""
    out = {}
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            key = {"VmRSS:": "rss", "VmHWM:": "hwm"}.get(line.split(maxsplit=1)[0])
            if key:
                out[key] = int(line.split()[1]) / 1024.0
    return out


def sitl_children(launcher_pid: int) -> dict[str, int]:
    """The plant and autopilot processes a launcher started: name -> pid (one instance: a
    later child of the same name replaces an earlier one)."""
    out = {}
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            with open(f"/proc/{pid}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            if ppid != launcher_pid:
                continue
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                cmd = f.read().split(b"\0")
        except (OSError, ValueError, IndexError):
            continue  # gone meanwhile, or not ours
        name = "plant" if b"sitl_plant" in cmd else "autopilot" if b"autopilot" in cmd else None
        if name:
            out[name] = int(pid)
    return out


def sitl_children_mb(launcher_pid: int) -> dict[str, dict[str, float]]:
    """``memory_mb`` of the launcher's plant and autopilot (``sitl_children``)."""
    out = {}
    for name, pid in sitl_children(launcher_pid).items():
        try:
            out[name] = memory_mb(pid)
        except OSError:
            continue  # gone meanwhile
    return out

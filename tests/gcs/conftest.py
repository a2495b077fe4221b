"""Fixtures of the ground-tools tests that need a vehicle: a real SITL (two processes, real UDP
on loopback) per module, and ``heli-gcs`` run as a real subprocess against it."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.e2e.launch import free_instance, log_tail, sitl_process


@dataclass
class Sitl:
    instance: int
    log_path: Path

    @property
    def sysid(self) -> int:
        return self.instance + 1

    def gcs(self, *args: str, timeout_s: float = 180.0) -> subprocess.CompletedProcess:
        """``heli-gcs -I <instance> ARGS`` (as ``python -m gcs_tools``), output captured."""
        return run_gcs("-I", str(self.instance), *args, timeout_s=timeout_s)

    def tail(self) -> str:
        return log_tail(self.log_path)


def run_gcs(*args: str, timeout_s: float = 180.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gcs_tools", *args], capture_output=True,
                          text=True, timeout=timeout_s)


def start_sitl(preferred: int, tmp_path_factory, *extra: str):
    """A context manager: the SITL on a free instance near ``preferred``, yielding a Sitl."""
    from contextlib import contextmanager

    @contextmanager
    def running():
        n = free_instance(preferred)
        tmp = tmp_path_factory.mktemp(f"sitl{n}")
        with sitl_process(n, tmp, *extra) as proc:
            sitl = Sitl(n, proc.log_path)
            # the first command waits for the heartbeat: the SITL is up when it answers
            first = sitl.gcs("--timeout", "60", "status", "--json")
            assert first.returncode == 0, f"{first.stderr}\n{sitl.tail()}"
            yield sitl
    return running()


@pytest.fixture(scope="module")
def sitl(tmp_path_factory):
    """The default SITL (6-DOF, ground start, safe SODO) in lockstep, for the whole module."""
    with start_sitl(60, tmp_path_factory, "--lockstep") as s:
        yield s

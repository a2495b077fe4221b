"""The parameter table's flags and rules through the running SITL (``heli-sitl --lockstep --model
flapping_attitude``; real processes, real UDP on loopback, pymavlink on the API link):

* CTL_CONTROLLER 5 is in the table's range (0..5, the six_dof list) but names no controller of
  flapping_attitude: PARAM_SET is refused with PARAM_ERROR VALUE_OUT_OF_RANGE, a STATUSTEXT
  naming the model's list, and the unchanged value, as an out-of-range value is;
* CTL_CONTROLLER 2 (hover) is accepted with "CTL_CONTROLLER: reboot required to apply" before
  its PARAM_VALUE, and the running controller stays ppc_nn;
* after a restart on the same parameter file the vehicle flies hover; ``heli-gcs params set``
  of it prints the vehicle's warning for the user.
"""

from __future__ import annotations

import subprocess
import sys
import time

from pymavlink.dialects.v20 import common as c

from .launch import free_instance, log_tail
from .sitl import sitl

START_TIMEOUT_S = 180.0  # a first start compiles the controllers (busy machine)


def _answers(conn, name: str, value: float, timeout_s: float = 15.0) -> list:
    """PARAM_SET ``name`` = ``value``; every PARAM_VALUE/PARAM_ERROR naming it and every
    STATUSTEXT until its PARAM_VALUE (the echo of a refusal or the new value)."""
    conn.mav.param_set_send(conn.target_system, 1, name.encode(), value,
                            c.MAV_PARAM_TYPE_REAL32)
    out, deadline = [], time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = conn.recv_match(type=["PARAM_VALUE", "PARAM_ERROR", "STATUSTEXT"], blocking=True,
                            timeout=1.0)
        if m is None or (m.get_type() != "STATUSTEXT" and m.param_id != name):
            continue
        out.append(m)
        if m.get_type() == "PARAM_VALUE":
            return out
    raise AssertionError(f"no PARAM_VALUE for {name} within {timeout_s} s; got {out}")


def _read(conn, name: str) -> float:
    conn.mav.param_request_read_send(conn.target_system, 1, name.encode(), -1)
    deadline = time.monotonic() + 15.0
    while time.monotonic() < deadline:
        m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
        if m is not None and m.param_id == name:
            return m.param_value
    raise AssertionError(f"no PARAM_VALUE {name}")


def _log_says(path, text: str, timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if text in path.read_text(errors="replace"):
            return True
        time.sleep(0.2)
    return False


def test_controller_parameter_is_refused_outside_the_models_list_and_applies_at_restart(
        tmp_path):
    n = free_instance(58)
    args = ("--lockstep", "--model", "flapping_attitude")
    with sitl(n, tmp_path, *args, startup_timeout_s=START_TIMEOUT_S) as conn:
        log = conn.sitl_log
        assert _log_says(log, "controller ppc_nn"), log_tail(log)
        # GIVEN the small model (ppc_nn, backstepping, hover), WHEN a GCS sets controller 5
        got = _answers(conn, "CTL_CONTROLLER", 5.0)
        # THEN PARAM_ERROR VALUE_OUT_OF_RANGE to us, the reason, and the unchanged value 0
        errors = [m for m in got if m.get_type() == "PARAM_ERROR"]
        assert len(errors) == 1 and errors[0].error == c.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE
        assert errors[0].param_index == -1
        assert (errors[0].target_system, errors[0].target_component) == (245, 190)
        text = "".join(m.text for m in got if m.get_type() == "STATUSTEXT")
        assert "CTL_CONTROLLER 5" in text and "flapping_attitude" in text, text
        assert got[-1].param_value == 0.0
        assert _read(conn, "CTL_CONTROLLER") == 0.0

        # WHEN it selects hover (index 2), THEN the vehicle warns that it applies at restart
        got = _answers(conn, "CTL_CONTROLLER", 2.0)
        notes = [m for m in got if m.get_type() == "STATUSTEXT"]
        assert [m.text for m in notes] == ["CTL_CONTROLLER: reboot required to apply"], got
        assert notes[0].severity == c.MAV_SEVERITY_WARNING
        assert got[-1].param_value == 2.0 and _read(conn, "CTL_CONTROLLER") == 2.0
        # an ordinary parameter brings no such text
        got = _answers(conn, "MPC_XY_CRUISE", 6.0)
        assert not [m for m in got if "reboot" in getattr(m, "text", "")], got
    # WHEN the SITL starts again on the same parameter file (the same state folder)
    log.rename(tmp_path / "first-run.log")
    with sitl(n, tmp_path, *args, startup_timeout_s=START_TIMEOUT_S) as conn:
        # THEN it flies the controller that was set, and the value reads back
        assert _log_says(conn.sitl_log, "controller hover"), log_tail(conn.sitl_log)
        assert _read(conn, "CTL_CONTROLLER") == 2.0
        assert _read(conn, "MPC_XY_CRUISE") == 6.0
        # and the ground tool shows a user the warning of the next change
        out = subprocess.run([sys.executable, "-m", "gcs_tools", "-I", str(n), "params", "set",
                              "CTL_CONTROLLER", "0"], capture_output=True, text=True,
                             timeout=120)
        assert out.returncode == 0, out.stderr
        assert out.stdout.splitlines()[-2:] == [
            "CTL_CONTROLLER = 0", "vehicle: CTL_CONTROLLER: reboot required to apply"], out

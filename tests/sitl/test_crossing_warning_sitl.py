"""Through the lockstep SITL, ``safe_sodo_sat``'s warning of a bound it cannot hold reaches a
ground client as a STATUSTEXT (severity WARNING) before the crossing, and HELI_SAFETY_STATE
marks the predicted crossing (extension field ``predicted_crossing``).

The scenario is the cave with its disturbances x5, written as a campaign sample writes it
(``sitl_plant.campaign.sampling``: the one place the disturbance scale lives; ``to_toml`` is what
the campaign's SITL mode gives the plant process). At x2.5 this controller holds every bound
(tests/closed_loop/test_safe_sodo_sat.py), so there is nothing to warn of there; at x5 the
in-process run predicts the Y crossing at 12.9 s and crosses at 16.3 s. Instance 52 (or the
next free one); ``heli-sitl --lockstep`` and ``heli-gcs fly-scenario`` (18 s of the scenario),
real processes on loopback UDP.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np

from autopilot.mavlink.codec import dialect as d
from sitl_plant.campaign.sampling import to_toml
from tests.closed_loop.test_safe_sodo_sat import scaled_cave
from tests.e2e.launch import free_instance, log_tail, sitl_process

SCALE, HORIZON_S = 5.0, 18.0


def test_the_warning_reaches_the_ground_before_the_y_crossing(tmp_path):
    from gcs_tools.client import Vehicle
    from gcs_tools.link import instance_url

    _, data = scaled_cave(SCALE)
    scenario = tmp_path / "cave_x5.toml"
    scenario.write_text(to_toml(data))
    n = free_instance(52)
    flight = subprocess.Popen(
        [sys.executable, "-m", "gcs_tools", "-I", str(n), "--timeout", "90", "fly-scenario",
         str(scenario), "--duration", repr(HORIZON_S)], stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True)
    try:
        with sitl_process(n, tmp_path, "--lockstep", "--wait-gcs", "--scenario", str(scenario),
                          "--controller", "safe_sodo_sat") as proc, \
                Vehicle.connect(instance_url(n, "gcs", "udpout"), timeout_s=90) as watcher, \
                watcher.subscribe(["HELI_SAFETY_STATE", "STATUSTEXT"]) as sub:
            out, err = flight.communicate(timeout=400)
            assert flight.returncode == 0, f"{out}\n{err}\n{log_tail(proc.log_path)}"
            msgs = sub.drain()
    finally:
        if flight.poll() is None:
            flight.kill()
    safety = [m for m in msgs if m.get_type() == "HELI_SAFETY_STATE"]
    assert len(safety) > 50, len(safety)
    t_s = np.array([m.time_usec for m in safety]) * 1e-6
    margin_y = np.array([m.margin[1] for m in safety])
    crossing_y = np.array([m.predicted_crossing[1] for m in safety])
    crossed = np.nonzero(margin_y < 0.0)[0]
    assert len(crossed), "the scenario was meant to cross Y"  # in-process: at 16.3 s
    t_cross = t_s[crossed[0]]
    # WHEN the warning arrived: the newest HELI_SAFETY_STATE received before it
    last_t, warned_at = None, None
    for m in msgs:
        if m.get_type() == "HELI_SAFETY_STATE":
            last_t = m.time_usec * 1e-6
        elif ("bound crossing predicted: pos_e_m" in m.text and warned_at is None
              and m.severity == d.MAV_SEVERITY_WARNING):
            warned_at = last_t
    # THEN one WARNING came, a second or more before the crossing, and the safety state marked
    # the prediction before the crossing too
    assert warned_at is not None, [m.text for m in msgs if m.get_type() == "STATUSTEXT"]
    assert warned_at <= t_cross - 1.0, (warned_at, t_cross)
    texts = [m.text for m in msgs if m.get_type() == "STATUSTEXT"
             and "bound crossing predicted: pos_e_m" in m.text]
    assert len(texts) <= 3, texts  # once per episode, not at the control rate
    marked = np.isfinite(crossing_y) & (t_s < t_cross)
    assert marked.any() and np.all(crossing_y[np.isfinite(crossing_y)] >= 0.0)

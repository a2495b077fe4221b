"""The plant process takes its control rate and its initial state from the scenario file
(``python -m sitl_plant --scenario X``), as the in-process loop does: the 2018 paper's scenario
exchanges states at its 1000 Hz, not at a default of 250; ``--control-rate-hz`` still
overrides. A real subprocess on real UDP, a test peer in the autopilot's place; instance 95
(or the next free one)."""

from __future__ import annotations

import queue
import re
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from autopilot.mavlink.codec import make_codec, parse
from autopilot.mavlink.frames import quat_wxyz_from_euler
from autopilot.protocol.hil import actuator_controls_message
from sitl_plant.scenario import load_scenario
from tests.e2e.launch import free_instance, stop_process

INSTANCE = 95


class _Plant:
    """``python -m sitl_plant ARGS`` with a peer socket in the autopilot's place."""

    def __init__(self, n: int, *args: str):
        self.proc = subprocess.Popen([sys.executable, "-m", "sitl_plant", "-I", str(n), *args],
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=lambda: [self.lines.put(x) for x in self.proc.stdout],
                         daemon=True).start()
        self.hil = ("127.0.0.1", 4560 + n)
        self.codec = make_codec(n + 1, 1)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))

    def banner(self, timeout_s: float = 60.0) -> str:
        seen, deadline = [], time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.2)
            except queue.Empty:
                assert self.proc.poll() is None, f"the plant exited: {seen}"
                continue
            seen.append(line)
            if line.startswith("sitl_plant: scenario"):
                return line
        raise AssertionError(f"no banner within {timeout_s} s: {seen}")

    def state(self, after_us: int = -1, timeout_s: float = 10.0):
        """The next HELI_HIL_STATE later than ``after_us``."""
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            self.sock.settimeout(left)
            try:
                data = self.sock.recv(4096)
            except socket.timeout:
                break
            for m in parse(self.codec, data)[0]:
                if m.get_type() == "HELI_HIL_STATE" and m.time_usec > after_us:
                    return m
        raise AssertionError(f"no state after {after_us} us within {timeout_s} s")

    def send(self, msg):
        self.sock.sendto(msg.pack(self.codec), self.hil)

    def close(self):
        self.sock.close()
        stop_process(self.proc, signal.SIGTERM, grace_s=20.0)


@pytest.fixture
def plant():
    started = []

    def start(*args: str) -> _Plant:
        p = _Plant(free_instance(INSTANCE), *args)
        started.append(p)
        return p

    yield start
    for p in started:
        p.close()


@pytest.mark.parametrize("scenario,extra,rate_hz", [
    ("cja2018_flapping", (), 1000),           # the scenario file's rate
    ("ma2023_cave", (), 250),
    ("cja2018_flapping", ("--control-rate-hz", "500"), 500),  # an explicit rate overrides
])
def test_the_plant_steps_at_the_scenarios_control_rate(plant, scenario, extra, rate_hz):
    p = plant("--lockstep", "--scenario", scenario, *extra)
    period_us = 1_000_000 // rate_hz
    assert f"control {rate_hz} Hz ({period_us} us)" in p.banner()
    p.send(p.codec.heartbeat_encode(4, 0, 0, 0, 3))
    sc = load_scenario(scenario)
    t_us = -1
    for _ in range(3):  # each answer steps exactly one control period of the scenario's rate
        st = p.state(t_us)
        assert st.time_usec == t_us + period_us if t_us >= 0 else st.time_usec == 0
        t_us = st.time_usec
        p.send(actuator_controls_message(p.codec, t_us, sc.u0, True))


@pytest.mark.parametrize("scenario", ["ma2023_cave", "cja2018_flapping"])
def test_the_plant_starts_from_the_in_process_loops_state(plant, scenario):
    """Both paper scenarios start in flight (the 2018 one at z = 0, its file says so): the
    plant process's first state is the in-process loop's, rotor at the trim, phi(0) = 0.1 kept
    (a ground start would stop the rotor and level the body)."""
    p = plant("--lockstep", "--scenario", scenario)
    p.banner()
    p.send(p.codec.heartbeat_encode(4, 0, 0, 0, 3))
    st = p.state()
    sc = load_scenario(scenario)
    ref = sc.make_plant()  # what python -m sitl_plant.closed_loop starts from
    vs = ref.vehicle_state()
    f32 = dict(rtol=0, atol=1e-6)  # the message carries float32
    assert st.time_usec == 0
    np.testing.assert_allclose(st.pos_ned, vs.pos_ned_m, **f32)
    np.testing.assert_allclose(st.vel_ned, vs.vel_ned_mps, **f32)
    np.testing.assert_allclose(st.q, quat_wxyz_from_euler(vs.euler_rad), **f32)
    np.testing.assert_allclose(st.rates, vs.omega_frd_radps, **f32)
    np.testing.assert_allclose([st.flap_a, st.flap_b], vs.flap_rad, **f32)
    m = sc.model.n_input
    np.testing.assert_allclose(np.asarray(st.actuator[:m]), ref.u_applied, rtol=1e-6, atol=1e-6)


def test_heli_sitl_overrides_the_rate_of_both_processes(tmp_path):
    """``heli-sitl --scenario cja2018_flapping --control-rate-hz 500`` (the README's command,
    in lockstep): the plant exchanges states at 500 Hz and the autopilot's loop runs at 500 Hz
    (CTL_RATE_HZ, the CTL_HZ loop statistic), not the scenario's 1000."""
    from gcs_tools.client import Vehicle
    from gcs_tools.link import instance_url
    from tests.e2e.launch import log_tail, sitl_process

    n = free_instance(INSTANCE)
    with sitl_process(n, tmp_path, "--lockstep", "--scenario", "cja2018_flapping",
                      "--control-rate-hz", "500") as proc:
        try:
            with Vehicle.connect(instance_url(n, "api", "udpout"), timeout_s=90) as v:
                ctl_hz = v.wait_message(  # once per simulated second, from the first tick on
                    "NAMED_VALUE_FLOAT", lambda m: m.name.rstrip("\x00") == "CTL_HZ",
                    what="the CTL_HZ loop statistic", timeout_s=60).value
                rate_param = v.get_param("CTL_RATE_HZ")
        except Exception as exc:
            raise AssertionError(f"{exc}\n{log_tail(proc.log_path)}") from exc
    log = proc.log_path.read_text()
    assert (ctl_hz, rate_param) == (500.0, 500.0)
    assert "control 500 Hz (2000 us)" in log and "ppc_nn at 500 Hz" in log, log
    steps, sim_s = re.search(r"plant summary: (\d+) steps, sim ([\d.]+) s", log).groups()
    assert int(steps) == pytest.approx(500 * float(sim_s), abs=1)

"""The plant process as a user runs it: ``python -m sitl_plant`` as a real subprocess on real
UDP, with a test peer speaking pymavlink's generated codec in the autopilot's place.
Instances from 50-99 whose HIL port is free (other engineers' tests use 0-39)."""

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
from autopilot.protocol.hil import actuator_controls_message

WEIGHT_N = 600.0 * 9.81
TAIL_N = 249.47  # about the hover trim's tail thrust
PERIOD_US = 4000
_CANDIDATES = iter(range(50, 100))


def free_instance() -> int:
    """The next instance in 50-99 whose HIL port (4560+N) is free right now."""
    for n in _CANDIDATES:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind(("127.0.0.1", 4560 + n))
            return n
        except OSError:
            continue
        finally:
            s.close()
    raise AssertionError("no free instance left in 50-99")


class Plant:
    """A running ``python -m sitl_plant``; its stdout/stderr lines collected by threads."""

    def __init__(self, *args: str):
        self.proc = subprocess.Popen([sys.executable, "-m", "sitl_plant", *args],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.lines = {"out": queue.Queue(), "err": queue.Queue()}
        self.seen = {"out": [], "err": []}
        for name, stream in (("out", self.proc.stdout), ("err", self.proc.stderr)):
            threading.Thread(target=self._pump, args=(stream, self.lines[name]),
                             daemon=True).start()

    @staticmethod
    def _pump(stream, q):
        for line in stream:
            q.put(line.rstrip("\n"))

    def wait_line(self, stream: str, pattern: str, timeout_s: float = 60.0) -> str:
        """The first line (already seen or new) matching ``pattern``; fails loudly on timeout."""
        for line in self.seen[stream]:
            if re.search(pattern, line):
                return line
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                line = self.lines[stream].get(timeout=0.1)
            except queue.Empty:
                if self.proc.poll() is not None and self.lines[stream].empty():
                    break
                continue
            self.seen[stream].append(line)
            if re.search(pattern, line):
                return line
        raise AssertionError(f"no {stream} line matching {pattern!r} within {timeout_s} s; "
                             f"seen: {self.seen[stream]}")

    def ready(self) -> "Plant":
        self.wait_line("out", r"HIL link udp")
        return self

    def stop(self, sig=signal.SIGTERM, timeout_s: float = 20.0) -> int:
        self.proc.send_signal(sig)
        return self.proc.wait(timeout=timeout_s)


@pytest.fixture
def start_plant():
    started = []

    def start(*args: str) -> Plant:
        p = Plant(*args)
        started.append(p)
        return p

    try:
        yield start
    finally:
        for p in started:
            if p.proc.poll() is None:
                p.proc.terminate()
                try:
                    p.proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.proc.kill()
                    p.proc.wait()


class Peer:
    """The autopilot's place on the HIL link: one UDP socket and the project's pymavlink codec."""

    def __init__(self, instance: int):
        self.plant = ("127.0.0.1", 4560 + instance)
        self.codec = make_codec(instance + 1, 1)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.last_t_us: int | None = None  # the newest state returned by state()

    def close(self):
        self.sock.close()

    def send(self, msg):
        self.sock.sendto(msg.pack(self.codec), self.plant)

    def hello(self):
        self.send(self.codec.heartbeat_encode(4, 0, 0, 0, 3))

    def answer(self, t_us, u, lockstep=True):
        self.send(actuator_controls_message(self.codec, t_us, np.asarray(u, float), lockstep))

    def messages(self, timeout_s: float):
        """Every message arriving within ``timeout_s``."""
        out, deadline = [], time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            self.sock.settimeout(left)
            try:
                data = self.sock.recv(4096)
            except socket.timeout:
                break
            out += parse(self.codec, data)[0]
        return out

    def state(self, timeout_s: float = 10.0, new: bool = True):
        """The next HELI_HIL_STATE (with ``new``, the next one later than the last returned:
        resends of a state are skipped); fails loudly on timeout."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.sock.settimeout(max(0.01, deadline - time.monotonic()))
            try:
                data = self.sock.recv(4096)
            except socket.timeout:
                break
            for m in parse(self.codec, data)[0]:
                if m.get_type() == "HELI_HIL_STATE" and not (
                        new and self.last_t_us is not None and m.time_usec <= self.last_t_us):
                    self.last_t_us = m.time_usec
                    return m
        raise AssertionError(f"no state from the plant at {self.plant} within {timeout_s} s")


def _state_times(msgs) -> set[int]:
    """The state times among ``msgs`` (a state resent after silence repeats its time)."""
    return {m.time_usec for m in msgs if m.get_type() == "HELI_HIL_STATE"}


def _state_fields(m):
    return (m.time_usec, tuple(m.pos_ned), tuple(m.q), tuple(m.vel_ned), tuple(m.rates),
            m.flap_a, m.flap_b)


def _fly(start_plant, commands):
    """Run a plant, answer each state with the next command; the states seen."""
    instance = free_instance()
    plant = start_plant("-I", str(instance), "--lockstep", "--seed", "3").ready()
    peer = Peer(instance)
    try:
        peer.hello()
        states = []
        for u in commands:
            st = peer.state()
            states.append(st)
            peer.answer(st.time_usec, u)
        states.append(peer.state())
    finally:
        peer.close()
    assert plant.stop() == 0
    return states


CLIMB = [[0.0, 0.0, 0.0, 0.0]] * 50 + [[1.3 * WEIGHT_N, TAIL_N, 0.0, 0.0]] * 250


def test_lockstep_steps_once_per_answer_and_is_bit_identical_across_runs(start_plant):
    # GIVEN a plant in lockstep
    n = free_instance()
    plant = start_plant("-I", str(n), "--lockstep", "--seed", "3").ready()
    peer = Peer(n)
    try:
        # WHEN the peer says hello, it gets the t = 0 state, and no other until it answers
        peer.hello()
        st = peer.state()
        assert st.time_usec == 0
        assert _state_times(peer.messages(0.3)) <= {0}  # (the same state resent, no step)
        # THEN each answer advances the plant by exactly one control period
        times = [st.time_usec]
        for _ in range(20):
            peer.answer(times[-1], [0.0, 0.0, 0.0, 0.0])
            times.append(peer.state().time_usec)
        assert np.all(np.diff(times) == PERIOD_US)
    finally:
        peer.close()
    plant.stop()
    # AND two runs with the same scenario, seed and commands give bit-identical states
    a = _fly(start_plant, CLIMB)
    b = _fly(start_plant, CLIMB)
    assert [_state_fields(m) for m in a] == [_state_fields(m) for m in b]
    assert a[-1].pos_ned[2] < -0.5  # and the commands did something


def test_more_than_hover_thrust_climbs_zero_thrust_rests_on_the_ground(start_plant):
    n = free_instance()
    plant = start_plant("-I", str(n)).ready()
    peer = Peer(n)
    try:
        peer.hello()
        # GIVEN zero thrust for 1 s: at rest on the ground, exactly
        for _ in range(250):
            st = peer.state()
            assert (*st.pos_ned, *st.vel_ned) == (0.0,) * 6
            assert tuple(st.q) == (1.0, 0.0, 0.0, 0.0) and st.rates[2] == 0.0
            peer.answer(st.time_usec, [0.0, 0.0, 0.0, 0.0])
        # WHEN the thrust exceeds the weight for 2 s
        for _ in range(500):
            st = peer.state()
            peer.answer(st.time_usec, [1.3 * WEIGHT_N, TAIL_N, 0.0, 0.0])
        st = peer.state()
        # THEN the helicopter left the ground, climbing, with the applied thrust reported
        assert st.pos_ned[2] < -2.0 and st.vel_ned[2] < -1.0
        assert st.actuator[0] == pytest.approx(1.3 * WEIGHT_N, rel=1e-6)
    finally:
        peer.close()
    plant.wait_line("err", r"liftoff")
    assert plant.stop() == 0


def test_silence_resends_the_state_reports_the_stall_and_a_new_autopilot_resumes(start_plant):
    n = free_instance()
    plant = start_plant("-I", str(n)).ready()
    a = Peer(n)
    a.hello()
    for _ in range(10):
        st = a.state()
        a.answer(st.time_usec, [0.0] * 4)
    st = a.state()
    waiting_t = st.time_usec
    # WHEN the autopilot stops answering, THEN the same state comes again, unchanged
    again = a.state(timeout_s=5.0, new=False)
    assert _state_fields(again) == _state_fields(st)
    # and the stall is reported, naming the message, the side and the state
    line = plant.wait_line("err", r"stall", timeout_s=15.0)
    assert "no HIL_ACTUATOR_CONTROLS from the autopilot" in line and str(waiting_t) in line
    a.close()
    # WHEN a new autopilot (another port) speaks and answers the state it is sent
    b = Peer(n)
    try:
        b.hello()
        st = b.state()
        assert st.time_usec == waiting_t
        b.answer(st.time_usec, [0.0] * 4)
        # THEN the plant resumes
        assert b.state().time_usec == waiting_t + PERIOD_US
    finally:
        b.close()
    plant.stop()
    summary = plant.wait_line("out", r"plant summary")
    assert re.search(r"stalls 1\b", summary), summary


def test_duplicate_and_late_answers_are_counted_and_ignored_and_sigterm_summarises(start_plant):
    n = free_instance()
    plant = start_plant("-I", str(n)).ready()
    peer = Peer(n)
    try:
        peer.hello()
        t0 = peer.state().time_usec
        peer.answer(t0, [0.0] * 4)
        t1 = peer.state().time_usec
        # WHEN the answer to t0 comes again: a duplicate, nothing steps
        peer.answer(t0, [0.0] * 4)
        assert _state_times(peer.messages(0.3)) <= {t1}
        peer.answer(t1, [0.0] * 4)
        t2 = peer.state().time_usec
        # WHEN answers for older states than the last accepted arrive: late, ignored
        peer.answer(t0, [0.0] * 4)
        peer.answer(t1, [0.0] * 4)  # (the last accepted one again: a duplicate)
        assert _state_times(peer.messages(0.3)) <= {t2}
        peer.answer(t2, [0.0] * 4)
        assert peer.state().time_usec == t2 + PERIOD_US
    finally:
        peer.close()
    # THEN SIGTERM stops the plant cleanly with the counts in its summary
    assert plant.stop(signal.SIGTERM) == 0
    summary = plant.wait_line("out", r"plant summary")
    assert "3 steps" in summary and "accepted 3" in summary
    assert "duplicated 2" in summary and "late 1" in summary


def test_real_time_at_speedup_5_runs_sim_time_about_5x_wall_and_sigint_summarises(start_plant):
    n = free_instance()
    plant = start_plant("-I", str(n), "--speedup", "5").ready()
    peer = Peer(n)
    try:
        # GIVEN a plant that holds its initial state until an autopilot speaks
        assert peer.messages(0.3) == []
        peer.hello()
        first = last = peer.state()
        wall0 = time.monotonic()
        while time.monotonic() - wall0 < 2.0:
            peer.answer(last.time_usec, [0.0] * 4)
            last = peer.state()
        wall = time.monotonic() - wall0
    finally:
        peer.close()
    # THEN simulated time ran at about 5x wall time (generous bounds: a loaded 2-core machine)
    ratio = (last.time_usec - first.time_usec) * 1e-6 / wall
    assert 3.0 < ratio < 6.0, ratio
    # AND Ctrl-C (SIGINT) stops it cleanly with a summary that gives the factor achieved
    assert plant.stop(signal.SIGINT) == 0
    summary = plant.wait_line("out", r"plant summary")
    assert re.search(r"real time x5: achieved x\d", summary), summary


def _slow_peer_flight(plant, n: int, delay_s: float, steps: int):
    """Answer each state after ``delay_s`` of wall time with a command unique to that state;
    the states seen and the command that answered each."""
    peer = Peer(n)
    states, answers = [], []
    try:
        peer.hello()
        st = peer.state()
        for k in range(steps):
            states.append(st)
            time.sleep(delay_s)
            u = [0.0, 0.0, 0.001 * (k + 1), 0.0]
            answers.append(u)
            peer.answer(st.time_usec, u)
            st = peer.state()
        states.append(st)
    finally:
        peer.close()
    return states, answers


def test_real_time_never_steps_without_the_answer_and_says_it_could_not_keep_up(start_plant):
    # GIVEN real time x4 (a 1 ms wall period) and an autopilot that answers after 5 ms
    n = free_instance()
    plant = start_plant("-I", str(n), "--speedup", "4").ready()
    states, answers = _slow_peer_flight(plant, n, 0.005, 40)
    # THEN every state follows the one before by one period, stepped with the answer to it
    # (the applied lateral cyclic is the command: the SITL scenario does not slew-limit it)
    times = [s.time_usec for s in states]
    assert times == [times[0] + k * PERIOD_US for k in range(len(times))]
    assert [s.actuator[2] for s in states[1:]] == [np.float32(u[2]) for u in answers]
    # AND the summary says that the speed was not kept, with the factor achieved
    assert plant.stop(signal.SIGINT) == 0
    summary = plant.wait_line("out", r"plant summary")
    assert "lost 0" in summary and "late 0" in summary, summary
    m = re.search(r"real time x4: achieved x([\d.]+) .*could not keep up: ([\d.]+) s behind",
                  summary)
    assert m and float(m.group(1)) < 1.0 and float(m.group(2)) > 0.05, summary


def test_free_running_steps_on_its_deadlines_and_counts_the_held_commands(start_plant):
    # GIVEN the hardware-like mode and the same slow autopilot
    n = free_instance()
    plant = start_plant("-I", str(n), "--speedup", "4", "--free-running").ready()
    states, answers = _slow_peer_flight(plant, n, 0.005, 20)
    rc = plant.stop(signal.SIGINT)
    assert rc == 0, (rc, plant.wait_line("out", "summary"), list(plant.lines["err"].queue))
    # THEN the plant did not wait: many steps were taken with a held command, and counted
    summary = plant.wait_line("out", r"plant summary")
    m = re.search(r"control delay on (\d+) of (\d+) steps", summary)
    assert m and int(m.group(1)) >= 20, summary


def test_another_programs_mavlink_on_the_hil_port_neither_steps_nor_steals_the_plant(start_plant):
    n = free_instance()
    plant = start_plant("-I", str(n)).ready()
    ours = Peer(n)
    rogue = Peer(n)
    rogue.codec = make_codec(200, 190)  # a ground tool's identity, not our autopilot's
    try:
        ours.hello()
        st = ours.state()
        # WHEN a stranger speaks valid MAVLink to the HIL port and "answers" the state
        rogue.hello()
        rogue.answer(st.time_usec, [2 * WEIGHT_N, 0.0, 0.0, 0.0])
        # THEN it gets nothing and nothing steps; our autopilot is still the peer
        assert rogue.messages(0.3) == []
        ours.answer(st.time_usec, [0.0] * 4)
        nxt = ours.state()
        assert nxt.time_usec == st.time_usec + PERIOD_US and nxt.actuator[0] == 0.0
    finally:
        ours.close()
        rogue.close()
    assert plant.stop() == 0
    assert re.search(r"foreign datagrams 2\b", plant.wait_line("out", r"plant summary"))


def test_a_port_in_use_is_a_clear_error_naming_the_port(start_plant):
    n = free_instance()
    blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    blocker.bind(("127.0.0.1", 4560 + n))
    try:
        plant = start_plant("-I", str(n))
        assert plant.proc.wait(timeout=60) == 1
        line = plant.wait_line("err", r"error")
        assert f"UDP port {4560 + n}" in line and "in use" in line
    finally:
        blocker.close()


def test_a_bad_option_is_a_clear_error_with_exit_code_2(start_plant):
    plant = start_plant("-I", str(free_instance()), "--scenario", "sitl_six_dof",
                        "--model", "flapping_attitude")
    assert plant.proc.wait(timeout=60) == 2
    assert "does not match" in plant.wait_line("err", r"error")

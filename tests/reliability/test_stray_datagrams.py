"""A ground station that only listens on a link's default remote (QGroundControl on 14550, a
script's ``udpin:0.0.0.0:14540+N``) keeps its telemetry whatever else arrives on the link: one
garbage datagram, 10,000 of them, a valid HEARTBEAT from a rogue port (who then gets telemetry
too: it speaks MAVLink), and, with signing required, unsigned and badly signed traffic (whose
senders get nothing). Real plant and autopilot processes in real time, UDP on loopback; the
listeners count what they receive (heartbeats at 1 Hz of wall time, ATTITUDE at its default
rate of simulated time, i.e. of wall time at x1) and their commands are answered throughout.
"""

from __future__ import annotations

import hashlib
import socket
import threading
import time
from contextlib import closing, contextmanager
from pathlib import Path

from pymavlink import mavutil

from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.codec import make_codec, parse
from autopilot.mavlink.ports import Ports
from autopilot.mavlink.signing import enable_signing
from autopilot.protocol.streams import DEFAULT_RATES_HZ

from .procs import logs, sitl_pair

ATTITUDE_HZ = DEFAULT_RATES_HZ[d.MAVLINK_MSG_ID_ATTITUDE]
WINDOW_S = 3.0
GARBAGE = b"\x00garbage!"  # 9 bytes, no MAVLink in them


class Listener:
    """A listen-only client on one link's default remote: counts, per wall-clock instant of
    arrival, the vehicle's HEARTBEATs and ATTITUDEs; answers nothing, sends only when told."""

    def __init__(self, port: int, sysid: int, key: bytes | None = None):
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250,
                                               source_component=190)
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True)
        self.sysid = sysid
        self.arrivals: dict[str, list[float]] = {"HEARTBEAT": [], "ATTITUDE": [],
                                                 "COMMAND_ACK": []}
        self._stop = False
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        while not self._stop:
            msg = self.conn.recv_match(blocking=True, timeout=0.2)
            if msg is not None and msg.get_srcSystem() == self.sysid \
                    and msg.get_type() in self.arrivals:
                if msg.get_type() == "HEARTBEAT" and msg.system_status == d.MAV_STATE_BOOT:
                    continue  # still loading (autopilot/boot.py): not streaming yet
                self.arrivals[msg.get_type()].append(time.monotonic())

    def count(self, kind: str, t0: float, t1: float) -> int:
        return sum(1 for t in self.arrivals[kind] if t0 <= t < t1)

    def wait_heartbeat(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while not self.arrivals["HEARTBEAT"] and time.monotonic() < deadline:
            time.sleep(0.1)
        assert self.arrivals["HEARTBEAT"], "no heartbeat of a ready vehicle on the default remote"

    def command_answered(self, timeout_s: float = 3.0) -> bool:
        """MAV_CMD_REQUEST_MESSAGE (HOME_POSITION) from this listener's own socket, resent
        every 0.5 s with a growing ``confirmation`` as MAVSDK and QGroundControl do (a flood
        that fills the kernel's receive buffer drops datagrams before any program sees them)."""
        n = len(self.arrivals["COMMAND_ACK"])
        deadline = time.monotonic() + timeout_s
        confirmation = 0
        while time.monotonic() < deadline:
            self.conn.mav.command_long_send(self.sysid, 1, d.MAV_CMD_REQUEST_MESSAGE,
                                            confirmation, d.MAVLINK_MSG_ID_HOME_POSITION, 0,
                                            0, 0, 0, 0, 0)
            confirmation += 1
            resend_at = time.monotonic() + 0.5
            while time.monotonic() < min(resend_at, deadline):
                if len(self.arrivals["COMMAND_ACK"]) > n:
                    return True
                time.sleep(0.01)
        return False

    def close(self):
        self._stop = True
        self.thread.join(timeout=2)
        self.conn.close()


@contextmanager
def _listening(ports: Ports, key: bytes | None = None):
    """A listen-only client on each link's default remote (GCS, API), once both hear the
    vehicle; closed when the block ends."""
    listeners = {"GCS": Listener(ports.gcs_remote, ports.sysid, key),
                 "API": Listener(ports.api_remote, ports.sysid, key)}
    try:
        for lis in listeners.values():
            lis.wait_heartbeat(90.0)
        yield listeners
    finally:
        for lis in listeners.values():
            lis.close()


def _sender() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    return s


def _received(sock: socket.socket) -> int:
    n = 0
    while True:
        try:
            sock.recv(4096)
            n += 1
        except BlockingIOError:
            return n


def _assert_kept(listeners: dict[str, Listener], t0: float, t1: float, what: str) -> None:
    span = t1 - t0
    for name, lis in listeners.items():
        hb, att = lis.count("HEARTBEAT", t0, t1), lis.count("ATTITUDE", t0, t1)
        assert hb >= int(span) - 1, f"{name} link, {what}: {hb} heartbeats in {span:.1f} s"
        assert att >= 0.6 * ATTITUDE_HZ * span, (f"{name} link, {what}: {att} ATTITUDE in "
                                                 f"{span:.1f} s ({ATTITUDE_HZ:g} Hz streamed)")


def _phase(listeners, what: str, action=None, commands: bool = False) -> None:
    """Run ``action`` (in a thread: it may last) and count a window of telemetry; with
    ``commands``, every listener's command is answered during the window (a command makes its
    sender a peer, so the listen-only windows come first)."""
    t0 = time.monotonic()
    worker = threading.Thread(target=action, daemon=True) if action else None
    if worker:
        worker.start()
    for name, lis in listeners.items():
        if commands:
            assert lis.command_answered(), f"{name} link, {what}: command not answered"
    time.sleep(max(0.0, WINDOW_S - (time.monotonic() - t0)))
    if worker:
        worker.join(timeout=30)
    _assert_kept(listeners, t0, time.monotonic(), what)


def test_garbage_floods_and_a_rogue_sender_never_blind_a_listening_ground_station(tmp_path):
    with sitl_pair(92, tmp_path, lockstep=False) as (n, _plant, _ap):
        try:
            with _listening(Ports(n)) as listeners, closing(_sender()) as garbage, \
                    closing(_sender()) as rogue:
                _garbage_then_a_rogue(Ports(n), listeners, garbage, rogue)
        except BaseException:
            print(logs(tmp_path))
            raise


def _garbage_then_a_rogue(p: Ports, listeners, garbage, rogue) -> None:
    links = (p.gcs_local, p.api_local)
    _phase(listeners, "before anything else")

    def one():
        for port in links:
            garbage.sendto(GARBAGE, ("127.0.0.1", port))

    def flood():
        for i in range(10_000):
            for port in links:
                try:
                    garbage.sendto(GARBAGE[: 1 + i % 9], ("127.0.0.1", port))
                except BlockingIOError:
                    time.sleep(0.001)

    _phase(listeners, "one garbage datagram", one)
    _phase(listeners, "10,000 garbage datagrams", flood)
    assert _received(garbage) == 0  # garbage makes nobody a peer
    tx = make_codec(251, 190)

    def rogue_heartbeat():
        hb = tx.heartbeat_encode(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0,
                                 d.MAV_STATE_ACTIVE).pack(tx)
        for port in links:
            rogue.sendto(hb, ("127.0.0.1", port))

    _phase(listeners, "a valid HEARTBEAT from a rogue port", rogue_heartbeat)
    _phase(listeners, "10,000 garbage datagrams, commands", flood, commands=True)
    # the rogue spoke MAVLink: it is a peer and gets telemetry, beside the listener
    got = [m.get_type() for m in parse(make_codec(251, 190), b"".join(_recv_all(rogue)))[0]]
    assert "ATTITUDE" in got and "HEARTBEAT" in got


def _recv_all(sock: socket.socket) -> list[bytes]:
    out = []
    while True:
        try:
            out.append(sock.recv(4096))
        except BlockingIOError:
            return out


def test_with_signing_required_unsigned_and_badly_signed_senders_get_nothing(tmp_path):
    passphrase = b"stray datagrams"
    key = hashlib.sha256(passphrase).digest()
    key_file = Path(tmp_path) / "key.txt"
    key_file.write_bytes(passphrase)
    with sitl_pair(93, tmp_path, {"MAV_SIGN_REQ": 1}, lockstep=False,
                   autopilot_extra=("--signing-key-file", str(key_file))) as (n, _plant, _ap):
        try:
            with _listening(Ports(n), key) as listeners, closing(_sender()) as unsigned, \
                    closing(_sender()) as wrong:
                _unsigned_and_badly_signed(Ports(n), listeners, unsigned, wrong)
        except BaseException:
            print(logs(tmp_path))
            raise


def _unsigned_and_badly_signed(p: Ports, listeners, unsigned, wrong) -> None:
    _phase(listeners, "signed listeners")
    plain = make_codec(252, 190)
    bad = make_codec(253, 190)
    enable_signing(bad, hashlib.sha256(b"not the key").digest())

    def strangers():
        for _ in range(50):
            for port in (p.gcs_local, p.api_local):
                for sock, codec in ((unsigned, plain), (wrong, bad)):
                    for msg in (codec.heartbeat_encode(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID,
                                                       0, 0, d.MAV_STATE_ACTIVE),
                                codec.radio_status_encode(200, 200, 100, 0, 0, 0, 0)):
                        sock.sendto(msg.pack(codec), ("127.0.0.1", port))
            time.sleep(0.02)

    _phase(listeners, "unsigned and badly signed senders", strangers)
    _phase(listeners, "unsigned and badly signed senders, commands", strangers, commands=True)
    # neither became a peer: not a datagram came back to them (an unsigned RADIO_STATUS is
    # read, as MAVLink allows, but makes nobody a peer)
    assert _received(unsigned) == 0 and _received(wrong) == 0

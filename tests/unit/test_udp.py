"""The autopilot's UDP links: answer whoever spoke, default remote before that, clear errors."""

import socket
import threading
import time

import pytest

from autopilot.udp import LinkError, UdpLink, wait_readable


def _free_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def test_a_link_sends_to_its_default_remote_always_and_to_the_peers_it_heard():
    remote = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    remote.bind(("127.0.0.1", 0))
    remote.settimeout(2.0)
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.settimeout(2.0)
    port = _free_port()
    link = UdpLink("gcs", ("127.0.0.1", port), remote.getsockname())
    try:
        link.send(b"hello", now_s=0.0)
        assert remote.recv(100) == b"hello"
        peer.sendto(b"ping", ("127.0.0.1", port))
        deadline = time.monotonic() + 2.0
        got = []
        while not got and time.monotonic() < deadline:
            got = link.receive(now_s=1.0)
        assert got == [(b"ping", peer.getsockname())]
        # a datagram alone makes nobody a peer: only the node's word (valid MAVLink) does
        assert link.targets(1.0) == [remote.getsockname()]
        link.heard(got[0][1], now_s=1.0)
        link.send(b"reply", now_s=1.5)
        assert peer.recv(100) == b"reply"
        assert remote.recv(100) == b"reply"  # the default remote keeps its share
        # a peer silent for longer than the timeout is dropped: the default remote stays
        assert link.targets(100.0) == [remote.getsockname()]
        # the default remote heard as a peer is still sent to once
        link.heard(remote.getsockname(), now_s=100.0)
        assert link.targets(100.0) == [remote.getsockname()]
    finally:
        link.close()
        remote.close()
        peer.close()


def test_a_link_keeps_at_most_max_peers_the_longest_silent_making_room():
    link = UdpLink("gcs", ("127.0.0.1", _free_port()), ("127.0.0.1", 14550), peer_timeout_s=1e3)
    try:
        for i in range(UdpLink.MAX_PEERS + 5):
            link.heard(("127.0.0.1", 20000 + i), now_s=float(i))
        targets = link.targets(float(UdpLink.MAX_PEERS + 5))
        assert len(targets) == 1 + UdpLink.MAX_PEERS
        assert ("127.0.0.1", 20000) not in targets  # the oldest went first
        assert ("127.0.0.1", 20000 + UdpLink.MAX_PEERS + 4) in targets
    finally:
        link.close()


def test_a_port_in_use_is_a_clear_error_naming_it():
    port = _free_port()
    first = UdpLink("api", ("127.0.0.1", port), None)
    try:
        with pytest.raises(LinkError, match=f"UDP port {port} .*already in use"):
            UdpLink("api", ("127.0.0.1", port), None)
    finally:
        first.close()


def test_wait_readable_finds_a_datagram_during_the_spin_and_after_it_and_times_out():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    try:
        fds = [rx.fileno()]
        # nothing comes: the whole timeout passes (spin, then sleep) and nothing is ready
        t0 = time.monotonic()
        assert wait_readable(fds, 0.05, spin_s=0.01) == []
        assert time.monotonic() - t0 >= 0.045
        # a datagram already waiting is found at once
        tx.sendto(b"a", rx.getsockname())
        assert wait_readable(fds, 1.0, spin_s=0.01) == fds
        rx.recv(16)
        # one that comes after the spin ended is found by the sleeping select
        threading.Timer(0.05, lambda: tx.sendto(b"b", rx.getsockname())).start()
        t0 = time.monotonic()
        assert wait_readable(fds, 2.0, spin_s=0.005) == fds
        assert 0.04 <= time.monotonic() - t0 < 1.5
    finally:
        rx.close()
        tx.close()

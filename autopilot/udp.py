"""UDP links of the autopilot's node: one bound socket each, answering whoever speaks MAVLink
to it.

Only the node (``autopilot/node.py``) creates these; everything below it is sans-I/O.

Who gets what a link sends: its default remote, always (the GCS link's 14550, the API link's
14540+N: a ground station that only listens there keeps its telemetry whatever else arrives),
and every peer heard within ``peer_timeout_s`` of wall time. A peer is an address the node
vouched for with ``heard``: one that sent a datagram holding at least one valid MAVLink frame
(correctly signed, where signing is required). Garbage, oversized datagrams and rejected
signatures make nobody a peer; ``receive`` only hands the datagrams over.
"""

from __future__ import annotations

import errno
import os
import select
import socket
import time
from dataclasses import dataclass

Address = tuple[str, int]


def wait_readable(fds: list[int], timeout_s: float, spin_s: float = 0.0) -> list[int]:
    """The sockets of ``fds`` with a datagram waiting, after at most ``timeout_s``.

    With ``spin_s`` > 0 it first polls for that long, yielding the CPU between polls, before
    it sleeps in ``select``: in lockstep the peer's answer comes within a fraction of a
    millisecond, and waking a process from ``select`` costs tens of microseconds per step
    (about a third of a Python lockstep step). The yield lets a peer sharing the core run;
    past ``spin_s`` (a stalled peer) it sleeps as usual."""
    if spin_s > 0.0 and timeout_s > 0.0:
        end = time.perf_counter() + min(spin_s, timeout_s)
        while True:
            ready = select.select(fds, [], [], 0.0)[0]
            if ready or time.perf_counter() >= end:
                if ready:
                    return ready
                break
            os.sched_yield()
        timeout_s = max(0.0, timeout_s - spin_s)
    return select.select(fds, [], [], timeout_s)[0]


class LinkError(OSError):
    """A link could not be opened; the message names the port and the likely cause."""


@dataclass
class LinkStats:
    rx_datagrams: int = 0
    tx_datagrams: int = 0
    tx_errors: int = 0
    oversized: int = 0


class UdpLink:
    MAX_DATAGRAM = 2048  # a MAVLink 2 frame is at most 280 bytes; anything larger is junk
    MAX_PEERS = 16  # beyond this the longest silent peer makes room (a sender of valid
    # MAVLink from thousands of ports must not multiply every send)

    def __init__(self, name: str, local: Address, default_remote: Address | None,
                 peer_timeout_s: float = 10.0):
        self.name = name
        self.default_remote = default_remote
        self.peer_timeout_s = peer_timeout_s
        self.peers: dict[Address, float] = {}
        self.stats = LinkStats()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind(local)
        except OSError as exc:
            self.sock.close()
            if exc.errno == errno.EADDRINUSE:
                raise LinkError(exc.errno, f"{name} link: UDP port {local[1]} on {local[0]} is "
                                f"already in use (another heli-sitl instance with the same -I, "
                                f"or another program on that port)") from None
            raise LinkError(exc.errno, f"{name} link: cannot bind {local}: {exc}") from None
        self.sock.setblocking(False)

    def fileno(self) -> int:
        return self.sock.fileno()

    def receive(self, now_s: float, limit: int = 512) -> list[tuple[bytes, Address]]:
        """Every datagram waiting (at most ``limit``, so a flood cannot starve the loop), with
        its sender; nobody becomes a peer by sending (see ``heard``)."""
        out = []
        for _ in range(limit):
            try:
                data, addr = self.sock.recvfrom(self.MAX_DATAGRAM + 1)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:  # an ICMP error from an earlier send: ignore
                continue
            self.stats.rx_datagrams += 1
            if len(data) > self.MAX_DATAGRAM:
                self.stats.oversized += 1
                continue
            out.append((data, addr))
        return out

    def heard(self, addr: Address, now_s: float) -> None:
        """``addr`` spoke valid MAVLink at ``now_s``: a peer for ``peer_timeout_s`` more."""
        if addr not in self.peers and len(self.peers) >= self.MAX_PEERS:
            del self.peers[min(self.peers, key=self.peers.__getitem__)]
        self.peers[addr] = now_s

    def targets(self, now_s: float) -> list[Address]:
        """The default remote, then every live peer (each address once); peers silent for
        longer than ``peer_timeout_s`` are forgotten."""
        stale = [a for a, t in self.peers.items() if now_s - t > self.peer_timeout_s]
        for a in stale:
            del self.peers[a]
        out = [] if self.default_remote is None else [self.default_remote]
        out += [a for a in self.peers if a != self.default_remote]
        return out

    def send(self, data: bytes, now_s: float, to: Address | None = None) -> None:
        for addr in ([to] if to is not None else self.targets(now_s)):
            try:
                self.sock.sendto(data, addr)
                self.stats.tx_datagrams += 1
            except OSError:  # a full buffer or an unreachable peer never stops the loop
                self.stats.tx_errors += 1

    def close(self) -> None:
        self.sock.close()

"""UDP links of the autopilot's node: one bound socket each, answering whoever sent to it.

Only the node (``autopilot/node.py``) creates these; everything below it is sans-I/O.
A link sends to every peer heard within ``peer_timeout_s`` (wall time), or to its default
remote when nobody spoke yet (PX4's rule: the GCS link sends to 14550 until a GCS answers).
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
        """Every datagram waiting (at most ``limit``, so a flood cannot starve the loop)."""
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
            self.peers[addr] = now_s
            out.append((data, addr))
        return out

    def targets(self, now_s: float) -> list[Address]:
        live = [a for a, t in self.peers.items() if now_s - t <= self.peer_timeout_s]
        if not live and self.default_remote is not None:
            return [self.default_remote]
        return live

    def send(self, data: bytes, now_s: float, to: Address | None = None) -> None:
        for addr in ([to] if to is not None else self.targets(now_s)):
            try:
                self.sock.sendto(data, addr)
                self.stats.tx_datagrams += 1
            except OSError:  # a full buffer or an unreachable peer never stops the loop
                self.stats.tx_errors += 1

    def close(self) -> None:
        self.sock.close()

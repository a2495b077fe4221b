"""One MAVLink 2 link of a ground station: a UDP socket, pymavlink's generated codec of the
project dialect, and a reader thread that hands every decoded message to the subscriptions
that asked for it. Several vehicles may share one link (the GCS port 14550 hears them all);
each is told apart by system id and answered at the address it sends from.

URLs (mavutil's spelling, so pymavlink users need nothing new):

* ``udpin:HOST:PORT`` (also ``udp:``): bind HOST:PORT and answer whoever sends to it, e.g.
  ``udpin:0.0.0.0:14540`` for instance 0's API link, ``udpin:0.0.0.0:14550`` for the GCS link.
* ``udpout:HOST:PORT``: send to HOST:PORT from a free local port, e.g.
  ``udpout:127.0.0.1:14580`` (instance 0's API link; the autopilot answers whoever spoke).

``instance_url(n)`` applies the instance rule (``autopilot.mavlink.ports``). The link sends a
GCS HEARTBEAT at 1 Hz of wall time (MAVLink's rule for a GCS; link-loss failsafes watch it), so a
``udpout`` link is heard at once. A ``quiet`` link sends a PING instead until
``start_heartbeat()``: the autopilot answers it (it is a peer) but hears no ground station yet,
so a SITL started with ``--wait-gcs`` keeps its clock at 0 while the script sets up (what
``heli-gcs fly-scenario`` does before it starts a scenario at t = 0).
"""

from __future__ import annotations

import collections
import os
import socket
import threading
import time
from dataclasses import dataclass
from typing import Callable, Iterable, Iterator

from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.codec import make_codec, parse
from autopilot.mavlink.ports import Ports
from autopilot.mavlink.signing import enable_signing

Address = tuple[str, int]
GCS_SYSID = 255
GCS_COMPID = d.MAV_COMP_ID_MISSIONPLANNER  # 190, what MAVProxy and QGroundControl use


class LinkError(OSError):
    """The link could not be opened: bad URL, or the port is taken."""


@dataclass(frozen=True)
class Endpoint:
    mode: str  # "udpin" or "udpout"
    host: str
    port: int

    @classmethod
    def parse(cls, url: str) -> "Endpoint":
        scheme, _, rest = url.partition(":")
        host, _, port = rest.rpartition(":")
        scheme = {"udp": "udpin"}.get(scheme, scheme)
        if scheme not in ("udpin", "udpout") or not host or not port.isdigit():
            raise LinkError(f"bad link URL {url!r}: expected udpin:HOST:PORT or "
                            f"udpout:HOST:PORT (e.g. udpin:0.0.0.0:14540)")
        if not 0 < int(port) < 65536:
            raise LinkError(f"bad link URL {url!r}: port {port} is not 1..65535")
        return cls(scheme, host, int(port))


def instance_url(instance: int, link: str = "api", mode: str = "udpin",
                 host: str = "127.0.0.1") -> str:
    """The URL of instance ``instance``'s ``"api"`` or ``"gcs"`` link, listening (``udpin``)
    on the port the autopilot sends to, or sending (``udpout``) to the port it listens on."""
    p = Ports(instance, host)
    if link not in ("api", "gcs"):
        raise ValueError(f"link must be 'api' or 'gcs', got {link!r}")
    if mode == "udpin":
        return f"udpin:0.0.0.0:{p.api_remote if link == 'api' else p.gcs_remote}"
    if mode == "udpout":
        return f"udpout:{host}:{p.api_local if link == 'api' else p.gcs_local}"
    raise ValueError(f"mode must be 'udpin' or 'udpout', got {mode!r}")


class Subscription:
    """Messages of some types (all if ``types`` is None) from one system (any if None),
    queued in arrival order. A full queue drops its oldest message and counts it, so a slow
    reader never blocks the link."""

    def __init__(self, link: "Link", types: Iterable[str] | None, sysid: int | None,
                 maxlen: int):
        self._link = link
        self.types = None if types is None else frozenset(types)
        self.sysid = sysid
        self._queue: collections.deque = collections.deque(maxlen=maxlen)
        self._ready = threading.Condition()
        self.dropped = 0
        self.closed = False
        self.exclude: frozenset[str] = frozenset()  # types left out (of an all-types one)

    def wants(self, msg) -> bool:
        kind = msg.get_type()
        return ((self.types is None or kind in self.types) and kind not in self.exclude
                and (self.sysid is None or msg.get_srcSystem() == self.sysid))

    def _put(self, msg) -> None:
        with self._ready:
            if len(self._queue) == self._queue.maxlen:
                self.dropped += 1
            self._queue.append(msg)
            self._ready.notify()

    def get(self, timeout_s: float | None = None):
        """The next message, or None after ``timeout_s`` of wall time (or when the link
        closed)."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        with self._ready:
            while not self._queue:
                if self._link.closed or self.closed:
                    return None
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    return None
                self._ready.wait(0.2 if remaining is None else min(remaining, 0.2))
            return self._queue.popleft()

    def until(self, deadline_s: float | Callable[[], float]) -> Iterator:
        """The messages that come before ``deadline_s`` (wall time, ``time.monotonic``), or
        before what the function ``deadline_s`` returns, asked again after each message so
        that the caller may move its deadline while it reads."""
        when = deadline_s if callable(deadline_s) else (lambda: deadline_s)
        while (remaining := when() - time.monotonic()) > 0:
            msg = self.get(remaining)
            if msg is not None:
                yield msg

    def drain(self) -> list:
        with self._ready:
            out = list(self._queue)
            self._queue.clear()
            return out

    def close(self) -> None:
        self.closed = True
        self._link._unsubscribe(self)

    def __enter__(self) -> "Subscription":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class Link:
    """A ground station's MAVLink link (see the module docstring). Thread-safe: sends are
    serialised, subscriptions are fed by the reader thread."""

    def __init__(self, url: str, *, source_system: int = GCS_SYSID,
                 source_component: int = GCS_COMPID, heartbeat: bool = True,
                 quiet: bool = False, signing_key: bytes | None = None):
        self.endpoint = Endpoint.parse(url)
        self.url = url
        self.closed = False
        self.bad_frames = 0
        self._codec_tx = make_codec(source_system, source_component)
        self._codec_rx = make_codec(source_system, source_component)
        if signing_key is not None:  # MAVLink 2 signing of everything sent; never shown
            enable_signing(self._codec_tx, signing_key, link_id=os.getpid())
        self._tx_lock = threading.Lock()
        self._subs: list[Subscription] = []
        self._subs_lock = threading.Lock()
        self._addr: dict[int, Address] = {}  # where each system was last heard from
        self._last_rx_s: dict[int, float] = {}
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        try:
            if self.endpoint.mode == "udpin":
                self.sock.bind((self.endpoint.host, self.endpoint.port))
                self._remote: Address | None = None
            else:
                self.sock.bind(("0.0.0.0", 0))
                self._remote = (self.endpoint.host, self.endpoint.port)
        except OSError as exc:
            self.sock.close()
            raise LinkError(f"cannot listen on {self.endpoint.host}:{self.endpoint.port} "
                            f"({exc.strerror}): another ground station or script probably "
                            f"holds it; use udpout:127.0.0.1:<autopilot port> instead") from None
        self.sock.settimeout(0.2)
        self._reader = threading.Thread(target=self._read_loop, name=f"mavlink-rx {url}",
                                        daemon=True)
        self._reader.start()
        self._heartbeat = None
        self.quiet = bool(quiet)  # PING instead of HEARTBEAT until start_heartbeat()
        if heartbeat:
            self._start_heartbeat_thread()

    def _start_heartbeat_thread(self) -> None:
        self._heartbeat = threading.Thread(target=self._heartbeat_loop,
                                           name=f"mavlink-hb {self.url}", daemon=True)
        self._heartbeat.start()

    # ------------------------------------------------------------------ sending
    @property
    def mav(self):
        """The codec, for building messages: ``link.mav.command_long_encode(...)``."""
        return self._codec_tx

    def send(self, msg, sysid: int | None = None) -> None:
        """Send ``msg`` to system ``sysid`` (its last address; every known system and the
        udpout remote if None)."""
        with self._tx_lock:
            self._codec_tx.send(msg)
            data = self._codec_tx.file.take()
        for addr in self._targets(sysid):
            try:
                self.sock.sendto(data, addr)
            except OSError:  # an unreachable peer (ICMP) is not the caller's failure
                pass

    def _targets(self, sysid: int | None) -> list[Address]:
        if sysid is not None and sysid in self._addr:
            return [self._addr[sysid]]
        targets = set(self._addr.values()) if sysid is None else set()
        if self._remote is not None:
            targets.add(self._remote)
        return sorted(targets)

    def _gcs_heartbeat(self):
        return self._codec_tx.heartbeat_encode(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0,
                                               d.MAV_STATE_ACTIVE)

    def start_heartbeat(self) -> None:
        """End a ``quiet`` start: a HEARTBEAT now, then at 1 Hz."""
        self.quiet = False
        self.send(self._gcs_heartbeat())
        if self._heartbeat is None:
            self._start_heartbeat_thread()

    def _heartbeat_loop(self) -> None:
        while not self.closed:
            if self.quiet:  # heard, but not yet a ground station (see the module docstring)
                self.send(self._codec_tx.ping_encode(0, 0, 0, 0))
            else:
                self.send(self._gcs_heartbeat())
            for _ in range(10):
                if self.closed:
                    return
                time.sleep(0.1)

    # ------------------------------------------------------------------ receiving
    def subscribe(self, types: Iterable[str] | str | None = None, sysid: int | None = None,
                  maxlen: int = 100_000) -> Subscription:
        """A new subscription; use it as a context manager (or ``close()``) when done."""
        if isinstance(types, str):
            types = [types]
        sub = Subscription(self, types, sysid, maxlen)
        with self._subs_lock:
            self._subs.append(sub)
        return sub

    def _unsubscribe(self, sub: Subscription) -> None:
        with self._subs_lock:
            if sub in self._subs:
                self._subs.remove(sub)

    def last_heard_s(self, sysid: int) -> float | None:
        """Wall time (``time.monotonic``) of the last message from ``sysid``."""
        return self._last_rx_s.get(sysid)

    def _read_loop(self) -> None:
        while not self.closed:
            try:
                data, addr = self.sock.recvfrom(4096)
            except socket.timeout:
                continue
            except OSError:
                if self.closed:
                    return
                continue
            try:
                msgs, bad = parse(self._codec_rx, data)
            except Exception:  # the codec never raises in robust mode; be sure anyway
                self.bad_frames += 1
                continue
            self.bad_frames += bad
            now = time.monotonic()
            for msg in msgs:
                sysid = msg.get_srcSystem()
                self._addr[sysid] = addr
                self._last_rx_s[sysid] = now
                with self._subs_lock:
                    subs = [s for s in self._subs if s.wants(msg)]
                for s in subs:
                    s._put(msg)

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        for t in (self._reader, self._heartbeat):
            if t is not None and t is not threading.current_thread():
                t.join(timeout=1.0)
        self.sock.close()

    def __enter__(self) -> "Link":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def wait_vehicles(link: Link, count: int = 1, timeout_s: float = 30.0,
                  sysid: int | None = None) -> list:
    """The first HEARTBEAT of each of the first ``count`` autopilots heard (component 1, a
    type other than GCS), or of ``sysid`` only; raises TimeoutError naming the link."""
    found: dict[int, object] = {}
    deadline = time.monotonic() + timeout_s
    with link.subscribe("HEARTBEAT", sysid) as sub:
        while len(found) < count:
            msg = sub.get(max(0.0, deadline - time.monotonic()))
            if msg is None:
                what = f"system {sysid}" if sysid is not None else f"{count} vehicle(s)"
                raise TimeoutError(f"no heartbeat from {what} on {link.url} within "
                                   f"{timeout_s:g} s (is the SITL running? heli-sitl prints "
                                   f"its port table at start-up)")
            if (msg.get_srcComponent() == d.MAV_COMP_ID_AUTOPILOT1
                    and msg.type != d.MAV_TYPE_GCS):
                found.setdefault(msg.get_srcSystem(), msg)
    return list(found.values())

"""The boot beacon: HEARTBEATs with ``system_status = MAV_STATE_BOOT`` on the ground links while
the autopilot process is still loading (OURS: process plumbing, no flight logic).

Loading the controllers takes seconds (numba, its kernels from the disk cache or compiled),
and a ground station hears nothing until the loop runs. PX4 and ArduPilot SITL answer with a
HEARTBEAT early instead, and the MAVLink state machine has a state for it: ``BOOT`` until
ready, then ``STANDBY`` (the common.xml MAV_STATE enum; ``/work/shared/mavlink-checklist.md``:
"BOOT -> STANDBY -> ACTIVE"). So the process binds its two ground links first, before the heavy
imports, and this beacon sends from them at 1 Hz of wall time; the node then takes over the
same sockets and codec (``NodeOptions.boot``), so the sequence numbers, the signing timestamp
and the port a ground station answers to run on unchanged.

What a boot heartbeat claims: the vehicle type and the flight-stack identity (MAVSDK and QGC
pick the firmware plugin from the ``autopilot`` field of the first heartbeat), unarmed, and
the mode the vehicle starts in (``modes.initial_mode``: it is in no other until a command
that it will only read once ready), as PX4's heartbeats carry their mode from boot on.
Nothing is answered while booting: what a ground station sends
waits in the socket's buffer and is served, in order, once the node runs (every client
retries its requests).

This module imports only the dialect's codec and the UDP links (no numpy, no numba), so the
first heartbeat leaves a fraction of a second after the process starts.
"""

from __future__ import annotations

import threading
import time

from .mavlink.codec import dialect as d
from .mavlink.codec import make_codec
from .mavlink.modes import AUTOPILOT_FIELD, Mode, custom_mode
from .mavlink.ports import Ports
from .mavlink.signing import enable_signing
from .udp import UdpLink

PERIOD_S = 1.0  # MAVLink's 1 Hz, as the node's own heartbeats


def boot_heartbeat(identity: str, mode: Mode):
    """The HEARTBEAT of a vehicle that is loading, in ``mode`` (see the module docstring)."""
    return d.MAVLink_heartbeat_message(
        type=d.MAV_TYPE_HELICOPTER, autopilot=AUTOPILOT_FIELD[identity],
        base_mode=d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode=custom_mode(mode, identity),
        system_status=d.MAV_STATE_BOOT, mavlink_version=3)


class BootBeacon:
    """The ground links (GCS, API) bound now, and a thread sending boot heartbeats from them
    until ``stop``; ``links`` and ``codec`` are then the node's (``NodeOptions.boot``)."""

    def __init__(self, ports: Ports, identity: str, mode: Mode,
                 signing_key: bytes | None = None):
        self.codec = make_codec(ports.sysid, d.MAV_COMP_ID_AUTOPILOT1)
        if signing_key is not None:
            enable_signing(self.codec, signing_key)
        gcs = UdpLink("GCS", (ports.host, ports.gcs_local), (ports.host, ports.gcs_remote))
        try:
            api = UdpLink("API", (ports.host, ports.api_local), (ports.host, ports.api_remote))
        except OSError:
            gcs.close()
            raise
        self.links = (gcs, api)
        self.sent = 0
        self._message = boot_heartbeat(identity, mode)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="boot-beacon", daemon=True)

    def start(self) -> "BootBeacon":
        self._thread.start()
        return self

    def _beat(self) -> None:
        data = self._message.pack(self.codec)
        self.codec.seq = (self.codec.seq + 1) % 256  # pack() alone never advances it
        now = time.monotonic()
        for link in self.links:
            link.send(data, now)
        self.sent += 1

    def _run(self) -> None:
        while True:
            self._beat()
            if self._stop.wait(PERIOD_S):
                return

    def stop(self) -> None:
        """No more boot heartbeats once this returns (the node's first one follows at once)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()

    def close(self) -> None:
        """Stop and close the sockets (the process ends before a node took them over)."""
        self.stop()
        for link in self.links:
            link.close()

"""``Vehicle``: one vehicle's connection (``connection``) with its services, each in its own
module: waits on simulated time (``waits``), commands (``commands``), parameters (``params``),
missions (``mission_protocol``) and offboard setpoints (``offboard``); and ``connect``, which
opens a link for one.
"""

from __future__ import annotations

from ..link import Link, wait_vehicles
from .commands import Commands
from .connection import Connection
from .mission_protocol import MissionProtocol
from .offboard import Offboard
from .params import Parameters
from .results import VehicleTimeout
from .waits import Waits

CLOCK_WAIT_S = 2.0  # how long connect waits for the vehicle's first time stamp
QUIET_CLOCK_WAIT_S = 1.0  # ... on a quiet link (a running vehicle streams at 20 Hz at once)


class Vehicle(Connection, Waits, Commands, Parameters, MissionProtocol, Offboard):
    """One vehicle (system id ``sysid``, autopilot component 1) seen on ``link``."""

    @classmethod
    def connect(cls, url: str, *, sysid: int | None = None, timeout_s: float = 30.0,
                **link_options) -> "Vehicle":
        """Open a link on ``url``, wait for an autopilot's heartbeat (``sysid``'s, or the
        first heard) and return its Vehicle, which closes the link when closed.
        ``link_options`` go to ``Link``: e.g. ``quiet=True`` (PING, not HEARTBEAT, until
        ``link.start_heartbeat()``: a SITL started with ``--wait-gcs`` keeps its clock at 0),
        ``signing_key=autopilot.mavlink.signing
        .load_key(path)`` signs everything sent (a vehicle with MAV_SIGN_REQ 1 needs it)."""
        link = Link(url, **link_options)
        try:
            heartbeat = wait_vehicles(link, 1, timeout_s, sysid)[0]
            vehicle = cls(link, heartbeat.get_srcSystem(), owns_link=True)
            vehicle._note(heartbeat)
            # and, briefly, its clock (sim_time_s is meaningful once a time-stamped message
            # came; an autopilot whose plant is not running yet sends none, and is still there)
            try:  # (a quiet link's script asks for less: the clock of a SITL that waits
                # for its ground station does not start before the script says so)
                vehicle.wait_message(None, lambda m: getattr(m, "time_boot_ms", None)
                                     is not None, what="the first time-stamped message",
                                     timeout_s=QUIET_CLOCK_WAIT_S if link.quiet
                                     else CLOCK_WAIT_S)
            except VehicleTimeout:
                pass
            return vehicle
        except BaseException:
            link.close()
            raise

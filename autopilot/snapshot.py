"""What the vehicle core reports at each tick: the one record telemetry builders read."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .control.base import Reference, VehicleState
from .mavlink.modes import Mode


@dataclass(frozen=True)
class GeoOrigin:
    """The geodetic point the local NED frame is anchored at (the plant's home option)."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float


@dataclass(frozen=True)
class Snapshot:
    """The vehicle at simulated time ``t_us`` (since boot), as the flight software sees it.

    ``state`` is None until the first HIL frame. ``landed_state`` uses MAV_LANDED_STATE values.
    ``reference`` is what the controller tracks now (None when disarmed). ``home_ned_m`` is the
    home position in the local frame (set at arming), ``origin`` anchors that frame on the globe.
    ``prearm_problems`` lists, in words, what blocks arming (empty = armable, and always
    empty while armed).
    ``failsafe_flags`` are the active failsafes (``autopilot.failsafe.Flag``).
    """

    t_us: int
    state: VehicleState | None
    armed: bool
    mode: Mode
    landed_state: int
    origin: GeoOrigin
    home_ned_m: np.ndarray
    reference: Reference | None = None
    mission_seq: int = 0
    mission_total: int = 0
    mission_state: int = 0
    controller: str = ""
    diag: dict[str, np.ndarray] = field(default_factory=dict)
    prearm_problems: tuple[str, ...] = ()
    failsafe_flags: int = 0  # failsafe.Flag bits active now
    fence_loaded: bool = False  # a FENCE plan with at least one shape is enforced

"""What the client returns and raises: typed results (``CommandAck``, ``Home``) and errors."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autopilot.mavlink.frames import geodetic_from_ned

from ..messages import enum_name


class GcsError(Exception):
    """Base class of the client's errors."""


class VehicleTimeout(GcsError, TimeoutError):
    def __init__(self, what: str):
        super().__init__(what)
        self.what = what


class CommandRefused(GcsError):
    def __init__(self, command: int, result: int, reason: str = ""):
        self.command, self.result, self.reason = command, result, reason
        self.command_name = enum_name("MAV_CMD", command)
        self.result_name = enum_name("MAV_RESULT", result)
        super().__init__(f"{self.command_name} refused: {self.result_name} ({result})"
                         + (f": {reason}" if reason else ""))


class ParamError(GcsError):
    def __init__(self, name: str, message: str, error: int | None = None):
        self.name, self.error = name, error
        super().__init__(f"parameter {name}: {message}")


class MissionError(GcsError):
    def __init__(self, message: str, result: int | None = None):
        self.result = result
        self.result_name = None if result is None else enum_name("MAV_MISSION_RESULT", result)
        super().__init__(message + (f" ({self.result_name})" if result is not None else ""))


@dataclass(frozen=True)
class CommandAck:
    command: int
    result: int
    progress: int
    result_param2: int


@dataclass(frozen=True)
class Home:
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    pos_ned_m: tuple[float, float, float]  # home in the vehicle's local frame

    def origin(self) -> tuple[float, float, float]:
        """Latitude, longitude, AMSL altitude of the local frame's origin."""
        lat, lon, alt = geodetic_from_ned(-np.asarray(self.pos_ned_m), self.lat_deg,
                                          self.lon_deg, self.alt_amsl_m)
        return float(lat), float(lon), float(alt)

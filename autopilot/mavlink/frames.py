"""Frame conventions at the MAVLink boundary: NED/FRD, ZYX Euler angles, quaternions w, x, y, z
(MAVLink's order; Rerun wants x, y, z, w and converts at its own edge). Batch-aware."""

from __future__ import annotations

import math

import numpy as np


def quat_wxyz_from_euler(euler_rad: np.ndarray) -> np.ndarray:
    """Body-to-NED rotation of ZYX Euler angles (roll, pitch, yaw) ``(..., 3)`` as unit
    quaternions ``(..., 4)`` in w, x, y, z order."""
    half = 0.5 * np.asarray(euler_rad, dtype=float)
    cr, sr = np.cos(half[..., 0]), np.sin(half[..., 0])
    cp, sp = np.cos(half[..., 1]), np.sin(half[..., 1])
    cy, sy = np.cos(half[..., 2]), np.sin(half[..., 2])
    return np.stack([cr * cp * cy + sr * sp * sy,
                     sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy], axis=-1)


def euler_from_quat_wxyz(q: np.ndarray) -> np.ndarray:
    """Inverse of ``quat_wxyz_from_euler`` (pitch in [-pi/2, pi/2])."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = (q[..., i] for i in range(4))
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1)


def euler_from_unit_quat(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """``euler_from_quat_wxyz`` of one unit quaternion in plain floats (the HIL link converts
    one per control period, where numpy's per-call cost would dominate); the same formulas,
    and tests/unit/test_frames.py checks both agree."""
    s = 2.0 * (w * y - z * x)
    return (math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y)),
            math.asin(-1.0 if s < -1.0 else 1.0 if s > 1.0 else s),
            math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def unit_quat_from_euler(roll: float, pitch: float, yaw: float
                         ) -> tuple[float, float, float, float]:
    """``quat_wxyz_from_euler`` of one attitude in plain floats (w, x, y, z); see above."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


EARTH_RADIUS_M = 6_378_137.0  # WGS-84 equatorial radius (local flat-earth map around the origin)


def geodetic_from_ned(ned_m: np.ndarray, origin_lat_deg: float, origin_lon_deg: float,
                      origin_alt_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Latitude, longitude [deg] and altitude AMSL [m] of NED points ``(..., 3)`` around an
    origin (equirectangular map; error below 1 mm over the few km a SITL flight covers)."""
    ned = np.asarray(ned_m, dtype=float)
    lat = origin_lat_deg + np.degrees(ned[..., 0] / EARTH_RADIUS_M)
    lon = origin_lon_deg + np.degrees(ned[..., 1] / (EARTH_RADIUS_M
                                                      * np.cos(np.radians(origin_lat_deg))))
    return lat, lon, origin_alt_m - ned[..., 2]


def ned_from_geodetic(lat_deg, lon_deg, alt_m, origin_lat_deg: float, origin_lon_deg: float,
                      origin_alt_m: float) -> np.ndarray:
    """Inverse of ``geodetic_from_ned``: NED ``(..., 3)`` [m] of geodetic points."""
    north = np.radians(np.asarray(lat_deg, dtype=float) - origin_lat_deg) * EARTH_RADIUS_M
    east = (np.radians(np.asarray(lon_deg, dtype=float) - origin_lon_deg) * EARTH_RADIUS_M
            * np.cos(np.radians(origin_lat_deg)))
    down = origin_alt_m - np.asarray(alt_m, dtype=float)
    return np.stack(np.broadcast_arrays(north, east, down), axis=-1)

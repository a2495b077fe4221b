"""Frame conventions at the MAVLink boundary: NED/FRD, ZYX Euler angles, quaternions w, x, y, z
(MAVLink's order; Rerun wants x, y, z, w and converts at its own edge). Batch-aware."""

from __future__ import annotations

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

"""Argument checks shared by the control blocks: bad numbers raise a clear ValueError, not NaN."""

from __future__ import annotations

import numpy as np


def finite(name: str, value) -> np.ndarray:
    """Return ``value`` as a float array; ValueError naming ``name`` if any entry is not finite."""
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        bad = int(np.size(arr) - np.count_nonzero(np.isfinite(arr)))
        raise ValueError(f"{name} must be finite; {bad} of {arr.size} entries are NaN or inf")
    return arr


def positive(name: str, value) -> np.ndarray:
    """Return ``value`` as a float array; ValueError unless every entry is finite and > 0."""
    arr = finite(name, value)
    if not np.all(arr > 0.0):
        raise ValueError(f"{name} must be > 0, got min {arr.min()!r}")
    return arr


def nonnegative(name: str, value) -> np.ndarray:
    """Return ``value`` as a float array; ValueError unless every entry is finite and >= 0."""
    arr = finite(name, value)
    if not np.all(arr >= 0.0):
        raise ValueError(f"{name} must be >= 0, got min {arr.min()!r}")
    return arr


def same_shape(name: str, arr: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """Raise ValueError unless ``arr`` has exactly ``shape`` (the state shape fixed at reset)."""
    if arr.shape != shape:
        raise ValueError(f"{name} has shape {arr.shape}, expected {shape} (the shape set at reset)")
    return arr

"""Quaternion conventions at the MAVLink boundary."""

import numpy as np

from autopilot.mavlink.frames import (euler_from_quat_wxyz, euler_from_unit_quat,
                                      quat_wxyz_from_euler, unit_quat_from_euler)


def _rotation_zyx(phi, theta, psi):
    c, s = np.cos, np.sin
    return np.array([
        [c(theta) * c(psi), s(phi) * s(theta) * c(psi) - c(phi) * s(psi),
         c(phi) * s(theta) * c(psi) + s(phi) * s(psi)],
        [c(theta) * s(psi), s(phi) * s(theta) * s(psi) + c(phi) * c(psi),
         c(phi) * s(theta) * s(psi) - s(phi) * c(psi)],
        [-s(theta), s(phi) * c(theta), c(phi) * c(theta)]])


def _rotation_of(q):
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def test_quaternion_is_the_body_to_ned_rotation_and_round_trips(rng):
    euler = rng.uniform([-1.5, -1.4, -3.1], [1.5, 1.4, 3.1], size=(200, 3))
    q = quat_wxyz_from_euler(euler)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-12)
    for e, qi in zip(euler[:20], q[:20]):
        np.testing.assert_allclose(_rotation_of(qi), _rotation_zyx(*e), atol=1e-12)
    np.testing.assert_allclose(euler_from_quat_wxyz(q), euler, atol=1e-9)


def test_plain_float_conversions_of_one_attitude_agree_with_the_batch_ones(rng):
    """The HIL link's per-step conversions are the batch formulas on floats: same results,
    including pitch at the +-90 deg singularity where rounding pushes the sine past 1."""
    euler = np.vstack([rng.uniform([-3.1, -1.55, -3.1], [3.1, 1.55, 3.1], size=(500, 3)),
                       [[0.3, np.pi / 2, 0.2], [-0.1, -np.pi / 2, 1.0]]])
    q = quat_wxyz_from_euler(euler)
    q_plain = np.array([unit_quat_from_euler(*e) for e in euler])
    np.testing.assert_allclose(q_plain, q, rtol=0, atol=1e-15)
    back = np.array([euler_from_unit_quat(*qi) for qi in q])
    np.testing.assert_allclose(back, euler_from_quat_wxyz(q), rtol=0, atol=1e-12)


def test_geodetic_and_ned_round_trip_and_scale():
    from autopilot.mavlink.frames import geodetic_from_ned, ned_from_geodetic
    origin = (47.397742, 8.545594, 488.0)
    ned = np.array([[20.0, -35.0, -10.0], [0.0, 0.0, 0.0], [1500.0, 800.0, 5.0]])
    lat, lon, alt = geodetic_from_ned(ned, *origin)
    np.testing.assert_allclose(ned_from_geodetic(lat, lon, alt, *origin), ned, atol=1e-9)
    assert alt[0] == 498.0
    # one degree of latitude is about 111.3 km
    assert ned_from_geodetic(origin[0] + 1.0, origin[1], origin[2], *origin)[0] == \
        np.radians(1.0) * 6_378_137.0

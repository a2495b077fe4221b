"""What differs between pymavlink releases is handled by what the installed dialect offers
(the project dialect is generated from the installed pymavlink's XML): SET_ATTITUDE_TARGET's
``thrust_body`` extension, in some MAVLink versions and in none of pymavlink 2.4.40 .. 2.4.50,
made ``heli-gcs fly-scenario cja2018_flapping`` crash with 2.4.50."""

from __future__ import annotations

import numpy as np
import pymavlink

from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.codec import make_codec, parse
from autopilot.mavlink.frames import quat_wxyz_from_euler
from gcs_tools.client import attitude_target, zero_extensions


def test_an_attitude_target_encodes_and_decodes_with_the_installed_pymavlink():
    gcs, vehicle = make_codec(255, 190), make_codec(1, 1)
    euler = [0.2, -0.1, 0.05]
    msg = attitude_target(gcs, 1, 1, 1234, euler, thrust=0.6)
    (got,), bad = parse(vehicle, msg.pack(gcs))
    assert bad == 0 and got.get_type() == "SET_ATTITUDE_TARGET", pymavlink.__version__
    assert got.time_boot_ms == 1234 and got.thrust == np.float32(0.6)
    np.testing.assert_allclose(got.q, quat_wxyz_from_euler(np.array(euler)), atol=1e-7)
    assert not got.type_mask & d.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
    ignored = attitude_target(gcs, 1, 1, 0, euler)  # thrust None: masked out
    assert ignored.type_mask & d.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE


class _WithThrustBody:
    """SET_ATTITUDE_TARGET as the MAVLink versions with the extension declare it."""

    fieldnames = ["time_boot_ms", "target_system", "target_component", "type_mask", "q",
                  "body_roll_rate", "body_pitch_rate", "body_yaw_rate", "thrust", "thrust_body"]
    ordered_fieldnames = ["time_boot_ms", "q", "body_roll_rate", "body_pitch_rate",
                          "body_yaw_rate", "thrust", "target_system", "target_component",
                          "type_mask", "thrust_body"]
    fieldtypes = ["uint32_t", "uint8_t", "uint8_t", "uint8_t", "float", "float", "float",
                  "float", "float", "float"]
    array_lengths = [0, 4, 0, 0, 0, 0, 0, 0, 0, 3]


def test_an_extension_the_caller_does_not_give_is_zero_filled_with_its_shape():
    given = dict.fromkeys(_WithThrustBody.fieldnames[:-1], 0)
    assert zero_extensions(_WithThrustBody, given) == {"thrust_body": [0.0, 0.0, 0.0]}
    installed = d.MAVLink_set_attitude_target_message
    assert zero_extensions(installed, dict.fromkeys(installed.fieldnames)) == {}


def test_the_tests_run_with_a_pymavlink_the_project_allows():
    """pyproject.toml names the releases the tests passed with; a run with another one says
    so here first rather than failing obscurely wherever a message differs."""
    import tomllib
    from pathlib import Path

    from packaging.requirements import Requirement

    pyproject = Path(__file__).resolve().parents[2] / "pyproject.toml"
    deps = tomllib.loads(pyproject.read_text())["project"]["dependencies"]
    req = next(Requirement(r) for r in deps if Requirement(r).name == "pymavlink")
    assert req.specifier.contains(pymavlink.__version__), (
        f"pymavlink {pymavlink.__version__} installed; pyproject.toml allows {req.specifier}")

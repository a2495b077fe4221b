"""HELI_PPF_STATE carries the saturation-aware variant's bound widening (extension field
``bound_widening``) without changing what older receivers decode."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from pymavlink.generator import mavparse

from autopilot.control.base import Reference
from autopilot.control.registry import make_controller
from autopilot.mavlink.codec import DIALECT_XML, dialect as d
from autopilot.protocol import telemetry as tm
from protocol_link import link  # noqa: F401  (fixture)
from test_telemetry import snap, state, wire


def _climb(name: str, z_d_m: float, steps: int):
    """``name`` on the 2018 model, at rest at z = 0 with the reference z_d_m above, after
    ``steps`` updates at 1 kHz: (diag values)."""
    x = state()
    ref = Reference(np.array([0.0, 0.0, -z_d_m]), np.zeros(3), np.zeros(3), np.zeros(3),
                    np.zeros(3), np.zeros(3))
    c = make_controller(name, "flapping_attitude")
    c.reset(0.0, x)
    for k in range(steps):
        _, diag = c.update(k * 1e-3, x, ref)
    return diag.values


def test_the_variants_widening_goes_out_beside_the_prescribed_bound(link):
    # GIVEN ppc_nn_sat after a few updates of a 14 m climb (initial |e| / rho = 0.93: the
    # collective saturates where the bound is endangered, so the height bound widens)
    g = _climb("ppc_nn_sat", 14.0, 5)
    assert g["widen_z_m"] > 0.0
    # WHEN its HELI_PPF_STATE is sent and decoded
    (ppf,) = [wire(link, m) for m in tm.build(d.MAVLINK_MSG_ID_HELI_PPF_STATE,
                                               snap(diag=g), tm.TelemetryContext())]
    # THEN the bound is the paper's rho and bound_widening the widening, per channel
    keys = ("widen_z_m", "widen_phi_rad", "widen_theta_rad", "widen_psi_rad")
    assert list(ppf.bound_widening) == pytest.approx([float(g[k]) for k in keys], rel=1e-6)
    assert ppf.bound[0] == pytest.approx(float(g["rho_z_m"]), rel=1e-6)
    assert ppf.bound_widening[1:] == [0.0, 0.0, 0.0]


def test_controllers_without_a_widening_send_nan():
    for name in ("ppc_nn", "backstepping"):
        g = _climb(name, 14.0, 3)
        (msg,) = tm.build(d.MAVLINK_MSG_ID_HELI_PPF_STATE, snap(diag=g), tm.TelemetryContext())
        assert all(math.isnan(v) for v in msg.bound_widening), name


def test_the_extension_leaves_the_message_as_older_receivers_know_it(tmp_path):
    # GIVEN the dialect without the extension (what a receiver generated before it knows)
    xml = DIALECT_XML.read_text()
    old = re.sub(r'(<message id="52701".*?)\s*<extensions/>.*?(</message>)', r"\1\2", xml,
                 flags=re.S)
    assert old != xml and "bound_widening" not in old
    path = tmp_path / "old.xml"
    path.write_text(old)
    (before,) = [m for m in mavparse.MAVXML(str(path), mavparse.PROTOCOL_2_0).message
                 if m.name == "HELI_PPF_STATE"]
    # THEN the message id, CRC extra and base length are unchanged: the old receiver decodes
    # the base fields and ignores the extension, as MAVLink 2 extensions are meant to be
    msg = d.MAVLink_heli_ppf_state_message
    assert msg.id == before.id and msg.crc_extra == before.crc_extra
    assert sum(f.wire_length for f in before.fields) == msg.unpacker.size - 16

"""What ``heli-gcs fly-scenario`` records and reports, without a vehicle: messages become
series on the control instants (ms-stamped standard messages on the instant at or after their
stamp), gaps are NaN and counted, the file round-trips, the report is per channel with its
unit; and a quiet link is heard without starting a ``--wait-gcs`` SITL's clock."""

from __future__ import annotations

import math
import socket
import time

import numpy as np
import pytest

from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.codec import make_codec, parse
from gcs_tools.link import Link
from gcs_tools.scenario_flight import load_reference, reference_message
from gcs_tools.scenario_record import Recorder, load_recording, report, save_recording

NAN8 = [math.nan] * 8


def _decoded(msg):
    tx, rx = make_codec(1, 1), make_codec(255, 190)
    (m,), _ = parse(rx, msg.pack(tx))
    return m


def _flight(rec: Recorder, period_us: int, n: int):
    """A fake vehicle: e (m) rising along the bound, flapping a = 0.1 sin, PPF ratio 0.5."""
    for k in range(n):
        t = k * period_us
        rec.add(_decoded(d.MAVLink_attitude_message(t // 1000, 0.01 * k, 0.0, 0.0, 0, 0, 0)))
        rec.add(_decoded(d.MAVLink_local_position_ned_message(t // 1000, 0.0, 0.5 * k, -10.0,
                                                               0, 0, 0)))
        rec.add(_decoded(d.MAVLink_heli_rotor_state_message(t, 0.1 * math.sin(k), 0.0,
                                                            [1.0, 2.0, 3.0, 4.0])))
        lower, upper, margin = list(NAN8), list(NAN8), list(NAN8)
        lower[1], upper[1], margin[1] = -5.0, 5.0, 5.0 - 0.5 * k
        lower[6], upper[6], margin[6] = -0.3, 0.3, 0.3 - abs(0.1 * math.sin(k))
        rec.add(_decoded(d.MAVLink_heli_safety_state_message(t, NAN8, lower, upper, margin,
                                                             [0] * 8)))
        rec.add(_decoded(d.MAVLink_heli_ppf_state_message(
            t, [0.5, 0.01, 0.0, 0.0], [1.0, 0.1, 0.1, 0.1], [0.0, 0.0], [0.2, 0.2], NAN8[:3])))


def test_messages_become_series_on_the_control_instants(tmp_path):
    period = 4000  # the cave's 250 Hz: ATTITUDE's time_boot_ms 4, 8, ... on instants 4000, ...
    rec = Recorder(period)
    _flight(rec, period, 13)
    ref = load_reference("ma2023_cave")
    for k in range(13):
        rec.add_reference(k * period, ref.sample(k * period * 1e-6))
    t_us = np.arange(14) * period  # one instant more than flown: missing everywhere
    a = rec.arrays(t_us)
    assert a["euler_rad"][12, 0] == pytest.approx(0.12) and np.isnan(a["euler_rad"][13]).all()
    assert a["pos_ned_m"][4, 1] == 2.0 and a["margin_pos_e_m"][4] == 3.0
    assert np.isnan(a["margin_pos_n_m"]).all() and a["lower_flap_a_rad"][0] == np.float32(-0.3)
    assert a["ppf_err_z_m"][0] == 0.5 and a["ppf_rho_euler_rad"].shape == (14, 3)
    assert a["ref_pos_ned_m"][5, 0] == pytest.approx(ref.sample(0.02)["ref_pos_ned_m"][0],
                                                     rel=1e-7)
    assert rec.missing(t_us) == {k: 1 for k in ("ATTITUDE", "LOCAL_POSITION_NED",
                                               "HELI_ROTOR_STATE", "HELI_SAFETY_STATE",
                                               "HELI_PPF_STATE", "reference")}
    path = save_recording(tmp_path / "r.npz", a, period, {"scenario": "x"})
    back, period_back, meta = load_recording(path)
    assert period_back == period and meta == {"scenario": "x"}
    np.testing.assert_array_equal(back["margin_pos_e_m"], a["margin_pos_e_m"])


def test_the_report_is_per_channel_with_units():
    period = 1000
    rec = Recorder(period)
    _flight(rec, period, 12)
    ref = load_reference("ma2023_cave")
    for k in range(12):
        rec.add_reference(k * period, ref.sample(k * period * 1e-6))
    r = report(rec.arrays(np.arange(12) * period), ref.channels, period)
    margins = {s.name: s for s in r.margins}
    assert set(margins) == {"pos_e_m", "flap_a_rad"}  # only what is constrained
    pos_e = margins["pos_e_m"]
    assert (pos_e.unit, pos_e.value, pos_e.at_s) == ("m", -0.5, 0.011)
    assert pos_e.violated_s == pytest.approx(0.001)  # one period below 0 (5 - 0.5 * 11 < 0)
    assert margins["flap_a_rad"].unit == "rad" and margins["flap_a_rad"].violated_s == 0.0
    assert {s.name: s.value for s in r.ppf_ratios} == pytest.approx(
        {"z": 0.5, "phi": 0.1, "theta": 0.0, "psi": 0.0})
    peaks = {s.name: s.value for s in r.flapping_peaks}
    assert peaks["a"] == pytest.approx(max(abs(0.1 * math.sin(k)) for k in range(12)), rel=1e-6)
    tracking = {s.name: s for s in r.tracking}
    assert tracking["pos_e_m"].unit == "m" and tracking["psi_rad"].unit == "rad"
    assert "phi_rad" not in tracking  # the cave references no roll
    text = "\n".join(r.lines())
    assert "margin pos_e_m    min -0.5000 m at t = 0.011 s: VIOLATED for 0.001 s" in text


def test_the_reference_message_carries_the_whole_reference():
    ref = load_reference("cja2018_flapping")
    sample = ref.sample(2.05)
    m = _decoded(reference_message(make_codec(255, 190), 1, 1, 2_050_000, sample, end=True))
    assert m.time_usec == 2_050_000 and m.flags & d.HELI_REFERENCE_FLAGS_END
    assert list(m.euler_acc) == pytest.approx(list(sample["ref_euler_acc_radps2"]), rel=1e-6)
    assert list(m.pos_ned) == [0.0, 0.0, -10.0]


def test_a_quiet_link_pings_until_it_starts_its_heartbeat():
    """Heard (the autopilot answers a PING's sender), but no HEARTBEAT: a SITL started with
    --wait-gcs keeps its clock at 0 until ``start_heartbeat``."""
    ap = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ap.bind(("127.0.0.1", 0))
    ap.settimeout(3.0)
    codec = make_codec(1, 1)

    def next_kind():
        data, _ = ap.recvfrom(4096)
        return parse(codec, data)[0][0].get_type()

    with Link(f"udpout:127.0.0.1:{ap.getsockname()[1]}", quiet=True) as link:
        assert next_kind() == "PING"
        t0 = time.monotonic()
        link.start_heartbeat()
        assert next_kind() == "HEARTBEAT" and time.monotonic() - t0 < 0.5
    ap.close()

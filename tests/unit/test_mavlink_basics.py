"""The generated dialect codec, the instance port rule, the clocks."""

import math

import pytest

from autopilot.clock import FakeClock
from autopilot.mavlink.codec import dialect, make_codec, parse
from autopilot.mavlink.ports import Ports


def test_dialect_messages_round_trip_through_the_generated_codec():
    tx, rx = make_codec(1, 1), make_codec(255, 190)
    msg = tx.heli_safety_state_encode(5_000_000, [0.1] * 8, [-1.0] * 8, [1.0] * 8,
                                      [0.5] * 7 + [math.nan], [3] * 8)
    got = rx.parse_buffer(msg.pack(tx))
    assert len(got) == 1 and got[0].get_type() == "HELI_SAFETY_STATE"
    assert got[0].time_usec == 5_000_000 and got[0].spa_case == [3] * 8
    assert math.isnan(got[0].margin[7])
    assert got[0].get_srcSystem() == 1
    # the standard-modes messages of development.xml are there too
    assert hasattr(dialect, "MAVLink_available_modes_message")


def test_bad_bytes_are_skipped_not_raised():
    tx, rx = make_codec(1, 1), make_codec(255, 190)
    good = tx.heartbeat_encode(dialect.MAV_TYPE_HELICOPTER, dialect.MAV_AUTOPILOT_GENERIC, 0, 0,
                               0).pack(tx)
    broken = bytearray(good)
    broken[-1] ^= 0xFF  # wrong CRC
    good_msgs, bad = parse(rx, bytes(broken) + b"\x00garbage")
    assert good_msgs == [] and bad >= 1
    got, bad = parse(rx, good)
    assert bad == 0 and [m.get_type() for m in got] == ["HEARTBEAT"]


@pytest.mark.parametrize("n", [0, 1, 7])
def test_instance_ports_follow_the_px4_rule(n):
    p = Ports(n)
    assert (p.sysid, p.hil, p.gcs_local, p.gcs_remote, p.api_local, p.api_remote) == (
        n + 1, 4560 + n, 18570 + n, 14550, 14580 + n, 14540 + n)
    assert f":{p.hil}" in p.table()
    with pytest.raises(ValueError):
        Ports(-1)


def test_fake_clock_moves_only_when_told():
    c = FakeClock(10.0)
    c.sleep(0.5)
    c.advance(1.0)
    assert c.now_s() == 11.5
    with pytest.raises(ValueError):
        c.advance(-1.0)

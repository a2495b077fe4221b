"""What the ground tools read out of a vehicle's messages (``gcs_tools.messages``), the
setpoint a script sends (``gcs_tools.client.position_target``) and a subscription read until a
deadline (``Subscription.until``): messages encoded and decoded by the project codec, and for
the last, sent between two real links over loopback UDP."""

from __future__ import annotations

import itertools
import time

import pytest

from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.codec import make_codec, parse
from autopilot.mavlink.modes import MODE_TABLE, Mode, custom_mode
from autopilot.mavlink.ports import Ports
from gcs_tools import messages
from gcs_tools.client import position_target
from gcs_tools.link import Link
from tests.e2e.launch import free_instance

GCS, VEHICLE = make_codec(255, 190), make_codec(1, 1)


def _over_the_wire(msg, sender=VEHICLE):
    (got,), bad = parse(GCS if sender is VEHICLE else VEHICLE, msg.pack(sender))
    assert bad == 0
    return got


def test_every_mode_reads_back_from_a_heartbeat_in_both_custom_mode_layouts():
    for row, (identity, autopilot) in itertools.product(
            MODE_TABLE, [("px4", d.MAV_AUTOPILOT_PX4),
                         ("ardupilot", d.MAV_AUTOPILOT_ARDUPILOTMEGA)]):
        for armed in (False, True):
            hb = _over_the_wire(VEHICLE.heartbeat_encode(
                d.MAV_TYPE_HELICOPTER, autopilot,
                d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                | (d.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0),
                custom_mode(row.mode, identity), d.MAV_STATE_ACTIVE))
            assert messages.identity(hb) == identity
            shared = identity == "ardupilot" and row.mode is Mode.TAKEOFF  # GUIDED (4)
            assert messages.mode(hb) is (Mode.OFFBOARD if shared else row.mode)
            assert messages.armed(hb) is armed
    assert messages.mode(None) is None and not messages.armed(None)


def test_mode_names_are_ours_or_what_other_stacks_call_them_and_a_bad_one_lists_them():
    assert messages.parse_mode(" hold ") is Mode.HOLD
    assert messages.parse_mode("LOITER") is Mode.HOLD
    assert messages.parse_mode("AUTO") is Mode.MISSION
    assert messages.parse_mode(Mode.RTL) is Mode.RTL
    with pytest.raises(ValueError) as err:
        messages.parse_mode("ACRO")
    assert all(r.mode.value in str(err.value) for r in MODE_TABLE) and "LOITER" in str(err.value)


def test_a_long_statustext_in_chunks_is_joined_and_separate_texts_are_kept_apart():
    long = "CTL_RATE_HZ: reboot required to apply " + "x" * 40  # more than one 50-char chunk
    chunks = [long[i:i + 50] for i in range(0, len(long), 50)]
    sent = ([VEHICLE.statustext_encode(d.MAV_SEVERITY_WARNING, c.encode(), 7, i)
             for i, c in enumerate(chunks)]
            + [VEHICLE.statustext_encode(d.MAV_SEVERITY_INFO, b"armed", 0, 0)])
    got = [_over_the_wire(m) for m in sent]
    assert messages.join_statustext(got) == f"{long}; armed"
    assert messages.text(b"CTL_HZ\x00\x00") == "CTL_HZ"
    assert messages.enum_name("MAV_RESULT", d.MAV_RESULT_DENIED) == "MAV_RESULT_DENIED"
    assert messages.enum_short("MAV_RESULT", d.MAV_RESULT_DENIED) == "DENIED"
    assert messages.enum_name("MAV_RESULT", 250) == "MAV_RESULT 250"


def test_a_position_target_ignores_exactly_what_the_script_left_out():
    given = {"pos_ned_m": ([1.0, 2.0, -3.0], "X Y Z"),
             "vel_ned_mps": ([0.5, 0.0, 0.1], "VX VY VZ"),
             "acc_ned_mps2": ([0.0, 0.2, 0.0], "AX AY AZ"), "yaw_rad": (0.7, "YAW")}
    for keep in itertools.product([False, True], repeat=4):
        kwargs = {k: (v if kept else None) for (k, (v, _)), kept in zip(given.items(), keep)}
        got = _over_the_wire(position_target(GCS, 1, 1, 4321, **kwargs), sender=GCS)
        ignored = {name for (_, (_, bits)), kept in zip(given.items(), keep) if not kept
                   for name in bits.split()} | {"YAW_RATE"}
        for name in "X Y Z VX VY VZ AX AY AZ YAW YAW_RATE".split():
            bit = getattr(d, f"POSITION_TARGET_TYPEMASK_{name}_IGNORE")
            assert bool(got.type_mask & bit) == (name in ignored), (kwargs, name)
        if kwargs["pos_ned_m"] is not None:
            assert [got.x, got.y, got.z] == pytest.approx(kwargs["pos_ned_m"])
        if kwargs["vel_ned_mps"] is not None:
            assert [got.vx, got.vy, got.vz] == pytest.approx(kwargs["vel_ned_mps"])
        if kwargs["acc_ned_mps2"] is not None:
            assert [got.afx, got.afy, got.afz] == pytest.approx(kwargs["acc_ned_mps2"])
        assert got.time_boot_ms == 4321 and got.coordinate_frame == d.MAV_FRAME_LOCAL_NED


def test_a_subscription_read_until_a_deadline_gets_what_came_and_stops_when_it_moves():
    port = Ports(free_instance(53)).api_remote  # where a ground script listens
    with Link(f"udpin:127.0.0.1:{port}", heartbeat=False) as ground, \
            Link(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1,
                 heartbeat=False) as vehicle, \
            ground.subscribe("STATUSTEXT") as sub:
        for i in range(3):
            vehicle.send(vehicle.mav.statustext_encode(d.MAV_SEVERITY_INFO, f"t{i}".encode(),
                                                       0, 0))
        t0 = time.monotonic()
        got = [messages.text(m.text) for m in sub.until(t0 + 1.0)]
        waited_s = time.monotonic() - t0
        assert got == ["t0", "t1", "t2"]
        assert 0.9 <= waited_s < 2.0  # to the deadline, not past it

        deadline = time.monotonic() + 30.0
        vehicle.send(vehicle.mav.statustext_encode(d.MAV_SEVERITY_INFO, b"last", 0, 0))
        t0 = time.monotonic()
        for msg in sub.until(lambda: deadline):
            deadline = time.monotonic()  # the caller moves its deadline: the read ends
        assert messages.text(msg.text) == "last" and time.monotonic() - t0 < 5.0

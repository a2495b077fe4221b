"""COMMAND_LONG / COMMAND_INT over the real codec: exactly one ACK per command, addressed to the
sender; unknown, raising, refused and retried commands; the protocol-level commands."""

import math

import pytest

from autopilot.mavlink.codec import dialect as d
from autopilot.protocol.commands import CommandDispatcher
from autopilot.protocol.streams import StreamScheduler
from protocol_link import link, make_link  # noqa: F401  (fixtures)

NAN = math.nan


def long(link, command, *params, confirmation=0, target=(1, 1)):
    p = list(params) + [NAN] * (7 - len(params))
    return link.encode("command_long", *target, command, confirmation, *p)


def acks(link):
    return link.take("COMMAND_ACK")


@pytest.fixture
def calls():
    return []


@pytest.fixture
def dispatcher(link, calls):
    streams = StreamScheduler()

    def builder(message_id, params):
        return [d.MAVLink_autopilot_version_message(0, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0,
                                                    0, 42, [0] * 18)] if message_id == 148 else []

    disp = CommandDispatcher(link.send, streams=streams, message_builder=builder)

    def arm(now_s, cmd):
        calls.append(("arm", now_s, cmd.p1, cmd.p2))
        return d.MAV_RESULT_ACCEPTED, ""

    def boom(now_s, cmd):
        raise RuntimeError("handler bug")

    def takeoff(now_s, cmd):
        calls.append(("takeoff", cmd.p7))
        return d.MAV_RESULT_DENIED, "pre-arm: no GPS"

    def reposition(now_s, cmd):
        calls.append(("reposition", cmd.frame, cmd.x, cmd.y, cmd.p7, cmd.p4))
        return d.MAV_RESULT_ACCEPTED, ""

    disp.register(d.MAV_CMD_COMPONENT_ARM_DISARM, arm, {"p1": (0, 1)})
    disp.register(d.MAV_CMD_NAV_LAND, boom)
    disp.register(d.MAV_CMD_NAV_TAKEOFF, takeoff)
    disp.register(d.MAV_CMD_DO_REPOSITION, reposition, forms=("int",))
    return disp


def test_every_command_gets_exactly_one_ack_addressed_to_the_sender(link, dispatcher, calls):
    commands = [d.MAV_CMD_COMPONENT_ARM_DISARM, d.MAV_CMD_NAV_LAND, d.MAV_CMD_NAV_TAKEOFF,
                31999, d.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, d.MAV_CMD_DO_REPOSITION]
    for i, c in enumerate(commands):
        dispatcher.on_message(float(i), long(link, c, 1.0))
        got = acks(link)
        assert len(got) == 1, c
        assert got[0].command == c
        assert (got[0].target_system, got[0].target_component) == (245, 190)
    assert dispatcher.acks_sent == len(commands)


def test_arm_with_nan_params_reads_them_as_unset(link, dispatcher, calls):
    dispatcher.on_message(2.5, long(link, d.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
    (ack,) = acks(link)
    assert ack.result == d.MAV_RESULT_ACCEPTED
    assert calls == [("arm", 2.5, 1.0, None)]


def test_unknown_command_is_unsupported(link, dispatcher):
    dispatcher.on_message(0.0, long(link, 31999))
    (ack,) = acks(link)
    assert ack.result == d.MAV_RESULT_UNSUPPORTED


def test_reboot_is_unsupported(link, dispatcher):
    dispatcher.on_message(0.0, long(link, d.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1.0))
    (ack,) = acks(link)
    assert ack.result == d.MAV_RESULT_UNSUPPORTED


def test_a_raising_handler_gives_failed_and_is_counted(link, dispatcher):
    dispatcher.on_message(0.0, long(link, d.MAV_CMD_NAV_LAND))
    (ack,) = acks(link)
    assert ack.result == d.MAV_RESULT_FAILED and dispatcher.errors == 1


@pytest.mark.parametrize("p1", [math.inf, 2.0, -1.0])
def test_infinite_or_out_of_range_values_are_denied_with_a_reason(link, dispatcher, calls, p1):
    dispatcher.on_message(0.0, long(link, d.MAV_CMD_COMPONENT_ARM_DISARM, p1))
    (ack,) = acks(link)
    assert ack.result == d.MAV_RESULT_DENIED and calls == []
    text = "".join(t.text for t in link.take("STATUSTEXT"))
    assert "p1" in text


def test_handler_refusal_reason_is_sent_as_statustext(link, dispatcher):
    dispatcher.on_message(0.0, long(link, d.MAV_CMD_NAV_TAKEOFF, *[NAN] * 6, 10.0))
    (ack,) = acks(link)
    assert ack.result == d.MAV_RESULT_DENIED
    (text,) = link.take("STATUSTEXT")
    assert text.text == "pre-arm: no GPS" and text.severity == d.MAV_SEVERITY_WARNING


def test_a_retry_is_acked_again_without_running_twice(link, dispatcher, calls):
    # GIVEN an arm command whose ACK the GCS did not get
    dispatcher.on_message(0.0, long(link, d.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
    first = acks(link)
    # WHEN it resends with confirmation 1 within the window
    dispatcher.on_message(0.5, long(link, d.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, confirmation=1))
    # THEN it gets the same result once more, and the vehicle acted once
    second = acks(link)
    assert len(second) == 1 and second[0].result == first[0].result
    assert len(calls) == 1
    # AND a fresh command (confirmation 0) or one long after runs again
    dispatcher.on_message(0.6, long(link, d.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
    dispatcher.on_message(10.0, long(link, d.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, confirmation=2))
    assert len(acks(link)) == 2 and len(calls) == 3


def test_command_int_reaches_its_handler_with_position(link, dispatcher, calls):
    msg = link.encode("command_int", 1, 1, d.MAV_FRAME_GLOBAL_INT, d.MAV_CMD_DO_REPOSITION, 0, 0,
                      -1.0, 1.0, 0.0, 0.5, 473977420, 85455940, 520.0)
    dispatcher.on_message(0.0, msg)
    (ack,) = acks(link)
    assert ack.result == d.MAV_RESULT_ACCEPTED
    assert calls == [("reposition", d.MAV_FRAME_GLOBAL_INT, 473977420, 85455940, 520.0, 0.5)]
    # the same command as COMMAND_LONG is refused with COMMAND_INT_ONLY
    dispatcher.on_message(0.0, long(link, d.MAV_CMD_DO_REPOSITION))
    (ack,) = acks(link)
    assert ack.result == d.MAV_RESULT_COMMAND_INT_ONLY


def test_command_int_with_latitude_out_of_range_is_denied(link, dispatcher, calls):
    msg = link.encode("command_int", 1, 1, d.MAV_FRAME_GLOBAL_INT, d.MAV_CMD_DO_REPOSITION, 0, 0,
                      NAN, NAN, NAN, NAN, 950000000, 0, 500.0)
    dispatcher.on_message(0.0, msg)
    (ack,) = acks(link)
    assert ack.result == d.MAV_RESULT_DENIED and calls == []


def test_commands_for_another_system_are_not_ours(link, dispatcher, calls):
    dispatcher.on_message(0.0, long(link, d.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, target=(2, 1)))
    dispatcher.on_message(0.0, long(link, d.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, target=(1, 154)))
    assert link.take() == [] and calls == []
    dispatcher.on_message(0.0, long(link, d.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, target=(0, 0)))
    assert len(acks(link)) == 1  # broadcast is ours


def test_request_message_acks_then_sends_the_message(link, dispatcher):
    for cmd, p1 in ((d.MAV_CMD_REQUEST_MESSAGE, 148.0),
                    (d.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1.0)):
        dispatcher.on_message(0.0, long(link, cmd, p1))
        got = link.take()
        assert [m.get_type() for m in got] == ["COMMAND_ACK", "AUTOPILOT_VERSION"]
        assert got[0].result == d.MAV_RESULT_ACCEPTED and got[1].uid == 42
    dispatcher.on_message(0.0, long(link, d.MAV_CMD_REQUEST_MESSAGE, 12345.0))
    (ack,) = acks(link)
    assert ack.result == d.MAV_RESULT_DENIED


def test_set_and_get_message_interval(link, dispatcher):
    att = d.MAVLINK_MSG_ID_ATTITUDE
    dispatcher.on_message(0.0, long(link, d.MAV_CMD_SET_MESSAGE_INTERVAL, att, 100000.0))
    (ack,) = acks(link)
    assert ack.result == d.MAV_RESULT_ACCEPTED
    assert dispatcher.streams.interval_us(att) == 100000
    dispatcher.on_message(0.0, long(link, d.MAV_CMD_GET_MESSAGE_INTERVAL, att))
    got = link.take()
    assert [m.get_type() for m in got] == ["COMMAND_ACK", "MESSAGE_INTERVAL"]
    assert (got[1].message_id, got[1].interval_us) == (att, 100000)
    # REQUEST_MESSAGE(MESSAGE_INTERVAL, p2 = id) answers the same
    dispatcher.on_message(0.0, long(link, d.MAV_CMD_REQUEST_MESSAGE, 244.0, att))
    got = link.take()
    assert got[1].get_type() == "MESSAGE_INTERVAL" and got[1].interval_us == 100000
    # an interval below -1 is refused
    dispatcher.on_message(0.0, long(link, d.MAV_CMD_SET_MESSAGE_INTERVAL, att, -5.0))
    (ack,) = acks(link)
    assert ack.result == d.MAV_RESULT_DENIED


def test_get_home_position_is_answered_through_the_builder(link, make_link):
    def builder(mid, params):
        return [d.MAVLink_home_position_message(0, 0, 0, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0, 0)] \
            if mid == d.MAVLINK_MSG_ID_HOME_POSITION else []

    disp = CommandDispatcher(link.send, message_builder=builder)
    disp.on_message(0.0, long(link, d.MAV_CMD_GET_HOME_POSITION))
    assert [m.get_type() for m in link.take()] == ["COMMAND_ACK", "HOME_POSITION"]


def test_a_retried_request_message_is_answered_again_in_full(link, dispatcher):
    dispatcher.on_message(0.0, long(link, d.MAV_CMD_REQUEST_MESSAGE, 148.0))
    dispatcher.on_message(0.5, long(link, d.MAV_CMD_REQUEST_MESSAGE, 148.0, confirmation=1))
    assert [m.get_type() for m in link.take()] == ["COMMAND_ACK", "AUTOPILOT_VERSION"] * 2

"""The stream scheduler over fake time: default rates, SET_MESSAGE_INTERVAL (rate, off,
default) through the command protocol, MESSAGE_INTERVAL, no bursts after a pause."""

import math

import pytest

from autopilot.clock import FakeClock
from autopilot.mavlink.codec import dialect as d
from autopilot.protocol.commands import CommandDispatcher
from autopilot.protocol.streams import DEFAULT_RATES_HZ, StreamScheduler
from protocol_link import link, make_link  # noqa: F401  (fixtures)

ATT, HB, ESS = (d.MAVLINK_MSG_ID_ATTITUDE, d.MAVLINK_MSG_ID_HEARTBEAT,
                d.MAVLINK_MSG_ID_EXTENDED_SYS_STATE)


def count_over(sched, clock, duration_s, step_s=0.004):
    counts = {}
    for _ in range(int(round(duration_s / step_s))):
        clock.advance(step_s)
        for mid in sched.due(clock.now_s()):
            counts[mid] = counts.get(mid, 0) + 1
    return counts


def test_defaults_follow_the_checklist():
    r = DEFAULT_RATES_HZ
    assert r[HB] == 1 and r[d.MAVLINK_MSG_ID_SYS_STATUS] >= 1
    for mid in (ATT, d.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, d.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                d.MAVLINK_MSG_ID_GLOBAL_POSITION_INT):
        assert r[mid] >= 10
    assert 1 <= r[d.MAVLINK_MSG_ID_GPS_RAW_INT] <= 5 and 1 <= r[ESS] <= 5
    assert r[d.MAVLINK_MSG_ID_VFR_HUD] == 4
    for mid in (d.MAVLINK_MSG_ID_BATTERY_STATUS, d.MAVLINK_MSG_ID_MISSION_CURRENT,
                d.MAVLINK_MSG_ID_SYSTEM_TIME):
        assert r[mid] == 1


def test_default_rates_over_fake_time():
    clock, sched = FakeClock(), StreamScheduler()
    counts = count_over(sched, clock, 10.0)
    assert counts[HB] == pytest.approx(10, abs=1)
    assert counts[ATT] == pytest.approx(200, abs=2)
    assert counts[d.MAVLINK_MSG_ID_VFR_HUD] == pytest.approx(40, abs=1)


def test_set_message_interval_rate_off_and_default_through_commands(link):
    clock, sched = FakeClock(), StreamScheduler()
    disp = CommandDispatcher(link.send, streams=sched)

    def set_interval(mid, us):
        disp.on_message(clock.now_s(), link.encode("command_long", 1, 1,
                                                   d.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mid, us,
                                                   math.nan, math.nan, math.nan, math.nan, 0))
        (ack,) = link.take("COMMAND_ACK")
        return ack.result

    # GIVEN ATTITUDE at 50 Hz (20 000 us) and EXTENDED_SYS_STATE off
    assert set_interval(ATT, 20000) == d.MAV_RESULT_ACCEPTED
    assert set_interval(ESS, -1) == d.MAV_RESULT_ACCEPTED
    counts = count_over(sched, clock, 4.0)
    # THEN over 4 s of fake time: 200 ATTITUDE, no EXTENDED_SYS_STATE, the rest untouched
    assert counts[ATT] == pytest.approx(200, abs=2)
    assert ESS not in counts and counts[HB] == pytest.approx(4, abs=1)
    assert sched.message_interval(ESS).interval_us == -1
    # WHEN both go back to their defaults (interval 0)
    assert set_interval(ATT, 0) == d.MAV_RESULT_ACCEPTED
    assert set_interval(ESS, 0) == d.MAV_RESULT_ACCEPTED
    counts = count_over(sched, clock, 4.0)
    assert counts[ATT] == pytest.approx(4 * DEFAULT_RATES_HZ[ATT], abs=2)
    assert counts[ESS] == pytest.approx(4 * DEFAULT_RATES_HZ[ESS], abs=1)
    assert sched.interval_us(ATT) == round(1e6 / DEFAULT_RATES_HZ[ATT])
    # AND an unknown message cannot be turned on
    assert set_interval(12345, 100000) == d.MAV_RESULT_DENIED


def test_a_non_default_message_can_be_turned_on_when_available():
    sched = StreamScheduler(available=[d.MAVLINK_MSG_ID_AUTOPILOT_VERSION])
    assert sched.interval_us(d.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == -1
    assert sched.set_interval(d.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 1e6) == (True, "")
    assert d.MAVLINK_MSG_ID_AUTOPILOT_VERSION in sched.due(0.0)
    # back to default: it has none, so it is off again
    sched.set_interval(d.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0)
    assert sched.interval_us(d.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == -1


def test_requests_faster_than_the_cap_are_clamped_and_reported():
    sched = StreamScheduler(max_rate_hz=100.0)
    assert sched.set_interval(ATT, 1)[0]
    assert sched.message_interval(ATT).interval_us == 10000


def test_no_burst_after_a_pause():
    clock, sched = FakeClock(), StreamScheduler()
    sched.due(clock.now_s())
    clock.advance(5.0)  # e.g. the process was stopped
    assert sched.due(clock.now_s()).count(ATT) == 1
    clock.advance(0.001)
    assert ATT not in sched.due(clock.now_s())


def test_trigger_makes_a_message_due_now():
    sched = StreamScheduler()
    sched.due(0.0)
    assert d.MAVLINK_MSG_ID_HOME_POSITION not in sched.due(0.1)
    sched.trigger(d.MAVLINK_MSG_ID_HOME_POSITION)
    assert d.MAVLINK_MSG_ID_HOME_POSITION in sched.due(0.1)


def test_request_data_stream_is_accepted(link):
    sched = StreamScheduler()
    before = {m: sched.interval_us(m) for m in DEFAULT_RATES_HZ}
    msg = link.encode("request_data_stream", 1, 1, 0, 4, 1)
    assert sched.on_request_data_stream(msg)
    assert {m: sched.interval_us(m) for m in DEFAULT_RATES_HZ} == before


@pytest.mark.parametrize("period_us", [1000, 2500, 4000])
def test_at_the_control_rate_every_tick_is_due(period_us):
    """A figure that needs every control period streams at the control rate (the 2018 paper's
    1 kHz is within the cap): one message per tick for 100 000 ticks, none skipped, although
    the due times are float sums that rounding puts a hair after some ticks."""
    sched = StreamScheduler()
    assert sched.set_interval(ATT, period_us) == (True, "")
    assert sched.interval_us(ATT) == period_us  # not clamped
    n = 100_000
    due = sum(ATT in sched.due(k * period_us * 1e-6) for k in range(n))
    assert due == n

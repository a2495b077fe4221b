"""MISSION_* over the real codec with a fake clock: upload, download, retries after lost
requests, giving up, refused items, fence plans, clear, set current."""

import math
from dataclasses import replace

import pytest

from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.mission_plan import FENCE, MISSION, MissionItem
from autopilot.protocol.mission_server import MissionServer, MissionStore
from protocol_link import link, make_link  # noqa: F401  (fixtures)

REL = d.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
LAT0, LON0 = 473977420, 85455940
TIMEOUT_S = 1.0


def wp(seq, dn=0, de=0, alt=10.0, command=d.MAV_CMD_NAV_WAYPOINT, frame=REL, p1=0.0, p2=2.0,
       p4=math.nan, mission_type=MISSION):
    return MissionItem(seq=seq, frame=frame, command=command, current=int(seq == 0),
                       autocontinue=1, param1=p1, param2=p2, param4=p4, x=LAT0 + dn, y=LON0 + de,
                       z=alt, mission_type=mission_type)


def four_waypoints():
    return [wp(i, dn=1000 * i, de=500 * i, alt=10.0 + i) for i in range(4)]


@pytest.fixture
def changes():
    return []


@pytest.fixture
def server(link, changes):
    stores = {MISSION: MissionStore(MISSION), FENCE: MissionStore(FENCE)}
    return MissionServer(link.send, stores, timeout_s=TIMEOUT_S, retries=5,
                         on_change=lambda t, items: changes.append((t, items)))


def item_msg(link, it: MissionItem):
    return link.encode("mission_item_int", 1, 1, it.seq, it.frame, it.command, it.current,
                       it.autocontinue, it.param1, it.param2, it.param3, it.param4, it.x, it.y,
                       it.z, it.mission_type)


def upload(link, server, items, mission_type=MISSION, t0=0.0):
    """A GCS that answers every request it receives; returns the final MISSION_ACK."""
    server.on_message(t0, link.encode("mission_count", 1, 1, len(items), mission_type))
    t = t0
    for _ in range(10 * len(items) + 10):
        got = link.take("MISSION_REQUEST_INT", "MISSION_ACK")
        for m in got:
            if m.get_type() == "MISSION_ACK":
                return m
            assert m.mission_type == mission_type
            t += 0.01
            server.on_message(t, item_msg(link, items[m.seq]))
        if not got:
            t += TIMEOUT_S
            server.on_tick(t)
    raise AssertionError("upload did not finish")


def download(link, server, mission_type=MISSION, deprecated=False):
    server.on_message(0.0, link.encode("mission_request_list", 1, 1, mission_type))
    (count,) = link.take("MISSION_COUNT")
    items = []
    for seq in range(count.count):
        name = "mission_request" if deprecated else "mission_request_int"
        server.on_message(0.1, link.encode(name, 1, 1, seq, mission_type))
        (m,) = link.take()
        assert m.get_type() == "MISSION_ITEM_INT" and m.seq == seq
        assert (m.target_system, m.target_component) == (245, 190)
        items.append(MissionItem.from_msg(m))
    server.on_message(0.2, link.encode("mission_ack", 1, 1, d.MAV_MISSION_ACCEPTED,
                                       mission_type))
    assert server.download is None
    return items


def test_four_waypoints_upload_accepted_and_download_identical(link, server, changes):
    items = four_waypoints()
    ack = upload(link, server, items)
    assert ack.type == d.MAV_MISSION_ACCEPTED and ack.mission_type == MISSION
    assert (ack.target_system, ack.target_component) == (245, 190)
    assert len(changes) == 1 and len(changes[0][1]) == 4
    for deprecated in (False, True):
        back = download(link, server, deprecated=deprecated)
        assert len(back) == 4 and back == items


def test_a_lost_item_request_is_resent_after_the_timeout(link, server):
    items = four_waypoints()
    # GIVEN a link that loses our first request for item 2
    lost = []
    link.drop = lambda m: (m.get_type() == "MISSION_REQUEST_INT" and m.seq == 2
                           and not lost and not lost.append(m))
    ack = upload(link, server, items)
    # THEN the request was sent again after the timeout and the transfer completed
    assert len(lost) == 1
    assert ack.type == d.MAV_MISSION_ACCEPTED
    assert list(server.stores[MISSION].items) == items


def test_nothing_is_resent_before_the_timeout(link, server):
    server.on_message(0.0, link.encode("mission_count", 1, 1, 2, MISSION))
    assert len(link.take("MISSION_REQUEST_INT")) == 1
    server.on_tick(0.5 * TIMEOUT_S)
    assert link.take() == []
    server.on_tick(1.01 * TIMEOUT_S)
    (again,) = link.take("MISSION_REQUEST_INT")
    assert again.seq == 0


def test_five_losses_give_up_with_an_error_and_keep_the_old_mission(link, server, changes):
    # GIVEN an active mission
    old = four_waypoints()
    assert upload(link, server, old).type == d.MAV_MISSION_ACCEPTED
    changes.clear()
    # WHEN a new upload's requests for item 1 are all lost
    link.drop = lambda m: m.get_type() == "MISSION_REQUEST_INT" and m.seq == 1
    new = [wp(i, dn=-2000 * i) for i in range(3)]
    server.on_message(0.0, link.encode("mission_count", 1, 1, 3, MISSION))
    (req,) = link.take("MISSION_REQUEST_INT")
    server.on_message(0.01, item_msg(link, new[0]))
    t = 0.01
    for _ in range(20):
        t += TIMEOUT_S
        server.on_tick(t)
    # THEN 1 request + 5 retries were sent, then MISSION_ACK(ERROR); the old mission stays
    assert len(link.dropped) == 6
    (ack,) = link.take("MISSION_ACK")
    assert ack.type == d.MAV_MISSION_ERROR
    assert server.upload is None and changes == []
    assert list(server.stores[MISSION].items) == old
    assert len(server.stores[MISSION]) == 4


@pytest.mark.parametrize("bad, result", [
    (wp(2, command=d.MAV_CMD_DO_SET_SERVO), d.MAV_MISSION_UNSUPPORTED),
    (wp(2, frame=d.MAV_FRAME_BODY_FRD), d.MAV_MISSION_UNSUPPORTED_FRAME),
    (wp(2, p1=math.inf), d.MAV_MISSION_INVALID_PARAM1),
    (wp(2, p2=-1.0), d.MAV_MISSION_INVALID_PARAM2),
    (wp(2, alt=math.nan), d.MAV_MISSION_INVALID_PARAM7),
    (wp(2, dn=2_000_000_000 - LAT0), d.MAV_MISSION_INVALID_PARAM5_X),
    (wp(2, command=d.MAV_CMD_NAV_LOITER_TIME, p1=math.nan), d.MAV_MISSION_INVALID_PARAM1),
    (wp(2, command=d.MAV_CMD_NAV_TAKEOFF, alt=-5.0), d.MAV_MISSION_INVALID_PARAM7),
    (wp(2, command=d.MAV_CMD_DO_CHANGE_SPEED, frame=d.MAV_FRAME_MISSION, p2=500.0),
     d.MAV_MISSION_INVALID_PARAM2),
    (wp(2, command=d.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION), d.MAV_MISSION_UNSUPPORTED),
])
def test_a_refused_item_ends_the_upload_and_keeps_the_old_mission(link, server, changes, bad,
                                                                  result):
    old = four_waypoints()
    upload(link, server, old)
    changes.clear()
    new = [wp(0), wp(1), bad, wp(3)]
    ack = upload(link, server, new)
    assert ack.type == result
    assert link.take("STATUSTEXT")  # the reason, in words
    assert changes == [] and list(server.stores[MISSION].items) == old


def test_supported_commands_and_frames_are_accepted(link, server):
    items = [wp(0, command=d.MAV_CMD_NAV_TAKEOFF, alt=10.0),
             wp(1, command=d.MAV_CMD_DO_CHANGE_SPEED, frame=d.MAV_FRAME_MISSION, p1=1.0, p2=3.0),
             wp(2, frame=d.MAV_FRAME_GLOBAL_INT, alt=510.0),
             wp(3, command=d.MAV_CMD_NAV_LOITER_TIME, p1=5.0),
             MissionItem(seq=4, frame=d.MAV_FRAME_LOCAL_NED, command=d.MAV_CMD_NAV_WAYPOINT,
                         param2=2, x=200000, y=-100000, z=-12.0),
             wp(5, command=d.MAV_CMD_NAV_LAND, alt=0.0),
             wp(6, command=d.MAV_CMD_NAV_RETURN_TO_LAUNCH, frame=d.MAV_FRAME_MISSION, alt=0.0)]
    assert upload(link, server, items).type == d.MAV_MISSION_ACCEPTED
    assert len(server.stores[MISSION]) == 7


def test_out_of_order_item_is_invalid_sequence(link, server):
    server.on_message(0.0, link.encode("mission_count", 1, 1, 3, MISSION))
    link.take()
    server.on_message(0.1, item_msg(link, wp(2)))
    (ack,) = link.take("MISSION_ACK")
    assert ack.type == d.MAV_MISSION_INVALID_SEQUENCE and server.upload is None


def test_fence_plan_round_trip_and_polygon_rule(link, server):
    poly = [wp(i, dx, dy, 0.0, d.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, p1=4.0, p2=0.0,
               p4=0.0, mission_type=FENCE)
            for i, (dx, dy) in enumerate([(0, 0), (1000, 0), (1000, 1000), (0, 1000)])]
    circle = wp(4, 0, 0, 0.0, d.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, p1=50.0, p2=0.0, p4=0.0,
                mission_type=FENCE)
    assert upload(link, server, poly + [circle], FENCE).type == d.MAV_MISSION_ACCEPTED
    back = download(link, server, FENCE)
    assert back == poly + [circle]
    assert len(server.stores[MISSION]) == 0  # the mission plan is separate
    # a polygon that promises 4 vertices but has 3 is refused, the fence kept
    ack = upload(link, server, poly[:3] + [replace(circle, seq=3)], FENCE)
    assert ack.type == d.MAV_MISSION_INVALID_PARAM1 and len(server.stores[FENCE]) == 5


def test_rally_is_unsupported(link, server):
    server.on_message(0.0, link.encode("mission_count", 1, 1, 2, d.MAV_MISSION_TYPE_RALLY))
    (ack,) = link.take("MISSION_ACK")
    assert ack.type == d.MAV_MISSION_UNSUPPORTED and ack.mission_type == d.MAV_MISSION_TYPE_RALLY
    server.on_message(0.0, link.encode("mission_request_list", 1, 1, d.MAV_MISSION_TYPE_RALLY))
    (ack,) = link.take("MISSION_ACK")
    assert ack.type == d.MAV_MISSION_UNSUPPORTED


def test_clear_all_and_empty_download(link, server, changes):
    upload(link, server, four_waypoints())
    server.on_message(0.0, link.encode("mission_clear_all", 1, 1, MISSION))
    (ack,) = link.take("MISSION_ACK")
    assert ack.type == d.MAV_MISSION_ACCEPTED and len(server.stores[MISSION]) == 0
    assert changes[-1] == (MISSION, ())
    server.on_message(0.0, link.encode("mission_request_list", 1, 1, MISSION))
    (count,) = link.take("MISSION_COUNT")
    assert count.count == 0


def test_download_count_is_resent_when_no_request_follows(link, server):
    upload(link, server, four_waypoints())
    server.on_message(0.0, link.encode("mission_request_list", 1, 1, MISSION))
    assert len(link.take("MISSION_COUNT")) == 1
    server.on_tick(TIMEOUT_S + 0.01)
    assert len(link.take("MISSION_COUNT")) == 1


def test_interrupted_upload_keeps_the_old_mission(link, server):
    old = four_waypoints()
    upload(link, server, old)
    server.on_message(0.0, link.encode("mission_count", 1, 1, 3, MISSION))
    server.on_message(0.1, item_msg(link, wp(0, dn=-5)))
    # the GCS cancels
    server.on_message(0.2, link.encode("mission_ack", 1, 1, d.MAV_MISSION_OPERATION_CANCELLED,
                                       MISSION))
    assert server.upload is None
    assert list(server.stores[MISSION].items) == old


def test_set_current_through_the_callback(link, make_link):
    chosen = []
    srv = MissionServer(link.send, set_current=lambda seq, reset: chosen.append(seq) or "",
                        mission_current=lambda: d.MAVLink_mission_current_message(
                            chosen[-1] if chosen else 0, 4, d.MISSION_STATE_ACTIVE, 1))
    upload(link, srv, four_waypoints())
    srv.on_message(0.0, link.encode("mission_set_current", 1, 1, 2))
    (cur,) = link.take("MISSION_CURRENT")
    assert chosen == [2] and cur.seq == 2
    srv.on_message(0.0, link.encode("mission_set_current", 1, 1, 9))
    assert chosen == [2] and link.take("STATUSTEXT")

    from autopilot.protocol.commands import Command
    cmd = Command(d.MAV_CMD_DO_SET_MISSION_CURRENT, 3.0, None, None, None, None, None, None)
    assert srv.do_set_mission_current(0.0, cmd)[0] == d.MAV_RESULT_ACCEPTED and chosen == [2, 3]
    cmd = Command(d.MAV_CMD_DO_SET_MISSION_CURRENT, 7.0, None, None, None, None, None, None)
    assert srv.do_set_mission_current(0.0, cmd)[0] == d.MAV_RESULT_DENIED

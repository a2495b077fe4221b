"""PARAM_* over the real codec: list with count and indices paced per tick, read by name and by
index, set accepted (broadcast, persisted) and refused (PARAM_ERROR, value and file unchanged)."""

import math

import pytest

from autopilot.mavlink.codec import dialect as d
from autopilot.params import ParamStore
from autopilot.protocol.param_server import ParamServer
from protocol_link import link, make_link  # noqa: F401  (fixtures)

REAL32 = d.MAV_PARAM_TYPE_REAL32


@pytest.fixture
def setup(link, make_link, tmp_path):
    store = ParamStore(path=tmp_path / "params.txt")
    other = make_link()  # a second GCS link: accepted changes reach it too
    sent_everywhere = []

    def broadcast(msg):
        sent_everywhere.append(msg)
        link.send(msg)
        other.send(msg)

    server = ParamServer(store, link.send, broadcast, per_tick=4)
    return store, server, other


def test_full_list_has_correct_count_and_indices_paced_per_tick(link, setup):
    store, server, _ = setup
    # GIVEN a GCS asking for the whole list
    server.on_message(0.0, link.encode("param_request_list", 1, 1))
    assert link.take() == []  # nothing in the handler itself: the ticks send
    # WHEN the loop ticks
    per_tick, values, t = [], [], 0.0
    while server.listing:
        t += 0.004
        server.on_tick(t)
        got = link.take("PARAM_VALUE")
        per_tick.append(len(got))
        values += got
        assert len(per_tick) < 100
    # THEN every parameter came once, at most 4 per tick, with count and its own index
    n = len(store)
    assert max(per_tick) <= 4 and len(values) == n
    assert sorted(v.param_index for v in values) == list(range(n))
    assert all(v.param_count == n and v.param_type == REAL32 for v in values)
    assert {v.param_id: v.param_value for v in values} == pytest.approx(store.values())


def test_read_by_name_and_by_index(link, setup):
    store, server, _ = setup
    server.on_message(0.0, link.encode("param_request_read", 1, 1, b"NAV_ACC_RAD", -1))
    (v,) = link.take()
    assert v.get_type() == "PARAM_VALUE" and v.param_id == "NAV_ACC_RAD"
    assert v.param_value == 2.0 and v.param_index == store.index_of("NAV_ACC_RAD")
    server.on_message(0.0, link.encode("param_request_read", 1, 1, b"", 0))
    (v,) = link.take()
    assert v.param_id == store.name_at(0) and v.param_index == 0
    assert v.param_count == len(store)


def test_unknown_name_or_index_on_read_gives_param_error(link, setup):
    store, server, _ = setup
    server.on_message(0.0, link.encode("param_request_read", 1, 1, b"NO_SUCH", -1))
    (err,) = link.take("PARAM_ERROR")
    assert err.param_id == "NO_SUCH" and err.param_index == -1
    assert err.error == d.MAV_PARAM_ERROR_DOES_NOT_EXIST
    assert (err.target_system, err.target_component) == (245, 190)
    assert not link.take("PARAM_VALUE")
    server.on_message(0.0, link.encode("param_request_read", 1, 1, b"", len(store)))
    (err,) = link.take("PARAM_ERROR")
    assert err.param_index == len(store) and err.error == d.MAV_PARAM_ERROR_DOES_NOT_EXIST


def test_accepted_set_is_broadcast_on_every_link_and_persisted(link, setup, tmp_path):
    store, server, other = setup
    server.on_message(0.0, link.encode("param_set", 1, 1, b"MIS_TAKEOFF_ALT", 20.0, REAL32))
    for gcs in (link, other):
        (v,) = gcs.take()
        assert v.get_type() == "PARAM_VALUE" and v.param_id == "MIS_TAKEOFF_ALT"
        assert v.param_value == 20.0
    assert store.get("MIS_TAKEOFF_ALT") == 20.0
    assert ParamStore(path=tmp_path / "params.txt").get("MIS_TAKEOFF_ALT") == 20.0


@pytest.mark.parametrize("name, value", [
    (b"CTL_RATE_HZ", 5000.0),  # out of range
    (b"CTL_RATE_HZ", 3.5e-43),  # an int sent byte-wise: not an integer as REAL32
    (b"LND_SPEED", math.nan),
    (b"NO_SUCH_PARAM", 1.0),
])
def test_refused_set_gives_param_error_and_changes_nothing(link, setup, tmp_path, name, value):
    store, server, other = setup
    # GIVEN a value already persisted
    server.on_message(0.0, link.encode("param_set", 1, 1, b"MIS_TAKEOFF_ALT", 20.0, REAL32))
    link.take(), other.take()
    file_before = (tmp_path / "params.txt").read_bytes()
    values_before = store.values()
    # WHEN a GCS sets a value the table refuses
    server.on_message(1.0, link.encode("param_set", 1, 1, name, value, REAL32))
    # THEN PARAM_ERROR and a STATUSTEXT reason reach the sender, nothing changes anywhere
    (err,) = link.take("PARAM_ERROR")
    assert err.param_id == name.decode() and (err.target_system, err.target_component) == (
        245, 190)
    assert err.error == (d.MAV_PARAM_ERROR_DOES_NOT_EXIST if name == b"NO_SUCH_PARAM"
                         else d.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE)
    text = "".join(t.text for t in link.take("STATUSTEXT"))  # long reasons come in chunks
    assert name.decode() in text
    echoed = link.take("PARAM_VALUE")  # a known name: its unchanged value, to the sender only
    if name.decode() in store:
        assert len(echoed) == 1 and echoed[0].param_value == pytest.approx(
            values_before[name.decode()])
    else:
        assert echoed == []
    assert other.take() == []
    assert store.values() == values_before
    assert (tmp_path / "params.txt").read_bytes() == file_before


def test_requests_for_another_system_are_ignored(link, setup):
    store, server, _ = setup
    assert server.on_message(0.0, link.encode("param_set", 7, 1, b"MIS_TAKEOFF_ALT", 20.0,
                                              REAL32))
    assert link.take() == [] and store.get("MIS_TAKEOFF_ALT") == 10.0

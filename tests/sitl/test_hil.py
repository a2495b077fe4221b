"""The HIL link's sans-I/O parts with the real codec: the plant's state messages decoded by the
autopilot's client, answers classified by timestamp, the pacers on a fake clock, the ground."""

import math

import numpy as np
import pytest

from autopilot.clock import FakeClock
from autopilot.control.base import VehicleState
from autopilot.mavlink.codec import dialect, make_codec, parse
from autopilot.protocol.hil import (LOCKSTEP_FLAG, PLANT_COMPID, HilClient,
                                    actuator_controls_message)
from autopilot.snapshot import GeoOrigin
from sitl_plant.ground import GroundContact
from sitl_plant.hil_server import HilServer, Verdict
from sitl_plant.pacing import LockstepAction, LockstepPacer
from sitl_plant.scenario import load_scenario

HOME = GeoOrigin(47.397742, 8.545594, 488.0)
PERIOD_US = 4000


def _state(t=0.0):
    return VehicleState(pos_ned_m=np.array([12.5, -3.25, -10.0 - t]),
                        vel_ned_mps=np.array([1.5, -0.25, -0.5]),
                        euler_rad=np.array([0.1, -0.2, 2.5]),
                        omega_frd_radps=np.array([0.01, -0.02, 0.3]),
                        flap_rad=np.array([0.03, -0.04]))


class Link:
    """A plant-side server and an autopilot-side client wired through the real codec."""

    def __init__(self, lockstep=True, period_us=PERIOD_US):
        self.plant_codec = make_codec(1, PLANT_COMPID)
        self.ap_codec = make_codec(1, 1)
        self.server = HilServer(self.plant_codec, 4, HOME, PERIOD_US, lockstep=lockstep)
        self.to_plant: list = []
        self.client = HilClient(self.to_plant.append, self.ap_codec, period_us=period_us)

    def plant_sends(self, t_us, vs=None, u=(5886.0, 250.0, 0.1, -0.2), now_s=0.0):
        data = self.server.state_datagram(t_us, vs or _state(t_us * 1e-6), np.array(u),
                                          np.zeros(3), with_origin=True)
        msgs, bad = parse(self.ap_codec, data)
        assert bad == 0
        frames = [f for f in (self.client.on_message(now_s, m) for m in msgs) if f]
        return frames[0] if frames else None

    def plant_receives(self):
        msgs = list(self.to_plant)
        self.to_plant.clear()
        data = b"".join(m.pack(self.ap_codec) for m in msgs)
        return parse(self.plant_codec, data)[0]


def test_the_plants_state_reaches_the_autopilot_at_float_precision_in_ned():
    # GIVEN a true state with every channel non-zero
    link, vs = Link(), _state()
    # WHEN the plant sends it and the client decodes it
    frame = link.plant_sends(123_456_000, vs)
    # THEN the client has it at float32 precision, in NED/FRD, with its timestamp
    assert frame.t_us == 123_456_000
    np.testing.assert_allclose(frame.state.pos_ned_m, vs.pos_ned_m, atol=1e-5)
    np.testing.assert_allclose(frame.state.vel_ned_mps, vs.vel_ned_mps, atol=1e-6)
    np.testing.assert_allclose(frame.state.euler_rad, vs.euler_rad, atol=1e-6)
    np.testing.assert_allclose(frame.state.omega_frd_radps, vs.omega_frd_radps, atol=1e-7)
    np.testing.assert_allclose(frame.state.flap_rad, vs.flap_rad, atol=1e-7)
    np.testing.assert_allclose(frame.actuators_applied, [5886.0, 250.0, 0.1, -0.2], rtol=1e-6)
    # and the home position came with it
    assert link.client.origin == pytest.approx((HOME.lat_deg, HOME.lon_deg, HOME.alt_amsl_m))


def test_a_state_is_one_message_with_the_documented_frames():
    codec = make_codec(1, PLANT_COMPID)
    server = HilServer(codec, 4, HOME, PERIOD_US)
    vs = VehicleState(pos_ned_m=np.array([0.0, 0.0, -10.0]), vel_ned_mps=np.array([1.0, 0, 0]),
                      euler_rad=np.array([0.0, 0.0, math.pi / 2]),
                      omega_frd_radps=np.array([0.0, 0.0, 0.25]), flap_rad=np.array([0.02, 0.0]))
    msgs, bad = parse(make_codec(2, 1), server.state_datagram(
        8000, vs, np.array([600.0, 20.0, 0.1, -0.1]), np.array([0.0, 0.0, -1.0])))
    (st,) = msgs  # one message per state: the HIL link's floor is one round trip
    assert bad == 0 and st.get_type() == "HELI_HIL_STATE" and st.time_usec == 8000
    # w, x, y, z of a level body facing east; FRD rates; NED position, velocity, acceleration
    np.testing.assert_allclose(st.q, [math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)], atol=1e-7)
    assert list(st.rates) == [0.0, 0.0, 0.25] and list(st.pos_ned) == [0.0, 0.0, -10.0]
    assert list(st.vel_ned) == [1.0, 0.0, 0.0] and list(st.acc_ned) == [0.0, 0.0, -1.0]
    assert st.flap_a == pytest.approx(0.02) and list(st.actuator) == pytest.approx(
        [600.0, 20.0, 0.1, -0.1])


def test_the_autopilots_answer_names_the_state_it_answers_and_carries_the_model_inputs():
    # GIVEN a server that sent the state of t = 4000 us
    link = Link()
    link.plant_sends(4000)
    # WHEN the client answers it
    link.client.answer(0.0, 4000, np.array([6000.0, 240.0, 0.5, -0.5]), armed=True)
    (msg,) = link.plant_receives()
    verdict, ans = link.server.on_actuator_controls(msg)
    # THEN the plant accepts it with the inputs in the model's order and units
    assert verdict is Verdict.ACCEPTED
    assert msg.flags & LOCKSTEP_FLAG and msg.mode & dialect.MAV_MODE_FLAG_SAFETY_ARMED
    assert ans.answers_t_us == 4000 and ans.lockstep and ans.armed
    np.testing.assert_allclose(ans.u, [6000.0, 240.0, 0.5, -0.5])
    assert list(msg.controls[4:]) == [0.0] * 12


def test_a_non_finite_command_is_refused_before_it_is_sent():
    with pytest.raises(ValueError, match="non-finite"):
        actuator_controls_message(make_codec(1, 1), 0, np.array([1.0, math.nan, 0, 0]))


@pytest.mark.parametrize("lockstep", [True, False])
def test_the_plant_counts_and_ignores_duplicate_late_unknown_answers(lockstep):
    # GIVEN a server that sent states 0 and 4000 and accepted the answer to 0
    codec = make_codec(1, 1)
    server = HilServer(make_codec(1, PLANT_COMPID), 4, HOME, PERIOD_US, lockstep=lockstep)
    ans = lambda t, u=(1.0, 2.0, 3.0, 4.0): actuator_controls_message(codec, t, np.array(u))
    server.state_datagram(0, _state(), np.zeros(4), np.zeros(3))
    assert server.on_actuator_controls(ans(0))[0] is Verdict.ACCEPTED
    server.state_datagram(4000, _state(), np.zeros(4), np.zeros(3))
    # WHEN the same answer comes again, one for a state never sent, and the right one
    assert server.on_actuator_controls(ans(0))[0] is Verdict.DUPLICATE
    assert server.on_actuator_controls(ans(8000))[0] is Verdict.UNKNOWN
    assert server.on_actuator_controls(ans(4000))[0] is Verdict.ACCEPTED
    server.state_datagram(8000, _state(), np.zeros(4), np.zeros(3))
    # an answer to an older state than the last accepted one is late
    assert server.on_actuator_controls(ans(0))[0] is Verdict.LATE
    # THEN every kind is counted
    c = server.counters
    assert (c.accepted, c.duplicated, c.unknown, c.late, c.lost) == (2, 1, 1, 1, 0)


def test_a_non_finite_answer_is_bad_its_controls_unused():
    server = HilServer(make_codec(1, PLANT_COMPID), 4, HOME, PERIOD_US)
    server.state_datagram(0, _state(), np.zeros(4), np.zeros(3))
    msg = make_codec(1, 1).hil_actuator_controls_encode(0, [math.nan] + [0.0] * 15, 0, 1)
    verdict, ans = server.on_actuator_controls(msg)
    assert verdict is Verdict.BAD and ans.u is None and server.counters.bad == 1


def test_real_time_answers_that_skip_states_count_them_lost():
    codec = make_codec(1, 1)
    server = HilServer(make_codec(1, PLANT_COMPID), 4, HOME, PERIOD_US, lockstep=False)
    for t in range(0, 20_001, PERIOD_US):
        server.state_datagram(t, _state(), np.zeros(4), np.zeros(3))
    assert server.on_actuator_controls(actuator_controls_message(codec, 0, np.zeros(4)))[0] \
        is Verdict.ACCEPTED
    # the answer to 16000 arrives, those to 4000..12000 never did
    assert server.on_actuator_controls(actuator_controls_message(codec, 16000, np.zeros(4)))[0] \
        is Verdict.ACCEPTED
    assert server.counters.lost == 3


def test_the_client_detects_lost_and_duplicated_states_and_answers_a_resent_one_again():
    link = Link()
    assert link.plant_sends(0) is not None
    link.client.answer(0.0, 0, np.zeros(4))
    link.plant_receives()
    # WHEN the plant sends the same state again (our answer got lost)
    assert link.plant_sends(0) is None
    # THEN it is a duplicate, and the answer goes out once more
    assert link.client.counters.duplicated == 1
    (again,) = link.plant_receives()
    assert again.time_usec == 0
    # WHEN two states are skipped
    frame = link.plant_sends(3 * PERIOD_US)
    assert frame.lost_before == 2 and link.client.counters.lost == 2


def test_time_running_backwards_is_a_plant_restart_reported_and_resynchronised():
    link = Link()
    for t in (0, 4000, 8000):
        link.plant_sends(t)
    frame = link.plant_sends(0)
    assert frame.restarted and link.client.counters.restarts == 1
    assert any("plant restarted" in e for e in link.client.take_events())
    assert link.plant_sends(4000).lost_before == 0  # on the new timeline


def test_the_client_learns_the_period_when_not_told():
    link = Link(period_us=None)
    link.plant_sends(0)
    link.plant_sends(4000)
    assert link.plant_sends(16000).lost_before == 2


def test_the_client_kicks_off_with_a_heartbeat_and_resends_its_answer_after_silence():
    link = Link()
    # GIVEN nothing from the plant yet: a HEARTBEAT tells it where to send
    link.client.on_tick(0.0)
    assert [m.get_type() for m in link.plant_receives()] == ["HEARTBEAT"]
    assert "first state" in link.client.waiting_for
    # WHEN a state came and was answered, and then nothing for the silence time
    link.plant_sends(0, now_s=1.0)
    link.client.answer(1.0, 0, np.zeros(4))
    link.plant_receives()
    link.client.on_tick(1.05)
    assert link.plant_receives() == []
    link.client.on_tick(1.15)
    # THEN the last answer goes out again, and the client says what it waits for
    (msg,) = link.plant_receives()
    assert msg.get_type() == "HIL_ACTUATOR_CONTROLS" and msg.time_usec == 0
    assert "next state after time_usec 0" in link.client.waiting_for


def test_the_client_refuses_a_non_finite_or_non_unit_state_and_says_why():
    link = Link()
    codec = link.plant_codec
    nan_pos = codec.heli_hil_state_encode(0, [1, 0, 0, 0], [0] * 3, [0, math.nan, 0], [0] * 3,
                                          [0] * 3, 0.0, 0.0, [0.0] * 4)
    long_q = codec.heli_hil_state_encode(4000, [2, 0, 0, 0], [0] * 3, [0] * 3, [0] * 3,
                                         [0] * 3, 0.0, 0.0, [0.0] * 4)
    for m in parse(link.ap_codec, nan_pos.pack(codec) + long_q.pack(codec))[0]:
        assert link.client.on_message(0.0, m) is None
    assert link.client.counters.bad == 2
    events = link.client.take_events()
    assert any("non-finite" in e for e in events) and any("unit quaternion" in e for e in events)


# ---- pacing


def test_lockstep_pacer_resends_after_silence_then_reports_a_stall_at_a_slow_rate():
    clock = FakeClock()
    pacer = LockstepPacer(clock, resend_after_s=0.5, stall_after_s=2.0, report_every_s=5.0)
    pacer.sent()
    actions = []
    for _ in range(64):  # 8 s in 125 ms steps (exact in binary)
        clock.advance(0.125)
        actions.append((clock.now_s(), pacer.poll()))
    resends = [t for t, a in actions if a is not LockstepAction.WAIT]
    reports = [t for t, a in actions if a is LockstepAction.RESEND_AND_REPORT]
    assert resends[:4] == [0.5, 1.0, 1.5, 2.0]
    assert reports == [2.0, 7.0]
    assert pacer.stalls == 1
    # an answer ends the stall; the next silence is a new one
    pacer.sent()
    clock.advance(2.0)
    pacer.poll()
    assert pacer.stalls == 2


# ---- ground contact


def _plant_on_ground(name):
    sc = load_scenario(name)
    plant = sc.make_plant()
    lim = plant.limits
    plant.reset(sc.x0, np.clip(np.zeros(sc.model.n_input), lim.lo, lim.hi))
    ground = GroundContact.for_start(sc.model, plant.kernel_params, sc.x0)
    plant.x = ground.start(plant.x, plant.u_applied)
    return sc, plant, ground


def _step(plant, ground, u, n=1):
    events = []
    for _ in range(n):
        plant.step(np.asarray(u, float), PERIOD_US)
        plant.x, ev = ground.apply(plant.t_us, plant.x, plant.u_applied)
        if ev:
            events.append(ev)
    return events


@pytest.mark.parametrize("name", ["sitl_six_dof", "sitl_flapping"])
def test_a_helicopter_resting_with_zero_thrust_stays_exactly_at_rest(name):
    # GIVEN the SITL scenario at rest on the ground (gusts blowing for the 6-DOF one)
    sc, plant, ground = _plant_on_ground(name)
    x0 = plant.x.copy()
    # WHEN 10 s pass with the rotor producing no thrust
    events = _step(plant, ground, plant.u_applied.copy(), n=2500)
    # THEN the body has not moved by a single bit, and nothing happened; the rotor's flapping
    # (left to the model) only quivers in the gusts
    body = [i for i, n in enumerate(sc.model.state_names) if not n.startswith("flap")]
    assert np.array_equal(plant.x[body], x0[body]) and events == [] and ground.at_rest
    assert np.max(np.abs(plant.x - x0)) < 1e-4


def test_the_6dof_helicopter_climbs_from_the_ground_when_thrust_exceeds_weight():
    sc, plant, ground = _plant_on_ground("sitl_six_dof")
    weight_n = sc.params.mass_kg * sc.params.g_mps2
    x_trim, u_trim = sc.model.hover_trim(sc.params)
    # thrust just below weight keeps it on the ground
    assert _step(plant, ground, [0.98 * weight_n, u_trim[1], 0, 0], n=250) == []
    assert plant.x[2] == 0.0 and ground.at_rest
    # thrust above weight lifts it off and it climbs
    events = _step(plant, ground, [1.2 * weight_n, u_trim[1], u_trim[2], u_trim[3]], n=500)
    assert [e.kind for e in events] == ["liftoff"]
    assert plant.x[2] < -2.0 and plant.x[5] < -1.0


def test_a_falling_helicopter_touches_down_comes_to_rest_and_reports_its_speed():
    sc, plant, ground = _plant_on_ground("sitl_six_dof")
    plant.x[2] = -5.0  # 5 m up, rotor stopped
    ground = GroundContact(sc.model, plant.kernel_params, 0.0)
    ground.airborne = True
    events = _step(plant, ground, np.zeros(4), n=500)
    (ev,) = events
    assert ev.kind == "touchdown"
    assert ev.down_speed_mps == pytest.approx(math.sqrt(2 * 9.81 * 5.0), rel=0.05)
    assert "touchdown at 9.9" in ev.text or "touchdown at 9.8" in ev.text
    assert plant.x[2] == 0.0 and np.all(plant.x[3:6] == 0.0) and ground.at_rest


def test_the_small_helicopter_climbs_from_the_ground_on_more_than_hover_collective():
    sc, plant, ground = _plant_on_ground("sitl_flapping")
    _, u_trim = sc.model.hover_trim(sc.params)
    assert _step(plant, ground, np.zeros(4), n=50) == [] and ground.at_rest
    events = _step(plant, ground, [0.0, 0.0, 1.3 * u_trim[2], u_trim[3]], n=500)
    assert [e.kind for e in events] == ["liftoff"]
    assert plant.x[0] < -2.0 and plant.x[1] < -1.0  # pos_d_m, vel_d_mps: up


def test_the_plants_frames_count_their_sequence_numbers_up():
    # GIVEN the plant's server sending its home and then a state per period
    link = Link()
    seqs = []
    for k in range(3):
        data = link.server.state_datagram(k * PERIOD_US, _state(), np.zeros(4), np.zeros(3),
                                          with_origin=k == 0, texts=[("hello", 6)] * (k == 1))
        msgs, bad = parse(link.ap_codec, data)
        assert bad == 0
        seqs += [m.get_seq() for m in msgs]
    # THEN every frame carries the next sequence number, as a MAVLink sender's must
    assert seqs == list(range(len(seqs))) and len(seqs) == 5

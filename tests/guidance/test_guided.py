"""ArduCopter's GUIDED (the ArduPilot identity's OFFBOARD flavour, ``Offboard(guided=True)``) on
fake time: selectable without setpoints (MAVProxy's ``mode GUIDED``, MAVSDK before takeoff and
goto), kept through arming, holding while no setpoint is fresh, tracking them when they come."""

from autopilot.mavlink.modes import Mode, mode_from_custom
from autopilot.guidance.modes import make_mode
from autopilot.vehicle import ACCEPTED, DENIED

from .test_modes import Rig

VEL_ONLY = 1 | 2 | 4 | 64 | 128 | 256 | 1024 | 2048  # type_mask: velocity used, rest ignored


def test_guided_is_accepted_without_setpoints_and_survives_arming():
    rig = Rig({"COM_OF_LOSS_T": 0.5})
    rig.tick()
    # GIVEN no setpoint: plain OFFBOARD is refused, GUIDED is not
    assert rig.v.set_mode(Mode.OFFBOARD)[0] == DENIED
    assert rig.v.set_mode(Mode.OFFBOARD, make_mode(Mode.OFFBOARD, guided=True)) == (ACCEPTED, "")
    # WHEN armed THEN it stays in GUIDED (no switch to HOLD) and holds on the ground
    assert rig.v.arm() == (ACCEPTED, "")
    assert rig.v.mode is Mode.OFFBOARD
    rig.tick(100)
    assert rig.v.mode is Mode.OFFBOARD
    assert abs(rig.v.reference.vel_ned_mps).max() < 1e-9
    assert rig.v.takeoff(3.0) == (ACCEPTED, "")


def test_guided_tracks_setpoints_then_holds_in_guided_when_they_stop():
    rig = Rig({"COM_OF_LOSS_T": 0.5})
    rig.tick()
    rig.v.arm()
    rig.v.takeoff(5.0)
    rig.tick(3000)
    assert rig.v.mode is Mode.HOLD
    assert rig.v.set_mode(Mode.OFFBOARD, make_mode(Mode.OFFBOARD, guided=True)) == (ACCEPTED, "")
    for _ in range(1000):
        rig.v.offboard_position_target(rig.t_us * 1e-6, VEL_ONLY, [0, 0, 0], [2.0, 0, 0])
        rig.tick()
    assert abs(rig.v.reference.vel_ned_mps[0] - 2.0) < 0.01
    # WHEN the setpoints stop THEN it brakes to a stop and stays in GUIDED (ArduCopter), unlike
    # OFFBOARD, which falls back to HOLD
    rig.tick(2500)
    assert rig.v.mode is Mode.OFFBOARD
    assert abs(rig.v.reference.vel_ned_mps[0]) < 0.01
    north = rig.v.reference.pos_ned_m[0]
    rig.tick(500)
    assert abs(rig.v.reference.pos_ned_m[0] - north) < 0.01


def test_brake_is_accepted_as_hold_for_the_ardupilot_identity():
    assert mode_from_custom(17, "ardupilot") is Mode.HOLD  # MAVSDK's hold() on ArduPilot


def test_ardupilot_home_item_at_seq_0_is_kept_but_not_flown():
    import numpy as np

    from autopilot.guidance import mission as msn
    from autopilot.snapshot import GeoOrigin

    origin = GeoOrigin(47.397742, 8.545594, 488.0)
    # GIVEN a QGC WPL plan as MAVProxy uploads it: home (AMSL, frame GLOBAL) at seq 0
    items = [msn.MissionItem(seq=0, frame=0, command=16, x=473977420, y=85455940, z=488.0),
             msn.MissionItem(seq=1, frame=3, command=16, param2=2, x=473979220, y=85455940,
                             z=10.0),
             msn.MissionItem(seq=2, frame=3, command=16, param2=2, x=473979220, y=85458600,
                             z=10.0)]
    flown = msn.with_home_item_skipped(items)
    assert [i.seq for i in flown] == [0, 1, 2] and flown[1:] == items[1:]
    assert msn.validate_items(flown, msn.MISSION, origin) is None
    # WHEN started in flight 20 m east of home at 10 m
    seq = msn.MissionSequencer(flown, origin, 2.0)
    here = np.array([0.0, 20.0, -10.0])
    seq.start(0, np.zeros(3), here)
    step = seq.step(0.0, here, np.zeros(3))
    # THEN seq 0 completes at once and the first leg is item 1 (20 m north, 10 m up), not
    # a descent to home on the ground
    assert step.reached == [0] and seq.current == 1
    assert abs(step.leg.pos_ned_m[0] - 20.0) < 0.1 and abs(step.leg.pos_ned_m[2] + 10.0) < 1e-6

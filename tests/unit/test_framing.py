"""The HIL link's fast MAVLink 2 framing (autopilot/mavlink/framing.py) against pymavlink: the
same bytes for random field values, the same decoded fields, and anything it does not take
(bad CRC, another message, two frames, a signing codec) left to pymavlink's path."""

import random
import struct

import pytest

from autopilot.mavlink.codec import dialect, make_codec, parse
from autopilot.mavlink.framing import ACTUATOR_CONTROLS, HIL_STATE
from autopilot.mavlink.signing import enable_signing


def _f32(rng, zero_share=0.3):
    """A float32 value: often exactly zero (MAVLink 2 truncates trailing zero bytes)."""
    if rng.random() < zero_share:
        return 0.0
    return struct.unpack("<f", struct.pack("<f", rng.uniform(-1e4, 1e4)))[0]


def _random_state(codec, rng):
    t = rng.choice([0, 1, rng.randrange(2 ** 64)])
    return codec.heli_hil_state_encode(
        t, [_f32(rng) for _ in range(4)], [_f32(rng) for _ in range(3)],
        [_f32(rng) for _ in range(3)], [_f32(rng) for _ in range(3)],
        [_f32(rng) for _ in range(3)], _f32(rng), _f32(rng), [_f32(rng) for _ in range(4)])


def _random_controls(codec, rng):
    return codec.hil_actuator_controls_encode(
        rng.choice([0, rng.randrange(2 ** 64)]), [_f32(rng, 0.6) for _ in range(16)],
        rng.randrange(256), rng.choice([0, 1, rng.randrange(2 ** 64)]))


@pytest.mark.parametrize("framing, make", [(HIL_STATE, _random_state),
                                           (ACTUATOR_CONTROLS, _random_controls)])
def test_fast_framing_is_pymavlinks_bytes_and_fields(framing, make):
    rng = random.Random(17)
    tx, rx = make_codec(3, 25), make_codec(3, 1)
    all_zero = [0.0] * 16
    cases = [make(tx, rng) for _ in range(400)]
    cases.append(tx.hil_actuator_controls_encode(0, all_zero, 0, 0) if framing is
                 ACTUATOR_CONTROLS else tx.heli_hil_state_encode(0, [0.0] * 4, [0.0] * 3,
                                                                 [0.0] * 3, [0.0] * 3,
                                                                 [0.0] * 3, 0.0, 0.0,
                                                                 [0.0] * 4))
    for i, msg in enumerate(cases):
        tx.seq = i % 256
        fast = framing.pack(msg, tx)
        assert fast == msg.pack(tx)  # pymavlink's own bytes (length, seq, ids, CRC)
        ours = framing.decode(rx, fast)
        theirs = rx.decode(bytearray(fast))
        assert ours is not None and ours.get_type() == theirs.get_type()
        assert ours.to_dict() == theirs.to_dict()
        assert (ours.get_seq(), ours.get_srcSystem(), ours.get_srcComponent()) == \
            (i % 256, 3, 25)
        assert ours.get_msgbuf() == theirs.get_msgbuf() and ours.get_crc() == theirs.get_crc()


def test_what_the_fast_path_does_not_take_goes_to_pymavlink():
    tx, rx = make_codec(3, 25), make_codec(3, 1)
    good = HIL_STATE.pack(_random_state(tx, random.Random(1)), tx)
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    assert HIL_STATE.decode(rx, bytes(bad_crc)) is None
    assert parse(rx, bytes(bad_crc)) == ([], 1)  # counted where it always was
    assert HIL_STATE.decode(rx, good + good) is None  # two frames: parse_buffer's job
    assert ACTUATOR_CONTROLS.decode(rx, good) is None  # another message
    assert HIL_STATE.decode(rx, good[:-3]) is None  # truncated
    heartbeat = tx.heartbeat_encode(dialect.MAV_TYPE_HELICOPTER, 0, 0, 0, 0).pack(tx)
    assert HIL_STATE.decode(rx, heartbeat) is None
    signer = make_codec(3, 25)
    enable_signing(signer, b"k" * 32)
    msg = _random_controls(signer, random.Random(2))
    signed = ACTUATOR_CONTROLS.pack(msg, signer)  # pymavlink's path: a signed frame
    assert signed[2] & dialect.MAVLINK_IFLAG_SIGNED
    assert ACTUATOR_CONTROLS.decode(rx, signed) is None


def test_char_fields_are_refused():
    with pytest.raises(ValueError):
        from autopilot.mavlink.framing import Framing
        Framing(dialect.MAVLink_statustext_message)

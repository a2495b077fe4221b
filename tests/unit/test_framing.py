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


_RANGES = {"int8_t": (-128, 127), "uint8_t": (0, 255), "int16_t": (-2 ** 15, 2 ** 15 - 1),
           "uint16_t": (0, 2 ** 16 - 1), "int32_t": (-2 ** 31, 2 ** 31 - 1),
           "uint32_t": (0, 2 ** 32 - 1), "int64_t": (-2 ** 63, 2 ** 63 - 1),
           "uint64_t": (0, 2 ** 64 - 1)}


def _random_field(rng, ftype):
    if rng.random() < 0.3:
        return 0.0 if ftype in ("float", "double") else 0  # (truncated trailing zeros)
    if ftype == "float":
        return _f32(rng, 0.0)
    if ftype == "double":
        return rng.uniform(-1e9, 1e9)
    lo, hi = _RANGES[ftype]
    return rng.randint(lo, hi)


def test_every_message_type_without_char_fields_packs_to_pymavlinks_bytes():
    # GIVEN every message type of the dialect (telemetry takes framing.pack for those without
    # char fields), each with random field values (extensions included)
    from autopilot.mavlink.framing import pack, packing
    rng = random.Random(5)
    tx = make_codec(7, 1)
    fast_types = 0
    for msgtype in dialect.mavlink_map.values():
        if packing(msgtype) is None:
            assert "s" in msgtype.unpacker.format or "c" in msgtype.unpacker.format
            continue
        fast_types += 1
        for i in range(20):
            values = []
            for ftype, wire in zip(msgtype.fieldtypes, msgtype.orders):
                n = msgtype.array_lengths[wire]  # (array lengths are in wire order)
                field = [_random_field(rng, ftype) for _ in range(max(n, 1))]
                values.append(field if n else field[0])
            msg = msgtype(*values)
            tx.seq = (tx.seq + 1) % 256
            # THEN the fast bytes are pymavlink's, and pymavlink decodes them to the values
            fast = pack(msg, tx)
            assert fast == msg.pack(tx)
            assert make_codec(7, 2).decode(bytearray(fast)).to_dict() == msg.to_dict()
    assert fast_types > 150

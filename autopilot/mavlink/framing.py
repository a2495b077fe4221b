"""MAVLink 2 framing of one message type with its precompiled payload struct: the HIL link's
fast path, and the packing of every telemetry message without char fields (OURS; the wire format is MAVLink 2's, https://mavlink.io/en/guide/serialization.html).

Why: pymavlink's generic ``pack`` and ``decode`` build header objects, copy byte arrays several
times and regroup the payload's fields in Python loops on every message; on the HIL link they
run once per control period on each side (profiled: 40-65 us of a lockstep step's decode on a
loaded machine). ``Framing`` does the same work with what the generated class already holds
(its payload ``struct``, field order, array lengths, CRC extra): one ``struct.pack``, the
trailing-zero truncation of MAVLink 2, the CRC-16/MCRF4XX of pymavlink (``dialect.x25crc``,
fastcrc when installed), and for decoding one ``struct.unpack`` into the generated message
class, so everything downstream sees the same message object with the same field values.

The bytes are pymavlink's, bit for bit (tests/unit/test_framing.py packs and decodes random
field values both ways). Only what is simple takes the fast path: unsigned frames of the
message type, with no char fields; anything else (a signing codec, another message, a frame
that is not exactly one MAVLink 2 frame, a bad CRC) returns None from ``decode`` or goes
through pymavlink's ``pack``, so errors are counted where they always were (``codec.parse``).
"""

from __future__ import annotations

import struct

from .codec import dialect
from .codec import parse as generic_parse

_HEADER = struct.Struct("<BBBBBBBBBB")  # magic, len, incompat, compat, seq, sys, comp, id x3
_CRC = struct.Struct("<H")
_V2_MARKER = 0xFD
_HEADER_LEN = 10


class Framing:
    """Pack and decode unsigned MAVLink 2 frames of ``msgtype`` (a generated message class)."""

    def __init__(self, msgtype: type):
        fmt = msgtype.unpacker.format
        if "s" in fmt or "c" in fmt:
            raise ValueError(f"{msgtype.msgname}: char fields take pymavlink's path")
        self.msgtype = msgtype
        self.msgid = msgtype.id
        self._payload = msgtype.unpacker
        self._extra = bytes([msgtype.crc_extra])
        self._id = (msgtype.id & 0xFF, (msgtype.id >> 8) & 0xFF, msgtype.id >> 16)
        lengths = msgtype.lengths  # per wire position
        wire_of = msgtype.orders  # declared field i sits at wire position orders[i]
        names = msgtype.fieldnames
        self._wire = [(names[wire_of.index(j)], lengths[j]) for j in range(len(lengths))]
        starts = [sum(lengths[:j]) for j in range(len(lengths))]
        # per declared field: its slice of the flat tuple (a length-1 field is a scalar, as in
        # pymavlink's decode)
        self._fields = [(starts[j], starts[j] + lengths[j], lengths[j] == 1)
                        for j in wire_of]

    # ---- packing
    def pack_values(self, codec, *wire_values) -> bytes:
        """The frame of the payload fields given flat, in wire order (arrays expanded), with
        ``codec``'s sequence number and ids (unsigned; the caller advances ``codec.seq``)."""
        payload = self._payload.pack(*wire_values).rstrip(b"\0") or b"\0"
        frame = _HEADER.pack(_V2_MARKER, len(payload), 0, 0, codec.seq, codec.srcSystem,
                             codec.srcComponent, *self._id) + payload
        return frame + _CRC.pack(dialect.x25crc(frame[1:] + self._extra).crc)

    def pack(self, msg, codec) -> bytes:
        """``msg.pack(codec)``'s bytes; pymavlink's own path for a signing codec."""
        if codec.signing.sign_outgoing:
            return msg.pack(codec)
        values = []
        for name, n in self._wire:
            v = getattr(msg, name)
            if n == 1:
                values.append(v)
            else:
                values.extend(v)
        return self.pack_values(codec, *values)

    # ---- decoding
    def decode(self, codec, data: bytes):
        """The message of ``data`` if it is exactly one unsigned frame of this type with a
        good CRC, else None (the caller then takes ``codec.parse``'s path, which counts what
        is wrong). Updates the codec's receive counters as ``parse`` does."""
        n = len(data)
        if (codec.signing.secret_key is not None or n < _HEADER_LEN + 3
                or data[0] != _V2_MARKER or data[2] != 0 or n != _HEADER_LEN + 2 + data[1]
                or (data[7], data[8], data[9]) != self._id):
            return None
        if _CRC.unpack_from(data, n - 2)[0] != dialect.x25crc(data[1:n - 2] + self._extra).crc:
            return None
        payload = data[_HEADER_LEN:n - 2]
        size = self._payload.size
        if len(payload) < size:
            payload += b"\0" * (size - len(payload))  # MAVLink 2's truncated trailing zeros
        flat = self._payload.unpack(payload[:size])
        msg = self.msgtype(*[flat[a] if scalar else list(flat[a:b])
                             for a, b, scalar in self._fields])
        msg._header = dialect.MAVLink_header(self.msgid, incompat_flags=0, compat_flags=0,
                                             mlen=data[1], seq=data[4], srcSystem=data[5],
                                             srcComponent=data[6])
        msg._msgbuf = buf = bytearray(data)
        msg._payload = buf[6:-2]  # (what pymavlink's decode keeps there)
        msg._crc = _CRC.unpack_from(data, n - 2)[0]
        codec.total_bytes_received += n
        codec.total_packets_received += 1
        return msg


HIL_STATE = Framing(dialect.MAVLink_heli_hil_state_message)
ACTUATOR_CONTROLS = Framing(dialect.MAVLink_hil_actuator_controls_message)
_PACKING: dict[int, Framing | None] = {}  # by message id; None: a type with char fields


def packing(msgtype: type) -> Framing | None:
    """The ``Framing`` that packs ``msgtype`` (made on first use), or None for a type with
    char fields (pymavlink packs those)."""
    framing = _PACKING.get(msgtype.id, False)
    if framing is False:
        try:
            framing = Framing(msgtype)
        except ValueError:
            framing = None
        _PACKING[msgtype.id] = framing
    return framing


def pack(msg, codec) -> bytes:
    """``msg.pack(codec)``'s bytes: through ``Framing`` for every message type without char
    fields (the HIL link's two and most telemetry), else pymavlink's ``pack``."""
    framing = packing(type(msg))
    return msg.pack(codec) if framing is None else framing.pack(msg, codec)


def pack_next(msg, codec) -> bytes:
    """``pack``, then the codec's sequence number advances (as pymavlink's ``send`` does;
    ``pack`` alone never advances it): consecutive frames of a sender count up."""
    data = pack(msg, codec)
    codec.seq = (codec.seq + 1) % 256
    return data


def parse(codec, data: bytes, framing: Framing) -> tuple[list, int]:
    """``codec.parse`` (the good messages and the bad frames' count), through
    ``framing`` when ``data`` is one good frame of its type."""
    msg = framing.decode(codec, data)
    return ([msg], 0) if msg is not None else generic_parse(codec, data)

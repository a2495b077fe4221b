"""Hostile traffic for the reliability tests: a seeded frame fuzzer and a loopback UDP proxy
that drops, duplicates, reorders and corrupts datagrams between plant and autopilot.

``Fuzzer(seed, sysid)`` makes frames of these kinds (``kinds`` counts what it made):

* ``valid``: a random message of the dialect (any of its ~220 types, half of them aimed at our
  system id) with random field values, specials included (NaN, +-inf, 1e30, extreme integers),
  packed by the real codec: a correct CRC, so the autopilot decodes and handles it;
* ``command``: COMMAND_LONG / COMMAND_INT of a command the autopilot serves, with parameters
  that are all invalid for it (NaN where a value is required, infinities, out of range): each
  must be refused, never acted on;
* ``param_set``: PARAM_SET of a real parameter name to a non-finite or huge value;
* ``flipped``: a valid frame with 1-4 random bytes changed (a wrong CRC, or a wrong length);
* ``truncated``: a valid frame cut short;
* ``junk``: 1-300 random bytes; ``oversized``: a 3000-byte datagram.
"""

from __future__ import annotations

import math
import random
import select
import socket
import struct
import threading
import time
from collections import Counter

from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.codec import make_codec
from autopilot.params import TABLE

_INT_RANGES = {"int8_t": (-128, 127), "uint8_t": (0, 255), "int16_t": (-32768, 32767),
               "uint16_t": (0, 65535), "int32_t": (-2 ** 31, 2 ** 31 - 1),
               "uint32_t": (0, 2 ** 32 - 1), "int64_t": (-2 ** 63, 2 ** 63 - 1),
               "uint64_t": (0, 2 ** 64 - 1), "uint8_t_mavlink_version": (0, 255)}
_F32_SPECIALS = (math.nan, math.inf, -math.inf, 1e30, -1e30, 0.0, -0.0, 3.4e38, 1e-40)
SERVED_COMMANDS = (d.MAV_CMD_COMPONENT_ARM_DISARM, d.MAV_CMD_NAV_TAKEOFF,
                   d.MAV_CMD_DO_SET_MODE, d.MAV_CMD_DO_SET_STANDARD_MODE,
                   d.MAV_CMD_DO_REPOSITION, d.MAV_CMD_MISSION_START,
                   d.MAV_CMD_DO_SET_MISSION_CURRENT, d.MAV_CMD_SET_MESSAGE_INTERVAL,
                   d.MAV_CMD_REQUEST_MESSAGE)
INVALID = (math.inf, -math.inf, 1e30, -1e30)


class Fuzzer:
    KINDS = ("valid", "command", "param_set", "flipped", "truncated", "junk", "oversized")
    WEIGHTS = (40, 15, 5, 15, 10, 10, 5)

    def __init__(self, seed: int, sysid: int):
        self.rng = random.Random(seed)
        self.seed, self.sysid = seed, sysid
        self.kinds: Counter = Counter()
        self.types: Counter = Counter()
        self._classes = sorted(d.mavlink_map.values(), key=lambda c: c.id)

    def _codec(self):
        return make_codec(self.rng.choice((245, 246, 250, 255, 1, 0)), self.rng.randrange(256))

    def _value(self, ftype: str, n: int):
        r = self.rng
        if ftype == "char":
            return bytes(r.randrange(256) for _ in range(r.randrange(n + 1 if n else 2)))
        if ftype in ("float", "double"):
            one = (lambda: r.choice(_F32_SPECIALS) if r.random() < 0.3
                   else r.uniform(-1e6, 1e6))
        else:
            lo, hi = _INT_RANGES[ftype]
            one = (lambda: r.choice((lo, hi, 0)) if r.random() < 0.3 else r.randint(lo, hi))
        return [one() for _ in range(n)] if n else one()

    def _random_message(self):
        cls = self.rng.choice(self._classes)
        values = []
        for i, (name, ftype) in enumerate(zip(cls.fieldnames, cls.fieldtypes)):
            n = cls.array_lengths[cls.orders[i]]
            v = self._value(ftype, n)
            if name == "target_system" and self.rng.random() < 0.5:
                v = self.sysid
            values.append(v)
        return cls(*values)

    def _command(self):
        r = self.rng
        cmd = r.choice(SERVED_COMMANDS)
        p = [r.choice(INVALID) for _ in range(7)]
        if cmd == d.MAV_CMD_DO_REPOSITION:
            return d.MAVLink_command_int_message(self.sysid, 1, 5, cmd, 0, 0, *p[:4],
                                                 r.choice((2 ** 31 - 1, -2 ** 31)),
                                                 r.choice((2 ** 31 - 1, -2 ** 31)), p[6])
        if r.random() < 0.5:
            return d.MAVLink_command_int_message(self.sysid, 1, 0, cmd, 0, 0, *p[:4], 0, 0, p[6])
        return d.MAVLink_command_long_message(self.sysid, 1, cmd, 0, *p)

    def _valid_frame(self, msg) -> bytes | None:
        try:
            return msg.pack(self._codec())
        except (struct.error, OverflowError, ValueError, TypeError):
            return None  # a value the codec cannot pack: not a frame a peer could send

    def frame(self) -> bytes:
        """One datagram of a random kind (counted in ``kinds``; valid types in ``types``)."""
        r = self.rng
        while True:
            kind = r.choices(self.KINDS, self.WEIGHTS)[0]
            if kind == "junk":
                data = bytes(r.randrange(256) for _ in range(r.randint(1, 300)))
            elif kind == "oversized":
                data = bytes(r.randrange(256) for _ in range(3000))
            else:
                if kind == "command":
                    msg = self._command()
                elif kind == "param_set":
                    name = r.choice(TABLE).name.encode()
                    msg = d.MAVLink_param_set_message(self.sysid, 1, name, r.choice(
                        (math.nan, math.inf, -math.inf, 1e30, -1e30)), d.MAV_PARAM_TYPE_REAL32)
                else:
                    msg = self._random_message()
                data = self._valid_frame(msg)
                if data is None:
                    continue
                if kind in ("valid", "command", "param_set"):
                    self.types[msg.get_type()] += 1
                if kind == "flipped":
                    b = bytearray(data)
                    for _ in range(r.randint(1, 4)):
                        b[r.randrange(len(b))] = r.randrange(256)
                    data = bytes(b)
                elif kind == "truncated":
                    data = data[:r.randrange(1, len(data))]
            self.kinds[kind] += 1
            return data


class FaultyProxy(threading.Thread):
    """Loopback UDP proxy: listens where the autopilot expects the plant (``listen_port``),
    forwards to the plant (``plant_port``) and back. While ``faults`` is set, each datagram is
    dropped, duplicated, held back (delivered after the next datagram of its direction, or
    after ``hold_s``: a reorder) or, plant -> autopilot only, corrupted, each with its
    probability; ``blackout`` drops everything. ``counts`` says what was done."""

    def __init__(self, listen_port: int, plant_port: int | None, seed: int, drop=0.0, dup=0.0,
                 reorder=0.0, corrupt=0.0, hold_s: float = 0.03):
        super().__init__(daemon=True, name="faulty-proxy")
        self.rng = random.Random(seed)
        self.p = dict(drop=drop, dup=dup, reorder=reorder, corrupt=corrupt)
        self.hold_s = hold_s
        self.faults = threading.Event()
        self.blackout = threading.Event()
        self.stop_flag = threading.Event()
        self.counts: Counter = Counter()
        self.a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # autopilot side
        self.a.bind(("127.0.0.1", listen_port))
        self.b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # plant side
        self.b.bind(("127.0.0.1", 0))
        self.plant = ("127.0.0.1", plant_port)  # may be set before start()
        self.autopilot = None
        self._held: dict[str, tuple[float, bytes]] = {}

    def _out(self, direction: str, data: bytes) -> None:
        try:
            if direction == "to_plant":
                self.b.sendto(data, self.plant)
            elif self.autopilot is not None:
                self.a.sendto(data, self.autopilot)
        except OSError:
            pass

    def _forward(self, direction: str, data: bytes) -> None:
        self.counts[f"{direction}_datagrams"] += 1
        if self.blackout.is_set():
            self.counts["blackout_dropped"] += 1
            return
        held = self._held.pop(direction, None)
        if self.faults.is_set():
            r, p = self.rng, self.p
            if r.random() < p["drop"]:
                self.counts["dropped"] += 1
                data = None
            elif direction == "to_autopilot" and r.random() < p["corrupt"]:
                b = bytearray(data)
                b[r.randrange(len(b))] ^= 1 << r.randrange(8)
                data = bytes(b)
                self.counts["corrupted"] += 1
            if data is not None and held is None and r.random() < p["reorder"]:
                self._held[direction] = (time.monotonic(), data)
                self.counts["reordered"] += 1
                return
            if data is not None and r.random() < p["dup"]:
                self._out(direction, data)
                self.counts["duplicated"] += 1
        if data is not None:
            self._out(direction, data)
        if held is not None:
            self._out(direction, held[1])  # after the newer one: out of order

    def run(self) -> None:
        while not self.stop_flag.is_set():
            ready = select.select([self.a, self.b], [], [], 0.01)[0]
            for s in ready:
                data, addr = s.recvfrom(4096)
                if s is self.a:
                    self.autopilot = addr
                    self._forward("to_plant", data)
                else:
                    self._forward("to_autopilot", data)
            now = time.monotonic()
            for direction, (t, data) in list(self._held.items()):
                if now - t > self.hold_s:
                    del self._held[direction]
                    self._out(direction, data)

    def close(self) -> None:
        self.stop_flag.set()
        self.join(timeout=2)
        self.a.close()
        self.b.close()

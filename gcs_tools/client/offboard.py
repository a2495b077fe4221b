"""Offboard control of one vehicle: SET_POSITION_TARGET_LOCAL_NED and SET_ATTITUDE_TARGET
built with the type_mask of what is given (``position_target``, ``attitude_target``), sent once
(``Vehicle.send_position_target``, ``send_attitude_target``) or streamed at a fixed wall rate
from a thread (``OffboardStream``), each stamped with the vehicle's predicted simulated time.
``Offboard`` is a mixin of ``Vehicle``: it uses the connection's ``send``, ``mav`` and
``sim_time_now_s``, and ``set_mode``.
"""

from __future__ import annotations

import threading
import time
from typing import Callable, Sequence

import numpy as np

from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.frames import quat_wxyz_from_euler
from autopilot.mavlink.modes import Mode

from .results import CommandAck


class Offboard:
    """Setpoints: one at a time, or a stream (``offboard``)."""

    def send_position_target(self, pos_ned_m: Sequence[float] | None = None,
                             vel_ned_mps: Sequence[float] | None = None,
                             acc_ned_mps2: Sequence[float] | None = None,
                             yaw_rad: float | None = None) -> None:
        """One SET_POSITION_TARGET_LOCAL_NED; what is None is masked out (type_mask)."""
        self.send(position_target(self.mav, self.sysid, self.compid,
                                  int(self.sim_time_now_s() * 1e3),
                                  pos_ned_m, vel_ned_mps, acc_ned_mps2, yaw_rad))

    def send_attitude_target(self, euler_rad: Sequence[float], thrust: float | None = None
                             ) -> None:
        """One SET_ATTITUDE_TARGET (ZYX Euler angles; body rates ignored; thrust 0..1 or
        None: ignored)."""
        self.send(attitude_target(self.mav, self.sysid, self.compid,
                                  int(self.sim_time_now_s() * 1e3),
                                  euler_rad, thrust))

    def offboard(self, rate_hz: float = 20.0) -> "OffboardStream":
        """A stream of setpoints at ``rate_hz`` wall time; ``stream.set(...)`` changes what it
        sends, ``stream.follow(fn)`` sends ``fn(sim_time_s)``. Use as a context manager;
        ``stream.start_mode()`` switches to OFFBOARD once setpoints flow (PX4's rule)."""
        return OffboardStream(self, rate_hz)


def position_target(mav, sysid: int, compid: int, time_boot_ms: int, pos_ned_m=None,
                    vel_ned_mps=None, acc_ned_mps2=None, yaw_rad=None):
    """A SET_POSITION_TARGET_LOCAL_NED with the type_mask of what is given."""
    mask = d.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
    xyz: list[float] = []
    for i, vec in enumerate((pos_ned_m, vel_ned_mps, acc_ned_mps2)):
        if vec is None:  # its three bits (X, Y, Z _IGNORE), and zeros on the wire
            mask |= 0b111 << (3 * i)
            xyz += [0.0, 0.0, 0.0]
        else:
            xyz += [float(x) for x in vec]
    if yaw_rad is None:
        mask |= d.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    return mav.set_position_target_local_ned_encode(
        time_boot_ms, sysid, compid, d.MAV_FRAME_LOCAL_NED, mask, *xyz,
        0.0 if yaw_rad is None else float(yaw_rad), 0.0)


def attitude_target(mav, sysid: int, compid: int, time_boot_ms: int, euler_rad,
                    thrust: float | None = None):
    """A SET_ATTITUDE_TARGET of ZYX Euler angles, body rates ignored."""
    q = quat_wxyz_from_euler(np.asarray(euler_rad, dtype=float))
    mask = (d.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
            | d.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
            | d.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)
    if thrust is None:
        mask |= d.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
    fields = dict(time_boot_ms=time_boot_ms, target_system=sysid, target_component=compid,
                  type_mask=mask, q=[float(x) for x in q], body_roll_rate=0.0,
                  body_pitch_rate=0.0, body_yaw_rate=0.0,
                  thrust=0.5 if thrust is None else float(thrust))
    return mav.set_attitude_target_encode(**fields, **zero_extensions(
        d.MAVLink_set_attitude_target_message, fields))


def zero_extensions(cls, given: dict) -> dict:
    """Zeros for the fields of message class ``cls`` that ``given`` lacks: the extension fields
    that differ between pymavlink releases, since the dialect is generated from the installed
    one's XML (SET_ATTITUDE_TARGET's ``thrust_body``, float[3], is in some MAVLink versions and
    in none of pymavlink 2.4.40 .. 2.4.50). A zero extension is what a receiver that lacks the
    field sees anyway (MAVLink 2 trims trailing zeros)."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    types = dict(zip(cls.fieldnames, cls.fieldtypes))
    out = {}
    for name in cls.fieldnames:
        if name not in given:
            zero = 0.0 if types[name] in ("float", "double") else 0
            out[name] = [zero] * lengths[name] if lengths[name] else zero
    return out


class OffboardStream:
    """Sends setpoints at a fixed wall rate from a thread until closed: a constant one
    (``set``, position-target keywords) or one computed from the vehicle's simulated time
    (``follow(fn)``; ``fn(sim_time_s)``, called with ``Vehicle.sim_time_now_s()``, returns
    position-target keywords, or
    ``{"euler_rad": ..., "thrust": ...}`` for an attitude target)."""

    def __init__(self, vehicle, rate_hz: float):
        if not 0 < rate_hz <= 250:
            raise ValueError(f"offboard rate {rate_hz} Hz: expected 0 < rate <= 250")
        self.vehicle = vehicle
        self.period_s = 1.0 / rate_hz
        self._source: Callable[[float], dict] | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.sent = 0
        self.errors: list[str] = []
        self._thread = threading.Thread(target=self._run, daemon=True, name="offboard")

    def set(self, pos_ned_m=None, vel_ned_mps=None, acc_ned_mps2=None, yaw_rad=None) -> None:
        target = dict(pos_ned_m=pos_ned_m, vel_ned_mps=vel_ned_mps, acc_ned_mps2=acc_ned_mps2,
                      yaw_rad=yaw_rad)
        self.follow(lambda t_s: target)

    def follow(self, source: Callable[[float], dict]) -> None:
        with self._lock:
            self._source = source

    def start_mode(self) -> CommandAck:
        """Switch to OFFBOARD after the first setpoints went out."""
        deadline = time.monotonic() + 2.0
        while self.sent < 3 and time.monotonic() < deadline:
            time.sleep(self.period_s)
        return self.vehicle.set_mode(Mode.OFFBOARD)

    def _run(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            with self._lock:
                source = self._source
            if source is not None:
                try:
                    target = source(self.vehicle.sim_time_now_s())
                    if "euler_rad" in target:
                        self.vehicle.send_attitude_target(**target)
                    else:
                        self.vehicle.send_position_target(**target)
                    self.sent += 1
                except Exception as exc:  # a bad source stops the stream, visibly
                    self.errors.append(f"{type(exc).__name__}: {exc}")
                    return
            next_t += self.period_s
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def __enter__(self) -> "OffboardStream":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

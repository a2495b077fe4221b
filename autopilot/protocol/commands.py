"""The command protocol of one link: COMMAND_LONG and COMMAND_INT through one table
MAV_CMD -> handler -> (MAV_RESULT, reason), every command answered by exactly one COMMAND_ACK.

Rules (checklist items 9-11; mavlink-devguide services/command.md):

* The ACK echoes ``command``, is addressed to the sender's sysid/compid (MAVSDK drops ACKs
  addressed to anyone else) and leaves from compid 1 (the node's codec). Commands addressed to
  another system or component are not ours and get no ACK; broadcast (0) is ours.
* Unknown command -> MAV_RESULT_UNSUPPORTED. A handler that raises -> MAV_RESULT_FAILED, the
  exception logged and counted (``errors``), never raised out of ``on_message``.
* NaN parameters mean "unset" (MAVSDK fills unset params with NaN, checklist item 10): a
  handler sees None for them. COMMAND_INT x/y equal to INT32_MAX are unset too. Infinite values
  and values outside a command's declared ranges are refused with MAV_RESULT_DENIED and a
  STATUSTEXT saying why, before the handler runs.
* A COMMAND_LONG retry (same sender, command and parameters, ``confirmation > 0``, within
  ``retry_window_s`` of the first) is ACKed again with the first result and not executed again,
  so a lost ACK never makes a vehicle act twice. Requests for a message (REQUEST_MESSAGE, 520,
  410, 510) are idempotent and answered again in full.
* A command declared for one form only is answered COMMAND_INT_ONLY / COMMAND_LONG_ONLY in the
  other.
* Any result other than ACCEPTED / IN_PROGRESS with a reason also sends that reason as
  STATUSTEXT (severity WARNING) on the link, so a user sees why (e.g. a failed pre-arm check).

Handlers are the vehicle's (``register``), except the protocol-level ones implemented here:
REQUEST_MESSAGE (512) and REQUEST_AUTOPILOT_CAPABILITIES (520) through ``message_builder``
(the messages are sent right after the ACK, so a script that waits for the ACK and then for the
message sees both), SET_MESSAGE_INTERVAL (511) and GET_MESSAGE_INTERVAL (510) through the link's
``StreamScheduler``, GET_HOME_POSITION (410) as REQUEST_MESSAGE(HOME_POSITION), and
PREFLIGHT_REBOOT_SHUTDOWN (246) answered UNSUPPORTED (a SITL autopilot is restarted by its
launcher).

A handler is ``handler(now_s, cmd: Command) -> (MAV_RESULT, reason)`` (reason "" when there is
nothing to say); it may return a third element, a callable run after the ACK is sent.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Callable, Iterable

from ..mavlink.codec import dialect as d
from .streams import StreamScheduler
from .telemetry import statustext

log = logging.getLogger(__name__)

INT32_MAX = 2 ** 31 - 1
PARAM_KEYS = ("p1", "p2", "p3", "p4", "p5", "p6", "p7")
_REQUESTS = frozenset({  # idempotent requests: a retry asks for the message again, so answer it
    d.MAV_CMD_REQUEST_MESSAGE, d.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    d.MAV_CMD_GET_HOME_POSITION, d.MAV_CMD_GET_MESSAGE_INTERVAL})
_GLOBAL_FRAMES = {d.MAV_FRAME_GLOBAL, d.MAV_FRAME_GLOBAL_RELATIVE_ALT, d.MAV_FRAME_GLOBAL_INT,
                  d.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, d.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                  d.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT}


@dataclass(frozen=True)
class Command:
    """One received command, unset parameters as None.

    For COMMAND_INT, ``x``/``y`` are the raw int32 (lat/lon * 1e7 in global frames, local
    positions * 1e4 otherwise) and ``p5``/``p6`` carry the same values as floats, ``p7`` = z.
    """

    command: int
    p1: float | None
    p2: float | None
    p3: float | None
    p4: float | None
    p5: float | None
    p6: float | None
    p7: float | None
    is_int: bool = False
    frame: int | None = None
    x: int | None = None
    y: int | None = None
    confirmation: int = 0
    source_system: int = 0
    source_component: int = 0

    def params(self) -> tuple[float | None, ...]:
        return tuple(getattr(self, k) for k in PARAM_KEYS)


Result = tuple  # (MAV_RESULT, reason) or (MAV_RESULT, reason, after_ack)
Handler = Callable[[float, Command], Result]


@dataclass(frozen=True)
class CommandSpec:
    """A table row: the handler, declared ranges per parameter key (``"p1"``.. ``"p7"``; both
    ends inclusive; None parameters are not checked) and the forms it accepts."""

    handler: Handler
    ranges: dict[str, tuple[float, float]]
    forms: frozenset[str] = frozenset({"long", "int"})


def _unset(v: float) -> float | None:
    return None if math.isnan(v) else float(v)


class CommandDispatcher:
    """COMMAND_LONG / COMMAND_INT on one link.

    Parameters
    ----------
    send : sends a generated message back on this link
    sysid, compid : ours (commands for others are ignored)
    streams : this link's scheduler (SET/GET_MESSAGE_INTERVAL, MESSAGE_INTERVAL requests)
    message_builder : ``(message_id, params p2..p7) -> list of messages`` for REQUEST_MESSAGE;
        an empty list means "cannot send that message" (DENIED)
    retry_window_s : how long a COMMAND_LONG retry is recognised (MAVSDK retries for ~2 s)
    """

    def __init__(self, send: Callable[[object], None], *, sysid: int = 1, compid: int = 1,
                 streams: StreamScheduler | None = None,
                 message_builder: Callable[[int, tuple], list] | None = None,
                 retry_window_s: float = 3.0):
        self.send = send
        self.sysid, self.compid = sysid, compid
        self.streams = streams
        self.message_builder = message_builder
        self.retry_window_s = retry_window_s
        self.table: dict[int, CommandSpec] = {}
        self.errors = 0
        self.acks_sent = 0
        self._last: dict[tuple, tuple] = {}  # (sys, comp, cmd) -> (t, params, result, reason)
        self._register_protocol_commands()

    # -- table --------------------------------------------------------------------------------
    def register(self, command: int, handler: Handler,
                 ranges: dict[str, tuple[float, float]] | None = None,
                 forms: Iterable[str] = ("long", "int")) -> None:
        """Add or replace the handler of ``command``."""
        bad = set(ranges or {}) - set(PARAM_KEYS)
        if bad:
            raise ValueError(f"unknown parameter keys {sorted(bad)}; use {PARAM_KEYS}")
        self.table[int(command)] = CommandSpec(handler, dict(ranges or {}), frozenset(forms))

    def _register_protocol_commands(self) -> None:
        self.register(d.MAV_CMD_REQUEST_MESSAGE, self._request_message, {"p1": (0, 2 ** 24 - 1)})
        self.register(d.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, self._request_capabilities)
        self.register(d.MAV_CMD_SET_MESSAGE_INTERVAL, self._set_message_interval,
                      {"p1": (0, 2 ** 24 - 1), "p2": (-1, 2 ** 31 - 1)})
        self.register(d.MAV_CMD_GET_MESSAGE_INTERVAL, self._get_message_interval,
                      {"p1": (0, 2 ** 24 - 1)})
        self.register(d.MAV_CMD_GET_HOME_POSITION, self._get_home_position)
        self.register(d.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, lambda now_s, cmd: (
            d.MAV_RESULT_UNSUPPORTED, "reboot/shutdown not supported: restart the SITL"))

    # -- messages -----------------------------------------------------------------------------
    def on_message(self, now_s: float, msg) -> bool:
        """Handle COMMAND_LONG / COMMAND_INT; returns False for any other message."""
        kind = msg.get_type()
        if kind not in ("COMMAND_LONG", "COMMAND_INT"):
            return False
        if msg.target_system not in (0, self.sysid) or msg.target_component not in (
                0, self.compid):
            return True  # someone else's command: theirs to ACK
        cmd = self._decode(msg)
        key = (cmd.source_system, cmd.source_component, cmd.command)
        if not cmd.is_int and cmd.confirmation > 0 and cmd.command not in _REQUESTS:
            last = self._last.get(key)
            if (last is not None and now_s - last[0] <= self.retry_window_s
                    and _same(last[1], cmd.params())):
                self._ack(cmd, last[2], "")  # a retry: same answer, not executed again
                return True
        result, reason, after = self._dispatch(now_s, cmd)
        self._last[key] = (now_s, cmd.params(), result, reason)
        self._ack(cmd, result, reason)
        if after is not None:
            try:
                after()
            except Exception:
                self.errors += 1
                log.exception("command %d: action after ACK failed", cmd.command)
        return True

    def _decode(self, msg) -> Command:
        src = dict(source_system=msg.get_srcSystem(), source_component=msg.get_srcComponent())
        if msg.get_type() == "COMMAND_LONG":
            return Command(msg.command, *(_unset(getattr(msg, f"param{i}")) for i in range(1, 8)),
                           is_int=False, confirmation=msg.confirmation, **src)
        x = None if msg.x == INT32_MAX else int(msg.x)
        y = None if msg.y == INT32_MAX else int(msg.y)
        return Command(msg.command, _unset(msg.param1), _unset(msg.param2), _unset(msg.param3),
                       _unset(msg.param4), None if x is None else float(x),
                       None if y is None else float(y), _unset(msg.z), is_int=True,
                       frame=msg.frame, x=x, y=y, **src)

    def _dispatch(self, now_s: float, cmd: Command) -> tuple[int, str, Callable | None]:
        spec = self.table.get(cmd.command)
        name = _command_name(cmd.command)
        if spec is None:
            return d.MAV_RESULT_UNSUPPORTED, "", None
        form = "int" if cmd.is_int else "long"
        if form not in spec.forms:
            only = d.MAV_RESULT_COMMAND_INT_ONLY if "int" in spec.forms else (
                d.MAV_RESULT_COMMAND_LONG_ONLY)
            return only, f"{name}: send it as COMMAND_{'INT' if form == 'long' else 'LONG'}", None
        problem = _check_values(cmd, spec, name)
        if problem:
            return d.MAV_RESULT_DENIED, problem, None
        try:
            out = spec.handler(now_s, cmd)
            result, reason = int(out[0]), str(out[1] or "")
            after = out[2] if len(out) > 2 else None
        except Exception as e:  # a handler bug must never take the loop down
            self.errors += 1
            log.exception("command %s failed in its handler", name)
            return d.MAV_RESULT_FAILED, f"{name}: internal error ({type(e).__name__})", None
        return result, reason, after

    def _ack(self, cmd: Command, result: int, reason: str) -> None:
        self.send(d.MAVLink_command_ack_message(
            command=cmd.command, result=result, progress=0, result_param2=0,
            target_system=cmd.source_system, target_component=cmd.source_component))
        self.acks_sent += 1
        if reason and result not in (d.MAV_RESULT_ACCEPTED, d.MAV_RESULT_IN_PROGRESS):
            for m in statustext(reason, d.MAV_SEVERITY_WARNING):
                self.send(m)

    # -- protocol-level handlers ----------------------------------------------------------------
    def _request_message(self, now_s: float, cmd: Command):
        if cmd.p1 is None:
            return d.MAV_RESULT_DENIED, "REQUEST_MESSAGE: param1 (message id) is unset"
        mid, extra = int(cmd.p1), cmd.params()[1:]
        if mid == d.MAVLINK_MSG_ID_MESSAGE_INTERVAL and self.streams is not None:
            if extra[0] is None:
                return d.MAV_RESULT_DENIED, "MESSAGE_INTERVAL request: param2 (id) is unset"
            msgs = [self.streams.message_interval(int(extra[0]))]
        else:
            msgs = list(self.message_builder(mid, extra)) if self.message_builder else []
        if not msgs:
            return d.MAV_RESULT_DENIED, f"message {mid} is not available"
        return d.MAV_RESULT_ACCEPTED, "", lambda: [self.send(m) for m in msgs]

    def _request_capabilities(self, now_s: float, cmd: Command):
        if cmd.p1 is not None and cmd.p1 != 1:
            return d.MAV_RESULT_ACCEPTED, ""  # p1 = 0: "do not send", nothing to do
        return self._request_message(now_s, _with_p1(cmd, d.MAVLINK_MSG_ID_AUTOPILOT_VERSION))

    def _get_home_position(self, now_s: float, cmd: Command):
        return self._request_message(now_s, _with_p1(cmd, d.MAVLINK_MSG_ID_HOME_POSITION))

    def _set_message_interval(self, now_s: float, cmd: Command):
        if self.streams is None:
            return d.MAV_RESULT_UNSUPPORTED, "no stream scheduler on this link"
        if cmd.p1 is None:
            return d.MAV_RESULT_DENIED, "SET_MESSAGE_INTERVAL: param1 (message id) is unset"
        ok, reason = self.streams.set_interval(int(cmd.p1), 0.0 if cmd.p2 is None else cmd.p2)
        return (d.MAV_RESULT_ACCEPTED, "") if ok else (d.MAV_RESULT_DENIED, reason)

    def _get_message_interval(self, now_s: float, cmd: Command):
        if self.streams is None:
            return d.MAV_RESULT_UNSUPPORTED, "no stream scheduler on this link"
        if cmd.p1 is None:
            return d.MAV_RESULT_DENIED, "GET_MESSAGE_INTERVAL: param1 (message id) is unset"
        reply = self.streams.message_interval(int(cmd.p1))
        return d.MAV_RESULT_ACCEPTED, "", lambda: self.send(reply)


def _with_p1(cmd: Command, p1: float) -> Command:
    return Command(cmd.command, float(p1), *cmd.params()[1:], is_int=cmd.is_int,
                   frame=cmd.frame, x=cmd.x, y=cmd.y, confirmation=cmd.confirmation,
                   source_system=cmd.source_system, source_component=cmd.source_component)


def _check_values(cmd: Command, spec: CommandSpec, name: str) -> str:
    """The reason the values are refused, or ""."""
    for key, v in zip(PARAM_KEYS, cmd.params()):
        if v is not None and not math.isfinite(v):
            return f"{name}: {key} = {v} is not finite"
        rng = spec.ranges.get(key)
        if v is not None and rng is not None and not rng[0] <= v <= rng[1]:
            return f"{name}: {key} = {v:g} outside [{rng[0]:g}, {rng[1]:g}]"
    if cmd.is_int and cmd.frame in _GLOBAL_FRAMES:
        if cmd.x is not None and abs(cmd.x) > 900_000_000:
            return f"{name}: latitude {cmd.x * 1e-7:g} deg outside [-90, 90]"
        if cmd.y is not None and abs(cmd.y) > 1_800_000_000:
            return f"{name}: longitude {cmd.y * 1e-7:g} deg outside [-180, 180]"
    return ""


def _same(a: tuple, b: tuple) -> bool:
    return all((x is None and y is None) or (x is not None and y is not None and x == y)
               for x, y in zip(a, b))


def _command_name(command: int) -> str:
    entry = d.enums.get("MAV_CMD", {}).get(command)
    return entry.name.replace("MAV_CMD_", "") if entry is not None else f"command {command}"

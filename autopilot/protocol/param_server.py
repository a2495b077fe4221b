"""The parameter protocol of one link over the shared ``ParamStore`` (checklist item 12,
mavlink-devguide services/parameter.md).

* PARAM_REQUEST_LIST -> every PARAM_VALUE with ``param_count`` and ``param_index``, paced:
  ``on_tick`` sends at most ``per_tick`` of them, so a list never floods one tick of the loop.
  A new request restarts the list.
* PARAM_REQUEST_READ by name (``param_index == -1``) or by index -> PARAM_VALUE at once; an
  unknown name or index -> PARAM_ERROR (MAV_PARAM_ERROR_DOES_NOT_EXIST).
* PARAM_SET -> validated against the table. Accepted: applied, persisted, and PARAM_VALUE
  ``broadcast`` on every link (the spec's rule, so every GCS stays current; a controller gain
  then reaches the running controller at the next tick, ``control/gain_params.py``); a
  parameter the table marks ``reboot_required`` (read only at start: CTL_CONTROLLER, the 2018
  funnels PPC_RHO* and PPC6_RHO*) is also announced on
  every link as a WARNING STATUSTEXT "<NAME>: reboot required to apply" (just before the
  PARAM_VALUE) when its value changed, since nothing changes in flight (PX4 flags such
  parameters ``reboot_required`` in its metadata; QGroundControl and MAVProxy show the
  text). Refused (unknown name, out of range, not an integer for an int
  parameter, NaN/inf, a combination an ``on_set`` rule of ``params.RULES`` forbids): nothing
  changes; the sender gets PARAM_ERROR (DOES_NOT_EXIST or VALUE_OUT_OF_RANGE, the closest codes
  MAV_PARAM_ERROR has for type, finiteness and combination errors), a STATUSTEXT with the
  reason, and, for a known name, a
  PARAM_VALUE with the unchanged value (checklist 2.5: clients that predate PARAM_ERROR wait
  for a PARAM_VALUE and otherwise resend). A value applied but not saved to the file is still
  broadcast, with a STATUSTEXT warning.
* Every value travels as MAV_PARAM_TYPE_REAL32; the incoming ``param_type`` is not used to
  reinterpret the bits (a byte-wise int arrives as a tiny non-integral float and is refused).

PARAM_ERROR's fields (development.xml/common.xml id 345): target_system, target_component (the
requester), param_id, param_index (-1 when the id identifies the parameter), error
(MAV_PARAM_ERROR).
"""

from __future__ import annotations

import logging
from typing import Callable

from ..mavlink.codec import dialect as d
from ..params import ParamNotPersisted, ParamRejected, ParamStore
from .telemetry import statustext

log = logging.getLogger(__name__)

_ERROR_CODE = {
    ParamRejected.UNKNOWN: d.MAV_PARAM_ERROR_DOES_NOT_EXIST,
    ParamRejected.OUT_OF_RANGE: d.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE,
    ParamRejected.WRONG_TYPE: d.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE,
    ParamRejected.NOT_FINITE: d.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE,
    ParamRejected.CONFLICT: d.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE,
}


def _name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]


class ParamServer:
    """PARAM_* on one link.

    Parameters
    ----------
    store : the shared parameter store
    send : sends a generated message back on this link
    broadcast : sends a message on every link (default: ``send``)
    sysid, compid : ours (requests for others are ignored)
    per_tick : PARAM_VALUEs of a list sent per ``on_tick``
    on_change : called with (name, value) after an accepted change (for a caller that acts at
        once; the vehicle and the typed views follow ``ParamStore.version`` instead)
    """

    def __init__(self, store: ParamStore, send: Callable[[object], None],
                 broadcast: Callable[[object], None] | None = None, *, sysid: int = 1,
                 compid: int = 1, per_tick: int = 5,
                 on_change: Callable[[str, float], None] | None = None):
        self.store = store
        self.send = send
        self.broadcast = broadcast or send
        self.sysid, self.compid = sysid, compid
        self.per_tick = max(1, int(per_tick))
        self.on_change = on_change
        self._pending: list[int] = []  # indices of a list in progress

    @property
    def listing(self) -> bool:
        return bool(self._pending)

    def value_message(self, name: str):
        return d.MAVLink_param_value_message(
            param_id=name.encode("ascii"), param_value=self.store.get(name),
            param_type=d.MAV_PARAM_TYPE_REAL32, param_count=len(self.store),
            param_index=self.store.index_of(name))

    # -- messages -----------------------------------------------------------------------------
    def on_message(self, now_s: float, msg) -> bool:
        """Handle PARAM_REQUEST_LIST / _READ / PARAM_SET; False for any other message."""
        kind = msg.get_type()
        if kind not in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            return False
        if msg.target_system not in (0, self.sysid) or msg.target_component not in (
                0, self.compid):
            return True
        if kind == "PARAM_REQUEST_LIST":
            self._pending = list(range(len(self.store)))
        elif kind == "PARAM_REQUEST_READ":
            self._read(msg)
        else:
            self._set(msg)
        return True

    def on_tick(self, now_s: float) -> None:
        """Send the next few PARAM_VALUEs of a list in progress."""
        if not self._pending:
            return
        batch, self._pending = self._pending[:self.per_tick], self._pending[self.per_tick:]
        for i in batch:
            self.send(self.value_message(self.store.name_at(i)))

    def _read(self, msg) -> None:
        name = _name(msg.param_id)
        try:
            if msg.param_index >= 0:
                name = self.store.name_at(msg.param_index)
            else:
                self.store.spec(name)
        except ParamRejected as e:
            self._error(msg, name, msg.param_index, e)
            return
        self.send(self.value_message(name))

    def _set(self, msg) -> None:
        name = _name(msg.param_id)
        version = self.store.version
        try:
            value = self.store.set(name, msg.param_value)
        except ParamRejected as e:
            self._error(msg, name, -1, e)
            if name in self.store:  # the unchanged value, for clients that wait for one
                self.send(self.value_message(name))
            return
        except ParamNotPersisted as e:
            log.warning("%s", e)
            for m in statustext(f"PARAM {name} set but not saved", d.MAV_SEVERITY_WARNING):
                self.broadcast(m)
            value = self.store.get(name)
        if self.store.spec(name).reboot_required and self.store.version != version:
            # before the PARAM_VALUE, so a client that stops listening at the value has it;
            # at most 42 characters: one STATUSTEXT, no chunks for old clients to join
            for m in statustext(f"{name}: reboot required to apply", d.MAV_SEVERITY_WARNING):
                self.broadcast(m)
        self.broadcast(self.value_message(name))
        if self.on_change is not None:
            try:
                self.on_change(name, value)
            except Exception:
                log.exception("parameter %s: change callback failed", name)

    def _error(self, msg, name: str, index: int, e: ParamRejected) -> None:
        self.send(d.MAVLink_param_error_message(
            target_system=msg.get_srcSystem(), target_component=msg.get_srcComponent(),
            param_id=name.encode("ascii", "replace")[:16], param_index=int(index),
            error=_ERROR_CODE[e.kind]))
        for m in statustext(f"PARAM refused: {e}", d.MAV_SEVERITY_WARNING):
            self.send(m)

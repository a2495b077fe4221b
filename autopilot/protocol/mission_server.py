"""The mission protocol of one link (checklist items 14-16, mavlink-devguide services/mission.md):
upload, download and clear of MISSION_*_INT plans, for the mission (0) and fence (1) types,
over one shared ``MissionStore`` per type.

* Upload: MISSION_COUNT -> we ask MISSION_REQUEST_INT(0), (1), ... -> MISSION_ITEM_INT each ->
  MISSION_ACK(ACCEPTED). Our outstanding request is sent again after ``timeout_s`` without the
  item; after ``retries`` resends without an answer we give up with MISSION_ACK(ERROR). A
  MISSION_COUNT from the same GCS during an upload restarts it (its retry of a lost first
  request). A duplicate of the previous item is ignored; an item ahead of the one asked for
  ends the upload with INVALID_SEQUENCE. An upload of count 0 clears the plan.
* Download: MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT or the deprecated
  MISSION_REQUEST (both answered with MISSION_ITEM_INT) -> the GCS's MISSION_ACK. The items
  come from a copy taken at the list request, so an upload on another link cannot mix plans.
  MISSION_COUNT is sent again if no request follows within ``timeout_s`` (``retries`` times).
* MISSION_CLEAR_ALL -> MISSION_ACK(ACCEPTED); type ALL (255) clears mission and fence.
* Rally plans (2) are answered MISSION_ACK(UNSUPPORTED); AUTOPILOT_VERSION does not claim
  MISSION_RALLY.
* An upload replaces the stored plan only when it is complete and every item and the whole plan
  are valid (``autopilot.mavlink.mission_plan``: ``validate_item`` on each item as it arrives,
  so the first bad one ends the upload with its MAV_MISSION_RESULT and a STATUSTEXT saying why;
  ``validate_plan`` at the end) and the vehicle's own ``vehicle_check`` agrees (what a valid
  plan may still not be flyable for): an interrupted, cancelled or refused upload leaves the
  previous plan active. ``on_change(mission_type, items)`` tells the vehicle about the new plan.
* MISSION_SET_CURRENT (answered by MISSION_CURRENT) and MAV_CMD_DO_SET_MISSION_CURRENT (224,
  ``do_set_mission_current`` is its command handler) go through the ``set_current`` callback.

Items (``mission_plan.MissionItem``) are stored exactly as received, so a download returns what
was uploaded. Seq 0 is the first real item (PX4's convention; home is not an item); what the
vehicle flies of a plan (ArduPilot's home at seq 0) is ``vehicle_commands.plan_callbacks``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Callable

from ..mavlink.codec import dialect as d
from ..mavlink.mission_plan import FENCE, MISSION, MissionItem, validate_item, validate_plan
from .telemetry import statustext

log = logging.getLogger(__name__)

ALL = d.MAV_MISSION_TYPE_ALL
SUPPORTED_TYPES = (MISSION, FENCE)  # rally plans are answered UNSUPPORTED


class MissionStore:
    """The active plan of one mission type; ``version`` counts replacements."""

    def __init__(self, mission_type: int):
        self.mission_type = mission_type
        self.items: tuple[MissionItem, ...] = ()
        self.version = 0

    def __len__(self) -> int:
        return len(self.items)

    def replace(self, items) -> None:
        self.items = tuple(items)
        self.version += 1

    def clear(self) -> None:
        self.replace(())


# -- the machine --------------------------------------------------------------------------------
@dataclass
class _Upload:
    partner: tuple[int, int]
    mission_type: int
    count: int
    items: list
    last_sent_s: float
    retries: int = 0


@dataclass
class _Download:
    partner: tuple[int, int]
    mission_type: int
    items: tuple
    last_activity_s: float
    retries: int = 0
    requested: bool = False


class MissionServer:
    """MISSION_* on one link.

    Parameters
    ----------
    send : sends a generated message back on this link
    stores : mission type -> MissionStore, shared by every link (default: fresh stores)
    timeout_s, retries : resend our outstanding message after ``timeout_s``; give up after
        ``retries`` resends (the spec's 5). The default 1 s (the spec says 250 ms for items on a
        radio link) leaves room for a loaded 2-core machine; resends are harmless either way.
    max_items : larger uploads are refused with NO_SPACE
    on_change : ``(mission_type, items)`` after a plan was replaced or cleared
    vehicle_check : ``(mission_type, items) -> reason`` ("" = fine), the vehicle's own
        refusal (DENIED), e.g. a model that cannot fly horizontal waypoints
    set_current : ``(seq, reset) -> reason`` ("" = done) for MISSION_SET_CURRENT and
        DO_SET_MISSION_CURRENT
    mission_current : builds the vehicle's MISSION_CURRENT (sent after MISSION_SET_CURRENT)
    """

    def __init__(self, send: Callable[[object], None],
                 stores: dict[int, MissionStore] | None = None, *, sysid: int = 1,
                 compid: int = 1, timeout_s: float = 1.0, retries: int = 5,
                 max_items: int = 1000,
                 on_change: Callable[[int, tuple], None] | None = None,
                 vehicle_check: Callable[[int, tuple], str] | None = None,
                 set_current: Callable[[int, bool], str] | None = None,
                 mission_current: Callable[[], object] | None = None):
        self.send = send
        self.stores = {} if stores is None else stores
        for t in SUPPORTED_TYPES:  # shared with the other links: add what is missing once
            self.stores.setdefault(t, MissionStore(t))
        self.sysid, self.compid = sysid, compid
        self.timeout_s, self.retries, self.max_items = timeout_s, retries, max_items
        self.on_change, self.vehicle_check = on_change, vehicle_check
        self.set_current, self.mission_current = set_current, mission_current
        self.upload: _Upload | None = None
        self.download: _Download | None = None

    # -- dispatch -------------------------------------------------------------------------------
    _HANDLED = ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT",
                "MISSION_REQUEST", "MISSION_ACK", "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT")

    def on_message(self, now_s: float, msg) -> bool:
        """Handle the MISSION_* messages; False for any other message."""
        kind = msg.get_type()
        if kind not in self._HANDLED:
            return False
        if msg.target_system not in (0, self.sysid) or msg.target_component not in (
                0, self.compid):
            return True
        getattr(self, "_on_" + kind.lower())(now_s, msg)
        return True

    def on_tick(self, now_s: float) -> None:
        """Resend what is outstanding after a timeout, or give up."""
        up = self.upload
        if up is not None and now_s - up.last_sent_s >= self.timeout_s:
            if up.retries >= self.retries:
                self.upload = None
                reason = (f"mission upload: no item {len(up.items)} after {self.retries} "
                          f"retries; previous plan kept")
                log.warning("%s", reason)
                self._ack(up.partner, up.mission_type, d.MAV_MISSION_ERROR, reason)
            else:
                up.retries += 1
                self._request_item(up, now_s)
        dn = self.download
        if dn is not None and now_s - dn.last_activity_s >= self.timeout_s:
            if dn.requested or dn.retries >= self.retries:
                self.download = None  # the GCS asks again itself, or gave up
            else:
                dn.retries += 1
                dn.last_activity_s = now_s
                self._send_count(dn.partner, dn.mission_type, len(dn.items))

    # -- upload ---------------------------------------------------------------------------------
    def _on_mission_count(self, now_s: float, msg) -> None:
        partner, mtype = _partner(msg), _type(msg)
        if mtype not in SUPPORTED_TYPES:
            self._ack(partner, mtype, d.MAV_MISSION_UNSUPPORTED,
                      f"mission type {mtype} not supported")
            return
        if self.upload is not None and self.upload.partner != partner:
            self._ack(partner, mtype, d.MAV_MISSION_DENIED, "another mission upload is running")
            return
        if msg.count > self.max_items:
            self.upload = None
            self._ack(partner, mtype, d.MAV_MISSION_NO_SPACE,
                      f"{msg.count} items: at most {self.max_items}")
            return
        if msg.count == 0:
            self.upload = None
            self._commit(partner, mtype, ())
            return
        self.upload = _Upload(partner, mtype, int(msg.count), [], now_s)
        self._request_item(self.upload, now_s)

    def _on_mission_item_int(self, now_s: float, msg) -> None:
        up = self.upload
        if up is None or _partner(msg) != up.partner:
            return  # a late duplicate after the upload ended, or not our partner
        expected = len(up.items)
        if msg.seq == expected - 1:
            return  # duplicate of the previous item (our request crossed it): keep waiting
        if msg.seq != expected:
            self._abort(up, d.MAV_MISSION_INVALID_SEQUENCE,
                        f"mission upload: got item {msg.seq}, expected {expected}")
            return
        item = MissionItem.from_msg(msg)
        result, reason = validate_item(item, up.mission_type)
        if result != d.MAV_MISSION_ACCEPTED:
            self._abort(up, result, reason)
            return
        up.items.append(item)
        up.retries = 0
        if len(up.items) < up.count:
            self._request_item(up, now_s)
            return
        self.upload = None
        result, reason = validate_plan(up.items, up.mission_type)
        if result == d.MAV_MISSION_ACCEPTED and self.vehicle_check is not None:
            reason = self.vehicle_check(up.mission_type, tuple(up.items)) or ""
            result = d.MAV_MISSION_DENIED if reason else result
        if result != d.MAV_MISSION_ACCEPTED:
            self._abort(up, result, reason)
            return
        self._commit(up.partner, up.mission_type, tuple(up.items))

    def _commit(self, partner, mtype: int, items: tuple) -> None:
        self.stores[mtype].replace(items)
        self._ack(partner, mtype, d.MAV_MISSION_ACCEPTED)
        if self.on_change is not None:
            try:
                self.on_change(mtype, items)
            except Exception:
                log.exception("mission change callback failed")

    def _abort(self, up: _Upload, result: int, reason: str) -> None:
        self.upload = None
        self._ack(up.partner, up.mission_type, result, reason + "; previous plan kept")

    def _request_item(self, up: _Upload, now_s: float) -> None:
        up.last_sent_s = now_s
        self.send(d.MAVLink_mission_request_int_message(
            target_system=up.partner[0], target_component=up.partner[1], seq=len(up.items),
            mission_type=up.mission_type))

    # -- download -------------------------------------------------------------------------------
    def _on_mission_request_list(self, now_s: float, msg) -> None:
        partner, mtype = _partner(msg), _type(msg)
        if mtype not in SUPPORTED_TYPES:
            self._ack(partner, mtype, d.MAV_MISSION_UNSUPPORTED,
                      f"mission type {mtype} not supported")
            return
        items = self.stores[mtype].items
        self.download = _Download(partner, mtype, items, now_s) if items else None
        self._send_count(partner, mtype, len(items))

    def _on_mission_request_int(self, now_s: float, msg) -> None:
        partner, mtype = _partner(msg), _type(msg)
        if mtype not in SUPPORTED_TYPES:
            self._ack(partner, mtype, d.MAV_MISSION_UNSUPPORTED,
                      f"mission type {mtype} not supported")
            return
        dn = self.download
        if dn is not None and dn.partner == partner and dn.mission_type == mtype:
            items = dn.items
            dn.requested, dn.last_activity_s = True, now_s
        else:
            items = self.stores[mtype].items  # a read outside a listing: answer from the store
        if not 0 <= msg.seq < len(items):
            self._ack(partner, mtype, d.MAV_MISSION_INVALID_SEQUENCE,
                      f"no item {msg.seq} (plan has {len(items)})")
            return
        self.send(items[msg.seq].to_msg(*partner))

    _on_mission_request = _on_mission_request_int  # deprecated, same answer: MISSION_ITEM_INT

    def _send_count(self, partner, mtype: int, count: int) -> None:
        self.send(d.MAVLink_mission_count_message(target_system=partner[0],
                                                  target_component=partner[1], count=count,
                                                  mission_type=mtype))

    # -- acks, clear, current -------------------------------------------------------------------
    def _on_mission_ack(self, now_s: float, msg) -> None:
        partner = _partner(msg)
        if self.download is not None and self.download.partner == partner:
            self.download = None  # the GCS closed the download
        if self.upload is not None and self.upload.partner == partner:
            self.upload = None  # the GCS cancelled its upload: previous plan kept
            log.info("mission upload cancelled by the GCS (MISSION_ACK %d)", msg.type)

    def _on_mission_clear_all(self, now_s: float, msg) -> None:
        partner, mtype = _partner(msg), _type(msg)
        types = SUPPORTED_TYPES if mtype == ALL else (mtype,)
        if not set(types) <= set(SUPPORTED_TYPES):
            self._ack(partner, mtype, d.MAV_MISSION_UNSUPPORTED,
                      f"mission type {mtype} not supported")
            return
        if self.upload is not None and self.upload.mission_type in types:
            self.upload = None
        for t in types:
            self.stores[t].clear()
        self._ack(partner, mtype, d.MAV_MISSION_ACCEPTED)
        if self.on_change is not None:
            for t in types:
                try:
                    self.on_change(t, ())
                except Exception:
                    log.exception("mission change callback failed")

    def _on_mission_set_current(self, now_s: float, msg) -> None:
        reason = self._set_current(int(msg.seq), False)
        if reason:
            for m in statustext(f"MISSION_SET_CURRENT refused: {reason}",
                                d.MAV_SEVERITY_WARNING):
                self.send(m)
        if self.mission_current is not None:
            self.send(self.mission_current())

    def do_set_mission_current(self, now_s: float, cmd) -> tuple[int, str]:
        """Command handler of MAV_CMD_DO_SET_MISSION_CURRENT (224): p1 = seq (unset or -1 =
        unchanged), p2 = 1 resets the mission. Register it in the command table."""
        seq = -1 if cmd.p1 is None else int(cmd.p1)
        reason = self._set_current(seq, cmd.p2 == 1)
        return (d.MAV_RESULT_DENIED, reason) if reason else (d.MAV_RESULT_ACCEPTED, "")

    def _set_current(self, seq: int, reset: bool) -> str:
        if self.set_current is None:
            return "setting the current mission item is not supported"
        total = len(self.stores[MISSION])
        if seq != -1 and not 0 <= seq < total:
            return f"no mission item {seq} (mission has {total})"
        try:
            return self.set_current(seq, reset) or ""
        except Exception as e:
            log.exception("set_current callback failed")
            return f"internal error ({type(e).__name__})"

    def _ack(self, partner, mtype: int, result: int, reason: str = "") -> None:
        self.send(d.MAVLink_mission_ack_message(target_system=partner[0],
                                                target_component=partner[1], type=result,
                                                mission_type=mtype & 0xFF))
        if reason and result != d.MAV_MISSION_ACCEPTED:
            for m in statustext(reason, d.MAV_SEVERITY_WARNING):
                self.send(m)


def _partner(msg) -> tuple[int, int]:
    return msg.get_srcSystem(), msg.get_srcComponent()


def _type(msg) -> int:
    return int(getattr(msg, "mission_type", 0) or 0)

"""MAVLink's mission protocol for one vehicle: upload (MISSION_COUNT, then each item the
vehicle requests), download (MISSION_REQUEST_LIST, then each item), clear, with retries on wall
time; a refusal raised as ``MissionError`` with its MAV_MISSION_RESULT; and flying a plan
(MAV_CMD_MISSION_START, following MISSION_ITEM_REACHED). The items and their wire form are
``gcs_tools.missions``'s; the plan rules are ``autopilot.mavlink.mission_plan``'s. A mixin of
``Vehicle``: it uses the connection's ``send``, ``subscribe`` and ``mav``, ``command_long``
and ``wait_message``.
"""

from __future__ import annotations

import time
from typing import Callable, Sequence

from autopilot.mavlink.codec import dialect as d

from ..missions import MissionItem, PlanError, item_from_wire, items_to_wire
from .results import CommandAck, MissionError, VehicleTimeout

MISSION_RETRY_S = 1.0  # silence after which a mission request is sent again
MISSION_RETRIES = 5


class MissionProtocol:
    """``upload_mission``, ``download_mission``, ``clear_mission``, ``start_mission``,
    ``follow_mission``."""

    def upload_mission(self, items: Sequence[MissionItem],
                       mission_type: int = d.MAV_MISSION_TYPE_MISSION,
                       progress: Callable[[int, int], None] | None = None,
                       timeout_s: float = 30.0) -> None:
        """Upload ``items`` (seq 0 = first item) with the MISSION_*_INT handshake. The vehicle
        keeps its previous plan unless the upload completes; ``MissionError`` carries its
        MAV_MISSION_RESULT when it refuses, or before anything is sent when the plan breaks the
        autopilot's plan rules (``mission_plan``; the same result and reason)."""
        try:
            wire = items_to_wire(list(items), mission_type)  # all checked before anything is sent
        except PlanError as e:
            raise MissionError(f"upload of {len(items)} items refused before sending: {e}",
                               e.problem.result) from None
        n = len(wire)
        with self.subscribe(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"]) as sub:
            count_msg = self.mav.mission_count_encode(self.sysid, self.compid, n, mission_type)
            self.send(count_msg)
            deadline = time.monotonic() + timeout_s
            sent, retries, last_rx = set(), 0, time.monotonic()
            while time.monotonic() < deadline:
                msg = sub.get(0.2)
                if msg is None:
                    if time.monotonic() - last_rx > MISSION_RETRY_S:
                        retries += 1
                        if retries > MISSION_RETRIES:
                            break
                        last_rx = time.monotonic()
                        if not sent:
                            self.send(count_msg)  # the count (or its first request) was lost
                    continue
                if getattr(msg, "mission_type", mission_type) != mission_type:
                    continue
                last_rx, retries = time.monotonic(), 0
                if msg.get_type() == "MISSION_ACK":
                    if msg.type != d.MAV_MISSION_ACCEPTED:
                        raise MissionError(f"upload of {n} items refused by system "
                                           f"{self.sysid}", msg.type)
                    return
                if not 0 <= msg.seq < n:
                    continue
                self.send(self.mav.mission_item_int_encode(self.sysid, self.compid,
                                                           **wire[msg.seq]))
                if msg.seq not in sent:
                    sent.add(msg.seq)
                    if progress is not None:
                        progress(len(sent), n)
        raise VehicleTimeout(f"mission upload to system {self.sysid}: no MISSION_ACK "
                             f"({len(sent)} of {n} items requested)")

    def download_mission(self, mission_type: int = d.MAV_MISSION_TYPE_MISSION,
                         progress: Callable[[int, int], None] | None = None,
                         timeout_s: float = 30.0) -> list[MissionItem]:
        """The vehicle's plan of ``mission_type`` (MISSION_REQUEST_LIST, then each item)."""
        deadline = time.monotonic() + timeout_s
        with self.subscribe(["MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ACK"]) as sub:
            request = self.mav.mission_request_list_encode(self.sysid, self.compid,
                                                           mission_type)
            count = self._mission_exchange(sub, request, lambda m: m.get_type() == "MISSION_COUNT"
                                           and m.mission_type == mission_type, deadline,
                                           "MISSION_COUNT").count
            items: list[MissionItem] = []
            for seq in range(count):
                req = self.mav.mission_request_int_encode(self.sysid, self.compid, seq,
                                                          mission_type)
                msg = self._mission_exchange(
                    sub, req, lambda m, s=seq: m.get_type() == "MISSION_ITEM_INT"
                    and m.seq == s and m.mission_type == mission_type, deadline,
                    f"MISSION_ITEM_INT {seq}")
                items.append(item_from_wire(msg))
                if progress is not None:
                    progress(seq + 1, count)
            self.send(self.mav.mission_ack_encode(self.sysid, self.compid,
                                                  d.MAV_MISSION_ACCEPTED, mission_type))
        return items

    def _mission_exchange(self, sub, request, wanted, deadline, what, action="download"):
        """Send ``request`` (again after ``MISSION_RETRY_S`` of silence) until a message for
        which ``wanted`` holds comes; a refusing MISSION_ACK raises ``MissionError``."""
        for _ in range(MISSION_RETRIES + 1):
            self.send(request)
            for msg in sub.until(min(time.monotonic() + MISSION_RETRY_S, deadline)):
                if msg.get_type() == "MISSION_ACK" and msg.type != d.MAV_MISSION_ACCEPTED:
                    raise MissionError(f"mission {action} refused by system {self.sysid}",
                                       msg.type)
                if wanted(msg):
                    return msg
        raise VehicleTimeout(f"mission {action} with system {self.sysid}: no {what}")

    def clear_mission(self, mission_type: int = d.MAV_MISSION_TYPE_MISSION,
                      timeout_s: float = 10.0) -> None:
        """MISSION_CLEAR_ALL of ``mission_type``, until its MISSION_ACK."""
        with self.subscribe("MISSION_ACK") as sub:
            self._mission_exchange(
                sub, self.mav.mission_clear_all_encode(self.sysid, self.compid, mission_type),
                lambda m: m.mission_type == mission_type, time.monotonic() + timeout_s,
                "MISSION_ACK", action="clear")

    def start_mission(self, first: int = 0, last: int = -1) -> CommandAck:
        """MAV_CMD_MISSION_START (switches to MISSION; the vehicle must be armed)."""
        return self.command_long(d.MAV_CMD_MISSION_START, first, last)

    def follow_mission(self, count: int, on_reached: Callable[[int], None] | None = None,
                       sim_timeout_s: float = 600.0) -> list[int]:
        """Wait until item ``count - 1`` is reached (MISSION_ITEM_REACHED); return the seqs
        reached, in order. ``on_reached(seq)`` is called for each."""
        reached: list[int] = []
        with self.subscribe("MISSION_ITEM_REACHED") as sub:
            while not reached or reached[-1] < count - 1:
                msg = self.wait_message("MISSION_ITEM_REACHED", sub=sub,
                                        what=f"mission item {len(reached)} of {count} reached",
                                        sim_timeout_s=sim_timeout_s, timeout_s=None)
                if msg.seq not in reached:
                    reached.append(msg.seq)
                    if on_reached is not None:
                        on_reached(msg.seq)
        return reached

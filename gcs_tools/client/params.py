"""MAVLink's parameter protocol for one vehicle: the whole list (PARAM_REQUEST_LIST, missing
indices re-read by index), one value by name (PARAM_REQUEST_READ) and PARAM_SET, with
re-requests on wall time and a refusal raised as ``ParamError`` with its MAV_PARAM_ERROR and
STATUSTEXT reason. A mixin of ``Vehicle``: it uses the connection's ``send``, ``subscribe`` and
``mav``.
"""

from __future__ import annotations

import math
import time
from typing import Callable

import numpy as np

from autopilot.mavlink.codec import dialect as d

from ..messages import enum_name, join_statustext, text
from .results import ParamError, VehicleTimeout

PARAM_RETRIES = 5  # requests of one value by name or one PARAM_SET, within its timeout


def _param_name(msg) -> str:
    return text(msg.param_id)


class Parameters:
    """``params``, ``get_param``, ``set_param``."""

    def params(self, progress: Callable[[int, int], None] | None = None,
               timeout_s: float = 60.0) -> dict[str, float]:
        """Every parameter (PARAM_REQUEST_LIST; missing indices re-read by index)."""
        values: dict[int, tuple[str, float]] = {}
        count = None
        deadline = time.monotonic() + timeout_s
        with self.subscribe("PARAM_VALUE") as sub:
            self.send(self.mav.param_request_list_encode(self.sysid, self.compid))
            last_rx = time.monotonic()
            while count is None or len(values) < count:
                if time.monotonic() > deadline:
                    got = f"{len(values)} of {count}" if count else "none"
                    raise VehicleTimeout(f"parameter list from system {self.sysid}: {got} "
                                         f"received within {timeout_s:g} s")
                msg = sub.get(0.3)
                if msg is None:
                    if time.monotonic() - last_rx < 1.0:
                        continue
                    last_rx = time.monotonic()
                    if count is None:
                        self.send(self.mav.param_request_list_encode(self.sysid, self.compid))
                    else:
                        for i in [i for i in range(count) if i not in values][:20]:
                            self.send(self.mav.param_request_read_encode(
                                self.sysid, self.compid, b"", i))
                    continue
                last_rx = time.monotonic()
                count = msg.param_count
                if 0 <= msg.param_index < count and msg.param_index not in values:
                    values[msg.param_index] = (_param_name(msg), float(msg.param_value))
                    if progress is not None:
                        progress(len(values), count)
        return dict(sorted(values.values()))

    def get_param(self, name: str, timeout_s: float = 3.0) -> float:
        """PARAM_REQUEST_READ by name; ``ParamError`` if the vehicle has no such parameter."""
        request = self.mav.param_request_read_encode(self.sysid, self.compid, name.encode(), -1)
        return self._param_exchange(name, request, ["PARAM_VALUE", "PARAM_ERROR"], timeout_s,
                                    lambda msg, sub, reasons: float(msg.param_value))

    def set_param(self, name: str, value: float, timeout_s: float = 3.0,
                  notes: list[str] | None = None) -> float:
        """PARAM_SET; returns the value the vehicle echoes. ``ParamError`` if refused (the
        reason from its STATUSTEXT). ``notes`` gets the vehicle's STATUSTEXTs about an
        accepted value that name the parameter (such as "<NAME>: reboot required to apply",
        sent before the PARAM_VALUE)."""
        if not math.isfinite(value):
            raise ParamError(name, f"value {value} is not finite")

        def echoed(msg, sub, reasons: list) -> float:
            if not math.isclose(msg.param_value, np.float32(value), rel_tol=1e-6,
                                abs_tol=1e-9):
                reasons += [m for m in sub.drain() if m.get_type() == "STATUSTEXT"]
                why = join_statustext(reasons)
                raise ParamError(name, f"{value:g} refused, value stays "
                                       f"{msg.param_value:g}" + (f": {why}" if why else ""))
            if notes is not None:
                notes.extend(t for t in (text(m.text) for m in reasons) if name in t)
            return float(msg.param_value)
        request = self.mav.param_set_encode(self.sysid, self.compid, name.encode(),
                                            float(value), d.MAV_PARAM_TYPE_REAL32)
        return self._param_exchange(name, request, ["PARAM_VALUE", "PARAM_ERROR", "STATUSTEXT"],
                                    timeout_s, echoed)

    def _param_exchange(self, name: str, request, types: list[str], timeout_s: float,
                        answer: Callable):
        """Send ``request`` up to ``PARAM_RETRIES`` times (each on a fresh subscription of
        ``types``, a share of ``timeout_s`` each) until a PARAM_VALUE for ``name`` comes;
        return ``answer(msg, sub, reasons)`` of it (``reasons``: the STATUSTEXTs seen)."""
        for _ in range(PARAM_RETRIES):
            with self.subscribe(types) as sub:
                self.send(request)
                reasons: list = []
                msg = self._param_reply(sub, name, timeout_s / PARAM_RETRIES, reasons)
                if msg is not None:
                    return answer(msg, sub, reasons)
        raise VehicleTimeout(f"no PARAM_VALUE for {name} from system {self.sysid} within "
                             f"{timeout_s:g} s")

    def _param_reply(self, sub, name: str, timeout_s: float, reasons: list):
        """The PARAM_VALUE for ``name`` (None on timeout); a PARAM_ERROR raises ``ParamError``
        unless a PARAM_VALUE with the unchanged value follows (the set path reports it).
        STATUSTEXTs seen on the way go to ``reasons``."""
        deadline = time.monotonic() + timeout_s
        error = None
        for msg in sub.until(lambda: deadline):  # (a PARAM_ERROR brings it closer)
            if msg.get_type() == "STATUSTEXT":
                reasons.append(msg)
                continue
            if _param_name(msg) != name:
                continue
            if msg.get_type() == "PARAM_VALUE":
                return msg
            error = msg.error
            if error == d.MAV_PARAM_ERROR_DOES_NOT_EXIST:
                raise ParamError(name, "the vehicle has no such parameter", error)
            deadline = min(deadline, time.monotonic() + 0.3)  # the unchanged value follows
        if error is not None:
            why = f": {join_statustext(reasons)}" if reasons else ""
            raise ParamError(name, f"refused ({enum_name('MAV_PARAM_ERROR', error)}){why}",
                             error)
        return None

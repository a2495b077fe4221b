"""The plant's state log (``python -m sitl_plant --state-log PATH``, ``heli-sitl --state-log``):
the true state after every control period, as the plant computed it, for comparing runs bit
for bit (lockstep against real time, one speed factor against another) and for analysis.

Format (version 1): one line of JSON ending in a newline (``format``, ``version``, ``model``,
``scenario``, ``period_us``, ``columns``), then one record per state of ``len(columns)``
little-endian float64 values: ``t_us`` (simulated time, exact below 2**53 us), the model's
state in its own order and units (``state_names``), then the applied actuator inputs after
the plant's limits (``u_<input name>``). Row 0 is the initial state; the row of ``t_us`` = k
periods is the state the plant sent as time_usec k periods.

Written through a buffer flushed at least every ``flush_every_us`` of simulated time and on
close; a killed process leaves at most a partial last record, which ``read_state_log`` drops.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

import numpy as np

FORMAT = "heli-sitl state log"
VERSION = 1


class StateLog:
    """Append-only writer of the state log (see the module docstring)."""

    def __init__(self, path: str | Path, model: str, scenario: str, period_us: int,
                 state_names: Sequence[str], input_names: Sequence[str],
                 flush_every_us: int = 500_000):
        self.columns = ("t_us", *state_names, *(f"u_{n}" for n in input_names))
        header = {"format": FORMAT, "version": VERSION, "model": model, "scenario": scenario,
                  "period_us": int(period_us), "columns": list(self.columns)}
        self._file = open(path, "wb")  # noqa: SIM115 - closed by close()
        self._file.write(json.dumps(header).encode() + b"\n")
        self._row = np.empty(len(self.columns), dtype="<f8")
        self._n_state = len(state_names)
        self.flush_every_us = int(flush_every_us)
        self._flushed_us = -self.flush_every_us
        self.records = 0

    def write(self, t_us: int, x: np.ndarray, u_applied: np.ndarray) -> None:
        row = self._row
        row[0] = t_us
        row[1:1 + self._n_state] = x
        row[1 + self._n_state:] = u_applied
        self._file.write(row.tobytes())
        self.records += 1
        if t_us - self._flushed_us >= self.flush_every_us:
            self._file.flush()
            self._flushed_us = t_us

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()


def read_state_log(path: str | Path) -> tuple[dict, np.ndarray]:
    """The header and the records ``(n, len(columns))`` of a state log; a partial last record
    (a killed writer) is dropped. Raises ValueError for a file that is not a state log."""
    data = Path(path).read_bytes()
    end = data.find(b"\n")
    try:
        header = json.loads(data[:end]) if end > 0 else None
    except ValueError:
        header = None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise ValueError(f"{path}: not a {FORMAT} (its first line is not the JSON header)")
    if header.get("version") != VERSION:
        raise ValueError(f"{path}: {FORMAT} version {header.get('version')}, this reader "
                         f"reads version {VERSION}")
    width = len(header["columns"])
    body = data[end + 1:]
    n = len(body) // (8 * width)
    return header, np.frombuffer(body[:n * 8 * width], dtype="<f8").reshape(n, width)

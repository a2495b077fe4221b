"""The telemetry log (``.tlog``): every MAVLink message the autopilot sends and receives on its
ground links, in the format MAVProxy writes and pymavlink reads
(``mavutil.mavlink_connection("x.tlog")``): records of an 8-byte big-endian timestamp
(microseconds since the Unix epoch, wall clock) followed by the raw frame.

Nothing already logged is lost by a crash: each record is one ``write()`` on an unbuffered
file descriptor, so when the call returns the record is in the kernel, and a SIGKILL of the
process cannot take it back (only a power failure can; ``fsync`` per message would be too slow
for the loop). A record is never split across two writes, so a reader sees whole records; a
torn last record (disk full) is skipped by pymavlink, which stops at the incomplete frame.

Not logged: the HIL link to the plant (about 1,500 messages per simulated second at 250 Hz,
the plant's own truth; the plant's recordings keep it), undecodable frames (counted instead)
and frames refused by signing.
"""

from __future__ import annotations

import os
import struct
import time
from pathlib import Path

_STAMP = struct.Struct(">Q")


class Tlog:
    """An append-only .tlog file; ``record(frame)`` writes one message (see the docstring)."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        self.records = 0
        self.errors = 0

    def record(self, frame: bytes, t_unix_us: int | None = None) -> None:
        """Append one frame; a failing disk is counted, never raised into the loop."""
        if self._fd < 0:
            return
        t = int(time.time() * 1e6) if t_unix_us is None else int(t_unix_us)
        try:
            os.write(self._fd, _STAMP.pack(t) + bytes(frame))
            self.records += 1
        except OSError:
            self.errors += 1

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

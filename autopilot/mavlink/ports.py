"""Instance arithmetic (PX4 SITL numbering, which users and tools already know).

Instance N (``-I N``): system id N+1; the plant serves the HIL link on UDP 4560+N; the
autopilot's GCS link sends from local port 18570+N to 14550 (one port for every vehicle, told
apart by system id) and its API link (MAVSDK, scripts) from 14580+N to 14540+N. Each link
answers whoever sent to it, so clients that listen and clients that send first both work.
"""

from __future__ import annotations

from dataclasses import dataclass

MAX_INSTANCE = 99


@dataclass(frozen=True)
class Ports:
    instance: int
    host: str = "127.0.0.1"

    def __post_init__(self):
        if not (isinstance(self.instance, int) and 0 <= self.instance <= MAX_INSTANCE):
            raise ValueError(f"instance must be an integer 0..{MAX_INSTANCE}, got {self.instance!r}")

    @property
    def sysid(self) -> int:
        return self.instance + 1

    @property
    def hil(self) -> int:
        return 4560 + self.instance

    @property
    def gcs_local(self) -> int:
        return 18570 + self.instance

    @property
    def gcs_remote(self) -> int:
        return 14550

    @property
    def api_local(self) -> int:
        return 14580 + self.instance

    @property
    def api_remote(self) -> int:
        return 14540 + self.instance

    def table(self) -> str:
        """The port table printed at start-up."""
        return "\n".join([
            f"instance {self.instance}: system id {self.sysid}",
            f"  HIL link (plant)      udp {self.host}:{self.hil}",
            f"  GCS link (QGC, MAVProxy) from :{self.gcs_local} to :{self.gcs_remote}"
            f"  (connect: udpin:0.0.0.0:{self.gcs_remote} or udpout:{self.host}:{self.gcs_local})",
            f"  API link (MAVSDK, scripts) from :{self.api_local} to :{self.api_remote}"
            f"  (connect: udpin:0.0.0.0:{self.api_remote} or udpout:{self.host}:{self.api_local})",
        ])

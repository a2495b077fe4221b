"""Instance arithmetic (PX4 SITL numbering, which users and tools already know).

Instance N (``-I N``): system id N+1; the plant serves the HIL link on UDP 4560+N; the
autopilot's GCS link sends from local port 18570+N to 14550 (one port for every vehicle, told
apart by system id) and its API link (MAVSDK, scripts) from 14580+N to 14540+N. Each link
answers whoever sent to it, so clients that listen and clients that send first both work.
``instances(first, count)`` is the range ``heli-sitl -I first --count N`` runs, and
``table_of`` their one port table.
"""

from __future__ import annotations

import socket
from dataclasses import dataclass
from typing import Sequence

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

    def free(self) -> bool:
        """Whether every UDP port of this instance can be bound right now (the HIL, GCS and
        API ports, and the API link's default remote, where a script listens)."""
        socks = []
        try:
            for port in (self.hil, self.gcs_local, self.api_local, self.api_remote):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("0.0.0.0" if port == self.api_remote else self.host, port))
            return True
        except OSError:
            return False
        finally:
            for s in socks:
                s.close()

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


def instances(first: int, count: int) -> list[Ports]:
    """The ports of ``count`` instances from ``first`` on (``heli-sitl -I first --count N``);
    ValueError, naming the limit, when they do not all fit below ``MAX_INSTANCE``."""
    if not (isinstance(count, int) and count >= 1):
        raise ValueError(f"the count of instances must be an integer >= 1, got {count!r}")
    if not (isinstance(first, int) and 0 <= first <= MAX_INSTANCE):
        raise ValueError(f"instance must be an integer 0..{MAX_INSTANCE}, got {first!r}")
    if first + count - 1 > MAX_INSTANCE:
        raise ValueError(f"instances {first}..{first + count - 1} do not fit: the last instance "
                         f"is {MAX_INSTANCE} (-I {first} allows --count up to "
                         f"{MAX_INSTANCE - first + 1})")
    return [Ports(n) for n in range(first, first + count)]


def table_of(ports: Sequence[Ports]) -> str:
    """One port table for several instances (printed by ``heli-sitl --count N``)."""
    host = ports[0].host
    gcs = ports[0].gcs_remote
    rows = [f"{len(ports)} instances; a ground station on udpin:0.0.0.0:{gcs} sees every one "
            f"(one system id each)",
            f"  {'instance':<9}{'system id':<11}{'HIL link (plant)':<23}{'GCS link':<19}"
            f"API link (MAVSDK, scripts)"]
    for p in ports:
        rows.append(f"  {p.instance:<9}{p.sysid:<11}{f'udp {host}:{p.hil}':<23}"
                    f"{f':{p.gcs_local} -> :{p.gcs_remote}':<19}:{p.api_local} -> "
                    f":{p.api_remote}  (connect: udpin:0.0.0.0:{p.api_remote})")
    return "\n".join(rows)

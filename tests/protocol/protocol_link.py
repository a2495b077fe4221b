"""The GCS end of a fake link for the sans-I/O protocol machines (a helper the tests of this
folder import, rather than a conftest another folder's could shadow).

What the GCS sends is encoded with the real generated codec exactly as a client would (its own
sysid/compid), decoded by the vehicle's codec and fed to the machine; what the machine sends is
packed by the vehicle's codec (sysid 1, compid 1) and decoded by the GCS's. A ``drop`` predicate
loses vehicle -> GCS messages to simulate a lossy link."""

from __future__ import annotations

import pytest

from autopilot.mavlink.codec import make_codec, parse

GCS_SYSID, GCS_COMPID = 245, 190
VEHICLE_SYSID, VEHICLE_COMPID = 1, 1


class GcsLink:
    def __init__(self, gcs_sysid: int = GCS_SYSID, gcs_compid: int = GCS_COMPID):
        self.gcs = make_codec(gcs_sysid, gcs_compid)
        self.vehicle = make_codec(VEHICLE_SYSID, VEHICLE_COMPID)
        self.inbox: list = []  # decoded messages that reached the GCS
        self.dropped: list = []
        self.drop = lambda msg: False

    def send(self, msg) -> None:
        """The machine's injected ``send``: vehicle -> GCS over the real codec."""
        got, bad = parse(self.gcs, msg.pack(self.vehicle))
        assert bad == 0 and len(got) == 1, f"vehicle sent an undecodable {msg.get_type()}"
        (m,) = got
        assert m.get_srcSystem() == VEHICLE_SYSID and m.get_srcComponent() == VEHICLE_COMPID
        (self.dropped if self.drop(m) else self.inbox).append(m)

    def encode(self, name: str, *args, **kwargs):
        """A GCS message as the vehicle decodes it: ``encode("param_set", 1, 1, b"X", ...)``."""
        msg = getattr(self.gcs, f"{name}_encode")(*args, **kwargs)
        got, bad = parse(self.vehicle, msg.pack(self.gcs))
        assert bad == 0 and len(got) == 1
        return got[0]

    def take(self, *types: str) -> list:
        """Remove and return the received messages (of ``types``, if given)."""
        keep, out = [], []
        for m in self.inbox:
            (out if not types or m.get_type() in types else keep).append(m)
        self.inbox = keep
        return out


@pytest.fixture
def link():
    return GcsLink()


@pytest.fixture
def make_link():
    return GcsLink

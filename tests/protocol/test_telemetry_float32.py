"""A diverging controller's diagnostics (finite, but beyond float32's range) still pack: the
value goes out as +-inf instead of raising OverflowError in the node's loop (seen end to end:
safe_sodo's disturbance estimate reached 1e87 after a crash and the autopilot process died)."""

import math

import numpy as np

from autopilot.control.base import VehicleState
from autopilot.mavlink.modes import Mode
from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.codec import make_codec, parse
from autopilot.protocol import telemetry as tm
from autopilot.snapshot import GeoOrigin, Snapshot


def test_diagnostics_beyond_float32_range_pack_as_infinities():
    # GIVEN disturbance estimates far beyond float32's range (and a NaN)
    vs = VehicleState(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(2))
    snap = Snapshot(t_us=1_000_000, state=vs, armed=True, mode=Mode.HOLD,
                    landed_state=d.MAV_LANDED_STATE_IN_AIR,
                    origin=GeoOrigin(47.397742, 8.545594, 488.0), home_ned_m=np.zeros(3),
                    diag={"dhat1_ned_mps2": np.array([4.9e33, 1.6e47, -7.1e86]),
                          "dhat1_dot_ned_mps3": np.array([1e300, math.nan, 1.0])})
    codec = make_codec(1, 1)
    # WHEN the HELI_DIST_ESTIMATE is built and packed
    (msg,) = tm.build(d.MAVLINK_MSG_ID_HELI_DIST_ESTIMATE, snap, tm.TelemetryContext(
        identity="generic", sysid=1, epoch_at_boot_us=0, modes=(Mode.HOLD,)))
    (got,), bad = parse(make_codec(2, 1), msg.pack(codec))
    # THEN a GCS reads float32 values, the out-of-range ones as infinities of the right sign
    assert bad == 0
    assert got.estimate[0] == np.float32(4.9e33)
    assert got.estimate[1] == math.inf and got.estimate[2] == -math.inf
    assert got.estimate_rate[0] == math.inf and math.isnan(got.estimate_rate[1])

"""The Rerun bridge (``gcs_tools.rerun_bridge``): how many telemetry messages per second it
logs, and the CPU it takes at the autopilot's default telemetry rates.

A synthetic flight of one vehicle at the default stream rates (``DEFAULT_RATES_HZ``: attitude,
position, setpoint, the dialect's rotor/safety/disturbance messages...), every message packed
and parsed by the project codec as a ground station receives it, is fed to a bridge writing an
``.rrd`` file. Throughput: the messages fed as fast as the bridge takes them (it flushes every
0.5 s of wall time), per wall second and per CPU second of the process (all its threads,
Rerun's sink included). CPU at default rates: the same flight fed as a vehicle at speed 1 sends
it, half a second at a time with a flush after each (what the 0.5 s flush interval does in real
time), CPU seconds per simulated second as a fraction of one core.

    python -m benchmarks.bridge_speed [--sim-s 60] [--repeats 3] [--json out.json]
"""

from __future__ import annotations

import argparse
import math
import statistics
import tempfile
import time
from pathlib import Path

from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.codec import make_codec, parse
from autopilot.protocol.streams import DEFAULT_RATES_HZ

from .report import print_table, write_json


def synthetic_flight(sim_s: float, sysid: int = 1) -> list:
    """Decoded messages of ``sim_s`` seconds of a circling flight at the default rates."""
    tx, rx = make_codec(sysid, 1), make_codec(255, 190)
    builders = {
        d.MAVLINK_MSG_ID_HEARTBEAT: lambda t, ms: tx.heartbeat_encode(
            d.MAV_TYPE_HELICOPTER, d.MAV_AUTOPILOT_GENERIC, 129, 4 << 16 | 3 << 24, 4),
        d.MAVLINK_MSG_ID_SYS_STATUS: lambda t, ms: tx.sys_status_encode(
            0, 0, 0, 100, 24000, -1, 100, 0, 0, 0, 0, 0, 0),
        d.MAVLINK_MSG_ID_ATTITUDE: lambda t, ms: tx.attitude_encode(
            ms, 0.05 * math.sin(t), 0.03 * math.cos(t), t % 6.28 - 3.14, 0.0, 0.0, 0.1),
        d.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: lambda t, ms: tx.attitude_quaternion_encode(
            ms, math.cos(t / 2), 0.0, 0.0, math.sin(t / 2), 0.0, 0.0, 0.1),
        d.MAVLINK_MSG_ID_LOCAL_POSITION_NED: lambda t, ms: tx.local_position_ned_encode(
            ms, 20 * math.cos(0.1 * t), 20 * math.sin(0.1 * t), -10.0, -2 * math.sin(0.1 * t),
            2 * math.cos(0.1 * t), 0.0),
        d.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: lambda t, ms: tx.global_position_int_encode(
            ms, 473977420, 85455940, 498000, 10000, 0, 0, 0, 0),
        d.MAVLINK_MSG_ID_VFR_HUD: lambda t, ms: tx.vfr_hud_encode(2.0, 2.0, 90, 50, 10.0, 0.0),
        d.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: lambda t, ms:
            tx.position_target_local_ned_encode(ms, d.MAV_FRAME_LOCAL_NED, 0, 20.0, 0.0, -10.0,
                                                0, 0, 0, 0, 0, 0, 0.0, 0.0),
        d.MAVLINK_MSG_ID_HELI_ROTOR_STATE: lambda t, ms: tx.heli_rotor_state_encode(
            ms * 1000, 0.01, -0.02, [5900.0, 250.0, 0.01, -0.01]),
        d.MAVLINK_MSG_ID_HELI_SAFETY_STATE: lambda t, ms: tx.heli_safety_state_encode(
            ms * 1000, [20.0, 0.0, -10.0] + [0.0] * 5, [-1e4, -5.0, -16.0] + [-0.3] * 5,
            [1e4, 5.0, -4.0] + [0.3] * 5, [1e4, 5.0, 6.0] + [0.3] * 5, [3] * 8),
        d.MAVLINK_MSG_ID_HELI_DIST_ESTIMATE: lambda t, ms: tx.heli_dist_estimate_encode(
            ms * 1000, 1, [0.1, 0.2, 0.3], [0.0, 0.0, 0.0]),
    }
    events = []
    for mid, build in builders.items():
        period_ms = int(round(1000.0 / DEFAULT_RATES_HZ[mid]))
        events += [(ms, mid) for ms in range(0, int(sim_s * 1000), period_ms)]
    msgs = []
    for ms, mid in sorted(events):
        out, _ = parse(rx, builders[mid](ms * 1e-3, ms).pack(tx))
        msgs += out
    return msgs


def run_once(msgs: list, path: Path) -> tuple[float, float]:
    """(CPU, wall) seconds to log ``msgs`` into a new recording at ``path`` (flush
    included)."""
    from gcs_tools.rerun_bridge import RerunBridge, open_recording
    rec = open_recording(save=path, sysids=[1])
    bridge = RerunBridge(rec, sysids=[1])
    cpu0, wall0 = time.process_time(), time.perf_counter()
    for msg in msgs:
        bridge.handle(msg)
    bridge.close()
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    rec.disconnect()
    return cpu, wall


def run_paced(msgs: list, path: Path, sim_s: float) -> float:
    """CPU seconds per simulated second when a flush follows every 0.5 s of telemetry."""
    from gcs_tools.rerun_bridge import RerunBridge, open_recording
    rec = open_recording(save=path, sysids=[1])
    bridge = RerunBridge(rec, flush_interval_s=1e9, sysids=[1])  # flushes are ours here
    cpu0 = time.process_time()
    next_flush_ms = 500
    for msg in msgs:
        t_ms = getattr(msg, "time_boot_ms", None) or getattr(msg, "time_usec", 0) // 1000
        if t_ms >= next_flush_ms:
            bridge.flush()
            next_flush_ms += 500
        bridge.handle(msg)
    bridge.close()
    cpu = time.process_time() - cpu0
    rec.disconnect()
    return cpu / sim_s


def main(argv: list[str] | None = None) -> list[dict]:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.bridge_speed", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sim-s", type=float, default=60.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    msgs = synthetic_flight(args.sim_s)
    per_sim_s = len(msgs) / args.sim_s
    with tempfile.TemporaryDirectory() as tmp:
        runs = [run_once(msgs, Path(tmp) / f"run{i}.rrd") for i in range(args.repeats)]
        size_mb = (Path(tmp) / "run0.rrd").stat().st_size / 1e6
        paced = statistics.median(run_paced(msgs, Path(tmp) / f"paced{i}.rrd", args.sim_s)
                                  for i in range(args.repeats))
    cpu = statistics.median(r[0] for r in runs)
    wall = statistics.median(r[1] for r in runs)
    rows = [{"case": "one vehicle, default rates", "messages": len(msgs),
             "default_msgs_per_s": per_sim_s, "throughput_msgs_per_s": len(msgs) / wall,
             "throughput_msgs_per_cpu_s": len(msgs) / cpu,
             "cpu_at_default_pct": 100.0 * paced,
             "rrd_mb_per_min": size_mb * 60.0 / args.sim_s}]
    print_table([("case", "case", "s"), ("telemetry [msg/s]", "default_msgs_per_s", ".0f"),
                 ("bridge throughput [msg/s]", "throughput_msgs_per_s", ".0f"),
                 ("[msg/CPU-s]", "throughput_msgs_per_cpu_s", ".0f"),
                 ("CPU at default rates [% of a core]", "cpu_at_default_pct", ".1f"),
                 (".rrd [MB/min]", "rrd_mb_per_min", ".1f")], rows)
    write_json(args.json, rows)
    return rows


if __name__ == "__main__":
    main()

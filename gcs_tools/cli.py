"""``heli-gcs``: a ground station on the command line, for people and for scripts.

    heli-gcs [-I N | --url URL] [--sysid S] [--timeout S] COMMAND ...

    status                      one screen of vehicle state (--json for scripts)
    params list [GLOB] | get NAME | set NAME VALUE | save FILE | load FILE | diff FILE
    arm [--force] | disarm [--force]
    mode [NAME]                 show the mode (and the modes offered), or change it
    takeoff [ALT]               climb to ALT m above home (default MIS_TAKEOFF_ALT), wait
    goto N E D | goto --global LAT LON ALT      fly to a local NED or global point, wait
    mission upload FILE | download FILE | clear | show | start
    fence upload FILE | download FILE | clear
    land | rtl                  and wait until landed and disarmed
    watch [--duration S]        a live status line
    record [--save F.rrd] [--spawn] [--connect URL] [--web] [--duration S]   telemetry into
                                Rerun: a file, a viewer, or (--web) a browser tab
    fly-scenario NAME           a scenario's reference: from t = 0, recorded at the control
                                rate (SITL with --lockstep --wait-gcs), or joining
    dialect [--install | --uninstall]   the HELI_* messages for pymavlink and MAVProxy: status,
                                or generate heli_sitl into pymavlink (no vehicle needed)

Connection: by default instance N's API link (``-I N``, default 0), sending first to the
autopilot (``udpout:127.0.0.1:14580+N``), so several commands and other tools can run at once;
``--url udpin:0.0.0.0:14550`` listens on the GCS port instead (all vehicles; pick one with
``--sysid``). Waits count the vehicle's simulated time.

Exit codes: 0 done; 1 refused by the vehicle (the MAV_RESULT or error code is printed);
2 bad usage or a malformed file (line and field printed); 3 timeout (no vehicle, or it did not
get there); 4 the link could not be opened; 130 interrupted.

One file (about 630 lines): one small function per subcommand and the one parser; the work is in
the client, missions and bridge modules.
"""

from __future__ import annotations

import argparse
import collections
import fnmatch
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.frames import ned_from_geodetic
from autopilot.mavlink.modes import MODE_TABLE
from autopilot.mavlink.signing import load_key

from . import missions, param_files
from .client import CommandRefused, GcsError, MissionError, ParamError, Vehicle, VehicleTimeout
from .link import LinkError, instance_url
from .messages import enum_short, join_statustext, parse_mode
from .scenario_flight import LEAD_S, clock_started, fly, load_reference, run_experiment
from .scenario_record import RECORDED_MESSAGES, save_recording

EXIT_OK, EXIT_REFUSED, EXIT_USAGE, EXIT_TIMEOUT, EXIT_LINK, EXIT_INTERRUPTED = 0, 1, 2, 3, 4, 130
_LANDED = {0: "unknown", 1: "on ground", 2: "in air", 3: "taking off", 4: "landing"}


class Progress:
    """``label done/total`` with rate and time left: live on a terminal, a line per quarter
    otherwise (logs, CI)."""

    def __init__(self, label: str, unit: str = ""):
        self.label, self.unit = label, unit
        self.t0 = time.monotonic()
        self._quarters: set[int] = set()

    def __call__(self, done: float, total: float) -> None:
        frac = done / total if total else 1.0
        elapsed = time.monotonic() - self.t0
        rate = done / elapsed if elapsed > 0 else 0.0
        left = (total - done) / rate if rate > 0 else math.inf
        text = (f"{self.label} {done:.0f}/{total:.0f}{self.unit} {100 * frac:3.0f} %"
                + (f"  {left:.0f} s left" if math.isfinite(left) and frac < 1 else ""))
        if sys.stderr.isatty():
            sys.stderr.write(f"\r{text}\x1b[K" + ("\n" if frac >= 1 else ""))
        else:
            q = int(4 * frac)
            if q not in self._quarters:
                self._quarters.add(q)
                sys.stderr.write(text + "\n")
        sys.stderr.flush()


def _vehicle(args) -> Vehicle:
    url = args.url or instance_url(args.instance, "api", "udpout")
    key = load_key(args.signing_key_file) if args.signing_key_file else None
    # fly-scenario connects quietly: a SITL waiting for its ground station (--wait-gcs) keeps
    # its clock at 0 until the experiment is set up (scenario_flight.run_experiment)
    return Vehicle.connect(url, sysid=args.sysid, timeout_s=args.timeout, signing_key=key,
                           quiet=getattr(args, "quiet_connect", False))


def _say(*parts) -> None:
    print(*parts, flush=True)


# ---------------------------------------------------------------------- commands
def cmd_status(v: Vehicle, args) -> int:
    v.wait_message("SYS_STATUS", timeout_s=5.0)
    for kind in ("EXTENDED_SYS_STATE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"):
        if v.latest(kind) is None:
            v.wait_message(kind, timeout_s=5.0)
    pos = v.latest("LOCAL_POSITION_NED")
    glob = v.latest("GLOBAL_POSITION_INT")
    sys_status = v.latest("SYS_STATUS")
    battery = v.latest("BATTERY_STATUS")
    hb = v.latest("HEARTBEAT")
    status = {
        "sysid": v.sysid, "autopilot": v.identity, "mode": v.mode.value if v.mode else None,
        "custom_mode": hb.custom_mode, "armed": v.armed,
        "landed": _LANDED.get(v.landed_state, str(v.landed_state)),
        "sim_time_s": round(v.sim_time_s, 3),
        "pos_ned_m": [round(pos.x, 3), round(pos.y, 3), round(pos.z, 3)],
        "vel_ned_mps": [round(pos.vx, 3), round(pos.vy, 3), round(pos.vz, 3)],
        "lat_deg": glob.lat * 1e-7, "lon_deg": glob.lon * 1e-7,
        "alt_rel_m": glob.relative_alt * 1e-3,
        "sensors_healthy": (sys_status.onboard_control_sensors_health
                            & sys_status.onboard_control_sensors_enabled)
        == sys_status.onboard_control_sensors_enabled,
        "battery_pct": None if battery is None else battery.battery_remaining,
    }
    for name in ("CTL_HZ", "CTL_MEANUS", "CTL_MAXUS", "CTL_OVERRN"):
        status[name] = v.named_value(name)
    if args.json:
        _say(json.dumps(status))
        return EXIT_OK
    for key, value in status.items():
        _say(f"{key:16s} {value}")
    return EXIT_OK


def cmd_params(v: Vehicle, args) -> int:
    if args.action == "get":
        _say(f"{args.name} = {v.get_param(args.name):g}")
    elif args.action == "set":
        notes: list[str] = []
        _say(f"{args.name} = {v.set_param(args.name, float(args.value), notes=notes):g}")
        for note in notes:  # e.g. "CTL_CONTROLLER: reboot required to apply"
            _say(f"vehicle: {note}")
    elif args.action == "list":
        for name, value in v.params(Progress("parameters")).items():
            if args.pattern is None or fnmatch.fnmatch(name, args.pattern.upper()):
                _say(f"{name:16s} {value:g}")
    elif args.action == "save":
        values = v.params(Progress("parameters"))
        param_files.save_params(Path(args.file), values)
        _say(f"saved {len(values)} parameters to {args.file}")
    elif args.action in ("load", "diff"):
        wanted = param_files.load_params(Path(args.file))
        current = v.params(Progress("parameters"))
        changes = [c for c in param_files.diff_params(current, wanted) if c[2] is not None]
        for name, old, new in changes:
            _say(f"{name:16s} {old if old is None else f'{old:g}'} -> {new:g}")
        if args.action == "load":
            refused = _load_changes(v, changes)
            for exc in refused:
                print(f"heli-gcs: {exc}", file=sys.stderr)
            _say(f"set {len(changes) - len(refused)} of {len(changes)} changed parameters")
            if refused:
                return EXIT_REFUSED
    return EXIT_OK


def _load_changes(v: Vehicle, changes) -> list[ParamError]:
    """Set ``changes`` (name, old, new), again and again while a pass sets any: a cross-field
    rule checks each PARAM_SET against the values already there, so a file whose new values
    only agree together (a filter gain and the loop gain below it, both raised) goes in over
    two passes in whatever order. The refusals of the last pass."""
    pending, refused = list(changes), []
    while pending:
        refused, left = [], []
        for change in pending:
            try:
                v.set_param(change[0], change[2])
            except ParamError as exc:
                refused.append(exc)
                left.append(change)
        if len(left) == len(pending):
            break
        pending = left
    return refused


def cmd_arm(v: Vehicle, args) -> int:
    v.arm(force=args.force)
    v.wait_armed(sim_timeout_s=None, timeout_s=10.0)
    _say("armed")
    return EXIT_OK


def cmd_disarm(v: Vehicle, args) -> int:
    v.disarm(force=args.force)
    v.wait_disarmed(sim_timeout_s=None, timeout_s=10.0)
    _say("disarmed")
    return EXIT_OK


def cmd_mode(v: Vehicle, args) -> int:
    if args.name is None:
        _say(f"mode {v.mode.value if v.mode else 'unknown'} "
             f"(custom_mode {v.latest('HEARTBEAT').custom_mode}, {v.identity} layout)")
        for row in MODE_TABLE:
            _say(f"  {row.mode.value:9s} {row.description}")
        return EXIT_OK
    v.set_mode(parse_mode(args.name))
    _say(f"mode {v.mode.value}")
    return EXIT_OK


def cmd_takeoff(v: Vehicle, args) -> int:
    alt = args.alt if args.alt is not None else v.get_param("MIS_TAKEOFF_ALT")
    if not v.armed:
        v.arm()
    v.takeoff(alt)
    if not args.no_wait:
        v.wait_altitude(alt, tol_m=args.tol, sim_timeout_s=args.sim_timeout)
    _say(f"takeoff to {alt:g} m" + ("" if args.no_wait else ": reached"))
    return EXIT_OK


def cmd_goto(v: Vehicle, args) -> int:
    if args.global_:
        lat, lon, alt = args.coords
        v.goto_global(lat, lon, alt, args.yaw, args.speed)
        home = v.home()
        lat0, lon0, alt0 = home.origin()
        target = ned_from_geodetic(lat, lon, home.alt_amsl_m + alt, lat0, lon0, alt0)
    else:
        target = args.coords
        v.goto_local(*target, yaw_deg=args.yaw, speed_mps=args.speed)
    if not args.no_wait:
        v.wait_position(target, tol_m=args.tol, sim_timeout_s=args.sim_timeout)
    n, e, dd = v.position_ned_m()
    _say(f"at N {n:.2f} E {e:.2f} D {dd:.2f} m" if not args.no_wait else "going")
    return EXIT_OK


def _mission_type(kind: str) -> int:
    return d.MAV_MISSION_TYPE_FENCE if kind == "fence" else d.MAV_MISSION_TYPE_MISSION


def cmd_plan(v: Vehicle, args) -> int:
    """``mission ...`` and ``fence ...``."""
    mtype = _mission_type(args.command)
    label = args.command
    if args.action == "upload":
        plan = missions.load_plan(Path(args.file))  # a malformed file stops here: nothing sent
        items = plan.fence if mtype == d.MAV_MISSION_TYPE_FENCE else plan.mission
        v.upload_mission(items, mtype, Progress(f"{label} upload", " items"))
        _say(f"uploaded {len(items)} {label} items from {args.file}")
    elif args.action == "download":
        items = v.download_mission(mtype, Progress(f"{label} download", " items"))
        home = v.home()
        plan = missions.Plan(home=(home.lat_deg, home.lon_deg, home.alt_amsl_m),
                             mission=items if mtype == d.MAV_MISSION_TYPE_MISSION else [],
                             fence=items if mtype == d.MAV_MISSION_TYPE_FENCE else [])
        path = Path(args.file)
        if path.suffix == ".plan":
            missions.save_qgc_plan(path, plan)
        else:
            missions.save_waypoints(path, plan)
        _say(f"downloaded {len(items)} {label} items to {args.file}")
    elif args.action == "clear":
        v.clear_mission(mtype)
        _say(f"{label} cleared")
    elif args.action == "show":
        items = v.download_mission(mtype)
        for seq, it in enumerate(items):
            _say(f"{seq:3d} {enum_short('MAV_CMD', it.command):28s} frame {it.frame:2d} "
                 f"x {it.x_deg_or_m:.7f} y {it.y_deg_or_m:.7f} z {it.z:.2f}  "
                 f"p1-4 {it.param1:g} {it.param2:g} {it.param3:g} {it.param4:g}")
        _say(f"{len(items)} {label} items")
    elif args.action == "start":
        count = len(v.download_mission(mtype))
        if count == 0:
            print("heli-gcs: the vehicle has no mission to start", file=sys.stderr)
            return EXIT_REFUSED
        if not v.armed:
            v.arm()
        v.start_mission()
        if not args.no_wait:
            progress = Progress("mission", " items")
            reached = v.follow_mission(count, lambda seq: progress(seq + 1, count),
                                       sim_timeout_s=args.sim_timeout)
            _say(f"mission finished: items {reached} reached")
        else:
            _say("mission started")
    return EXIT_OK


def cmd_land(v: Vehicle, args) -> int:
    (v.land if args.command == "land" else v.return_to_launch)()
    if not args.no_wait:
        v.wait_disarmed(sim_timeout_s=args.sim_timeout)
        n, e, dd = v.position_ned_m()
        _say(f"landed and disarmed at N {n:.2f} E {e:.2f} D {dd:.2f} m")
    else:
        _say(f"{args.command} started")
    return EXIT_OK


def status_line(v: Vehicle) -> str:
    """The compact live status line of ``watch``."""
    pos = v.latest("LOCAL_POSITION_NED")
    hud = v.latest("VFR_HUD")
    bat = v.latest("BATTERY_STATUS")
    where = (f"N {pos.x:7.2f} E {pos.y:7.2f} D {pos.z:7.2f} m  v {math.hypot(pos.vx, pos.vy):5.2f}"
             f" m/s" if pos else "no position")
    return (f"t {v.sim_time_s:8.2f} s  {v.mode.value if v.mode else '?':8s} "
            f"{'ARMED' if v.armed else 'disarmed':8s} "
            f"{_LANDED.get(v.landed_state, '?'):10s} {where}"
            + (f"  hdg {hud.heading:3d}" if hud else "")
            + (f"  bat {bat.battery_remaining:3d} %" if bat else ""))


def cmd_watch(v: Vehicle, args) -> int:
    for kind in ("LOCAL_POSITION_NED", "EXTENDED_SYS_STATE"):  # a first line with everything
        if v.latest(kind) is None:
            v.wait_message(kind, timeout_s=5.0)
    end = time.monotonic() + args.duration if args.duration else math.inf
    tty = sys.stdout.isatty()
    with v.subscribe("STATUSTEXT") as texts:
        while time.monotonic() < end:
            for msg in texts.drain():
                sys.stdout.write(("\r\x1b[K" if tty else "") + f"[{v.sim_time_s:8.2f} s] "
                                 f"{join_statustext([msg])}\n")
            line = status_line(v)
            sys.stdout.write(f"\r{line}\x1b[K" if tty else line + "\n")
            sys.stdout.flush()
            if v.link.last_heard_s(v.sysid) is not None and \
                    time.monotonic() - v.link.last_heard_s(v.sysid) > 10.0:
                raise VehicleTimeout(f"watch: no telemetry from system {v.sysid} for 10 s")
            time.sleep(args.interval)
    if tty:
        sys.stdout.write("\n")
    return EXIT_OK


def cmd_record(v: Vehicle, args) -> int:
    """Every vehicle heard on the link into one recording (one subtree per system id)."""
    from .rerun_bridge import RerunBridge, WebViewer, open_recording  # rerun loads in ~0.5 s
    if not (args.save or args.spawn or args.connect or args.web):
        raise ValueError("record: give --save FILE.rrd, --spawn, --connect URL or --web")
    web = (WebViewer(web_port=args.web_port, grpc_port=args.grpc_port, host=args.web_host)
           if args.web else None)
    rec = open_recording(save=Path(args.save) if args.save else None, spawn=args.spawn,
                         connect=args.connect, web=web, sysids=[v.sysid])
    if web is not None:
        _say(f"Rerun web viewer: {web.url}")
        if web.origins() == []:
            _say(f"  (from another machine: ssh -L {web.web_port}:localhost:{web.web_port} "
                 f"-L {web.grpc_port}:localhost:{web.grpc_port} THIS_HOST, then open the "
                 f"URL; or --web-host THIS_HOST)")
    bridge = RerunBridge(rec, sysids=[v.sysid])
    counts: collections.Counter = collections.Counter()
    try:
        with v.link.subscribe() as sub:
            _show_mission(v, bridge)
            end_wall = time.monotonic() + args.duration if args.duration else math.inf
            start_sim = v.sim_time_s
            while time.monotonic() < end_wall and (
                    args.sim_duration is None or v.sim_time_s - start_sim < args.sim_duration):
                msg = sub.get(0.5)
                if msg is None:
                    bridge.maybe_flush()
                    heard = v.link.last_heard_s(v.sysid)
                    if heard is not None and time.monotonic() - heard > 10.0:
                        raise VehicleTimeout(f"record: no telemetry from system {v.sysid} "
                                             f"for 10 s")
                    continue
                bridge.handle(msg)
                counts[msg.get_type()] += 1
    finally:
        bridge.close()
        rec.disconnect()  # writes the file's footer
        _say(f"recorded {sum(counts.values())} messages"
             + (f" to {args.save}" if args.save else "") + ": "
             + ", ".join(f"{k} {n}" for k, n in sorted(counts.items())))
    return EXIT_OK


def _show_mission(v: Vehicle, bridge) -> None:
    """The mission's waypoints in the 3D view (local NED around the frame's origin)."""
    try:
        items = v.download_mission(timeout_s=5.0)
        home = v.home()
    except GcsError:
        return
    lat0, lon0, alt0 = home.origin()
    points = [ned_from_geodetic(it.x_deg_or_m, it.y_deg_or_m, home.alt_amsl_m + it.z, lat0, lon0,
                                alt0)
              for it in items if it.command == d.MAV_CMD_NAV_WAYPOINT]
    if points:
        bridge.set_mission(v.sysid, np.array(points))


def cmd_fly_scenario(v: Vehicle, args) -> int:
    ref = load_reference(args.name)
    progress = Progress(f"{ref.name}", " s")
    if not clock_started(v) and args.clock in ("auto", "scenario"):
        messages = args.messages.split(",") if args.messages else RECORDED_MESSAGES
        result = run_experiment(v, ref, duration_s=args.duration, lead_s=args.lead,
                                messages=messages, progress=progress)
        how = (f"from t = 0 (the scenario's clock, reference and bounds together), "
               f"{result.instants} control periods at {1e6 / result.period_us:g} Hz recorded"
               + (f", MISSING {result.missing}" if result.missing else "")
               + f"; {result.realtime_factor:.2f}x real time")
    else:
        if args.record:
            raise ValueError("--record needs the experiment: start the SITL with --lockstep "
                             "--wait-gcs, then fly-scenario (its clock is running already)")
        result = fly(v, ref, duration_s=args.duration, rate_hz=args.rate, clock=args.clock,
                     progress=progress)
        how = (f"joined at t = {result.t0_s:.2f} s ({result.clock} clock), "
               f"{result.instants} telemetry instants")
    _say(f"flew {ref.name} for {result.flown_s:.3f} s {how}")
    for line in result.report.lines():
        _say(line)
    if args.record:
        meta = {"scenario": ref.name, "clock": result.clock, "missing": result.missing,
                "wall_s": result.wall_s, "report": result.report.as_dict()}
        _say(f"wrote {save_recording(args.record, result.arrays, result.period_us, meta)}")
    if args.json:
        _say(json.dumps({"scenario": ref.name, "clock": result.clock,
                         "flown_s": result.flown_s, "period_us": result.period_us,
                         "instants": result.instants, "missing": result.missing,
                         "realtime_factor": result.realtime_factor,
                         **result.report.as_dict()}))
    return EXIT_OK


def cmd_dialect(_v, args) -> int:
    """The project dialect for other tools (``codec.install_for_pymavlink``): no vehicle."""
    from autopilot.mavlink import codec
    where = codec.pymavlink_dialect_dir()
    names = codec.message_names()
    if args.uninstall:
        removed = codec.uninstall_for_pymavlink()
        _say(f"removed {', '.join(map(str, removed))}" if removed
             else f"{codec.PYMAVLINK_NAME} was not installed in {where}")
        return EXIT_OK
    if args.install:
        try:
            module = codec.install_for_pymavlink()
        except OSError as exc:
            print(f"heli-gcs: cannot write the dialect into {where}: {exc} (install it as the "
                  f"owner of that pymavlink, or use pymavlink from a virtual environment)",
                  file=sys.stderr)
            return EXIT_REFUSED
        _say(f"installed {module} ({len(names)} messages: "
             f"{', '.join(f'{n} {i}' for i, n in sorted(names.items()))})")
    status = codec.pymavlink_dialect_status()
    _say(f"dialect {codec.PYMAVLINK_NAME}: {status} in {where}"
         + ("" if status == "current" else " (heli-gcs dialect --install)"))
    if status == "current":
        _say(f"  pymavlink: MAVLINK20=1, mavutil.mavlink_connection(URL, "
             f"dialect=\"{codec.PYMAVLINK_NAME}\")")
        _say(f"  MAVProxy:  mavproxy.py --master URL --dialect {codec.PYMAVLINK_NAME}")
    return EXIT_OK if status == "current" or not args.check else EXIT_REFUSED


# ---------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    """heli-gcs's subcommands and options: one parser, read top to bottom as ``--help`` shows it
    (over 80 lines because each subcommand's options are a few lines each)."""
    ap = argparse.ArgumentParser(prog="heli-gcs", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-I", "--instance", type=int, default=0,
                    help="SITL instance (its API link; default 0)")
    ap.add_argument("--url", help="link URL instead: udpin:HOST:PORT or udpout:HOST:PORT")
    ap.add_argument("--sysid", type=int, help="vehicle system id (default: the first heard)")
    ap.add_argument("--signing-key-file", help="sign with this MAVLink 2 key: 32 raw bytes "
                    "or a passphrase (SHA-256, as MAVProxy)")
    ap.add_argument("--timeout", type=float, default=15.0,
                    help="wall seconds to wait for the vehicle's heartbeat (default 15)")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def waits(p, sim_timeout: float):
        p.add_argument("--no-wait", action="store_true", help="return once accepted")
        p.add_argument("--sim-timeout", type=float, default=sim_timeout,
                       help=f"simulated seconds to wait (default {sim_timeout:g})")

    p = sub.add_parser("status", help="vehicle state")
    p.add_argument("--json", action="store_true", help="one JSON object")
    p.set_defaults(func=cmd_status)

    p = sub.add_parser("params", help="list/get/set parameters, save/load/diff a file")
    ps = p.add_subparsers(dest="action", required=True)
    ps.add_parser("list").add_argument("pattern", nargs="?", help="glob, e.g. 'CTL_*'")
    ps.add_parser("get").add_argument("name")
    q = ps.add_parser("set")
    q.add_argument("name")
    q.add_argument("value", type=float)
    for action in ("save", "load", "diff"):
        ps.add_parser(action).add_argument("file")
    p.set_defaults(func=cmd_params)

    for name, func in (("arm", cmd_arm), ("disarm", cmd_disarm)):
        p = sub.add_parser(name, help=f"{name} (pre-arm checks apply unless --force)")
        p.add_argument("--force", action="store_true")
        p.set_defaults(func=func)

    p = sub.add_parser("mode", help="show or set the flight mode")
    p.add_argument("name", nargs="?", help="HOLD, ALT_ATT, TAKEOFF, LAND, RTL, MISSION, "
                   "OFFBOARD (or LOITER, AUTO, GUIDED, ...)")
    p.set_defaults(func=cmd_mode)

    p = sub.add_parser("takeoff", help="arm if needed and climb")
    p.add_argument("alt", type=float, nargs="?", help="m above home (default MIS_TAKEOFF_ALT)")
    p.add_argument("--tol", type=float, default=0.5, help="arrival tolerance [m]")
    waits(p, 120.0)
    p.set_defaults(func=cmd_takeoff)

    p = sub.add_parser("goto", help="fly to N E D [m] (local) or --global LAT LON ALT_REL")
    p.add_argument("coords", type=float, nargs=3)
    p.add_argument("--global", dest="global_", action="store_true",
                   help="coords are latitude, longitude [deg], altitude above home [m]")
    p.add_argument("--yaw", type=float, help="heading [deg]")
    p.add_argument("--speed", type=float, help="ground speed [m/s]")
    p.add_argument("--tol", type=float, default=1.0, help="arrival tolerance [m]")
    waits(p, 120.0)
    p.set_defaults(func=cmd_goto)

    for kind in ("mission", "fence"):
        p = sub.add_parser(kind, help=f"upload/download/clear the {kind}"
                           + (", show it, start it" if kind == "mission" else ""))
        ps = p.add_subparsers(dest="action", required=True)
        for action in ("upload", "download"):
            ps.add_parser(action).add_argument(
                "file", help="QGC WPL 110 (.waypoints) or QGroundControl .plan")
        ps.add_parser("clear")
        if kind == "mission":
            ps.add_parser("show")
            waits(ps.add_parser("start"), 900.0)
        p.set_defaults(func=cmd_plan)

    for name, text in (("land", "land here, then disarm"), ("rtl", "return to launch, land")):
        p = sub.add_parser(name, help=text)
        waits(p, 600.0)
        p.set_defaults(func=cmd_land)

    p = sub.add_parser("watch", help="a live status line")
    p.add_argument("--duration", type=float, help="wall seconds (default: until Ctrl-C)")
    p.add_argument("--interval", type=float, default=0.25, help="refresh [s]")
    p.set_defaults(func=cmd_watch)

    p = sub.add_parser("record", help="stream telemetry into Rerun (viewer or .rrd)")
    p.add_argument("--save", help="write an .rrd file")
    p.add_argument("--spawn", action="store_true", help="spawn a Rerun viewer")
    p.add_argument("--connect", help="a running viewer's gRPC URL")
    p.add_argument("--web", action="store_true", help="serve the live recording to a browser: "
                   "Rerun's web viewer over HTTP (the URL is printed), for a remote or "
                   "headless machine")
    p.add_argument("--web-port", type=int, default=9090, help="HTTP port of the web viewer "
                   "(default 9090)")
    p.add_argument("--grpc-port", type=int, default=9876, help="port of the recording's gRPC "
                   "server (default 9876)")
    p.add_argument("--web-host", default="localhost", help="the name a browser reaches this "
                   "machine by, in the printed URL (default localhost: this machine, or an SSH "
                   "tunnel of both ports)")
    p.add_argument("--duration", type=float, help="wall seconds (default: until Ctrl-C)")
    p.add_argument("--sim-duration", type=float, help="simulated seconds")
    p.set_defaults(func=cmd_record)

    p = sub.add_parser("fly-scenario", help="fly a scenario's reference: from t = 0 on a SITL "
                       "started with --lockstep --wait-gcs (recorded at the control rate), "
                       "else joining as offboard setpoints")
    p.add_argument("name", help="scenario name (e.g. ma2023_cave) or TOML file")
    p.add_argument("--duration", type=float, help="simulated seconds (default: the scenario's)")
    p.add_argument("--record", metavar="FILE.npz", help="write the recording (every control "
                   "period, from MAVLink only) for python -m sitl_plant.figures --via-sitl")
    p.add_argument("--json", action="store_true", help="also print the report as one JSON "
                   "object")
    p.add_argument("--messages", metavar="NAME,...", help="experiment: the messages streamed "
                   "at the control rate and recorded (default: "
                   + ",".join(RECORDED_MESSAGES) + ")")
    p.add_argument("--lead", type=float, default=LEAD_S, help="experiment: seconds of "
                   f"reference streamed ahead of the vehicle (default {LEAD_S:g})")
    p.add_argument("--rate", type=float, default=50.0, help="joining: setpoint rate [Hz] "
                   "(wall)")
    p.add_argument("--clock", choices=("auto", "flight", "scenario"), default="auto",
                   help="joining a running vehicle: reference time from the first setpoint "
                        "(flight) or the vehicle's time since boot, the scenario's bounds' "
                        "clock (scenario); auto: scenario when the vehicle reports position "
                        "bounds")
    p.set_defaults(func=cmd_fly_scenario, quiet_connect=True)

    p = sub.add_parser("dialect", help="the HELI_* messages for pymavlink and MAVProxy: show "
                       "whether installed, or --install")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--install", action="store_true", help="generate the dialect (pymavlink's "
                   "generator) into pymavlink's dialect directory as heli_sitl")
    g.add_argument("--uninstall", action="store_true", help="remove it")
    g.add_argument("--check", action="store_true", help="exit 1 unless the installed dialect "
                   "is this version's")
    p.set_defaults(func=cmd_dialect, offline=True)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if getattr(args, "offline", False):  # a command that talks to no vehicle
            return args.func(None, args)
        with _vehicle(args) as vehicle:
            return args.func(vehicle, args)
    except (CommandRefused, ParamError, MissionError) as exc:
        print(f"heli-gcs: {exc}", file=sys.stderr)
        return EXIT_REFUSED
    except (missions.MissionFileError, param_files.ParamFileError, ValueError,
            FileNotFoundError) as exc:
        print(f"heli-gcs: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except (VehicleTimeout, TimeoutError) as exc:
        print(f"heli-gcs: timeout: {exc}", file=sys.stderr)
        return EXIT_TIMEOUT
    except LinkError as exc:
        print(f"heli-gcs: {exc}", file=sys.stderr)
        return EXIT_LINK
    except KeyboardInterrupt:
        print("heli-gcs: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())

"""``python -m autopilot``: the autopilot process of one SITL instance.

    python -m autopilot [-I N] [--model six_dof|flapping_attitude] [--controller NAME]
                        [--identity generic|px4|ardupilot] [--scenario-file PATH]
                        [--control-rate-hz HZ] [--home LAT LON ALT] [--params-file PATH]
                        [--speedup X] [--airborne-start] [--signing-key-file PATH] [--tlog PATH]

It talks to the plant on UDP 4560+N (the plant's clock drives the control loop) and to ground
stations on the GCS and API links (port table printed at start). ``--scenario-file`` reads the
scenario with the loader every process shares (``autopilot.mavlink.scenario_file``): its model
(the default of ``--model``, which must match it), its control rate (CTL_RATE_HZ, unless
``--control-rate-hz`` says otherwise), its ``[constraints]`` (time-varying bounds every
reference then carries, e.g. the 2023 paper's cave) and, for the altitude/attitude model, its
``[reference]`` attitude channels. ``--airborne-start`` (the launcher sets it for a scenario
that starts in flight, as both papers' do) arms at the first state, in flight whatever the
height, and holds there (or flies the mode a ground station set before that state).
Parameters persist in ``--params-file`` (default: ``$HELI_SITL_STATE`` or
``~/.local/state/heli-sitl``, one file per instance). SIGINT/SIGTERM stop it cleanly.
"""

from __future__ import annotations

import argparse
import gc
import json
import logging
import math
import os
import signal
import sys
from dataclasses import dataclass
from pathlib import Path

# only what the option parser and the boot beacon need: the controllers (numba), the guidance
# and the node load in ``_start``, while the beacon already answers (autopilot/boot.py)
from .boot import BootBeacon
from .mavlink.conventions import IDENTITIES
from .mavlink.modes import initial_mode, model_has_position
from .mavlink.ports import Ports
from .mavlink.scenario_file import ScenarioFile, read_scenario_file
from .mavlink.signing import load_key
from .params import CONTROLLERS, ParamStore, controller_index, controller_name
from .params import metadata as param_metadata
from .udp import LinkError

DEFAULT_HOME = (47.397742, 8.545594, 488.0)
DEFAULT_MODEL = "six_dof"


def _state_dir() -> Path:
    return Path(os.environ.get("HELI_SITL_STATE", Path.home() / ".local" / "state" / "heli-sitl"))


@dataclass(frozen=True)
class ScenarioSettings:
    """What the autopilot takes from a scenario file (see the module docstring)."""

    model: str
    control_rate_hz: float | None  # None: CTL_RATE_HZ as stored
    bounds: Trajectory | None
    attitude_reference: Trajectory | None


def scenario_model(sf: ScenarioFile | None, model: str | None) -> str:
    """The model of ``--scenario-file`` (read) and ``--model`` together; ValueError naming
    what is wrong."""
    if sf is None:
        return model or DEFAULT_MODEL
    if sf.model not in CONTROLLERS:
        raise ValueError(f"{sf.source}: scenario.model: the autopilot flies no {sf.model!r}; "
                         f"expected one of {sorted(CONTROLLERS)}")
    if model is not None and model != sf.model:
        raise ValueError(f"--model {model} does not match {sf.source}, whose model is "
                         f"{sf.model}")
    return sf.model


def scenario_settings(path: str | None, model: str | None,
                      control_rate_hz: float | None) -> ScenarioSettings:
    """The settings of ``--scenario-file``, ``--model`` and ``--control-rate-hz`` together;
    ValueError (a ScenarioError for the file) naming what is wrong."""
    if not path:
        return ScenarioSettings(scenario_model(None, model), control_rate_hz, None, None)
    from .guidance.reference import Trajectory

    sf = read_scenario_file(path)
    return ScenarioSettings(
        scenario_model(sf, model),
        sf.control_rate_hz if control_rate_hz is None else control_rate_hz,
        Trajectory({}, sf.bounds) if sf.bounds else None,
        Trajectory(sf.reference, {}) if sf.reference else None)


def warm_up(model_name: str, controller: str) -> float:
    """Run a throwaway controller, reference shaper and compiled trajectory once so that their
    compiled kernels are built before the HIL link starts (a first-call compile in flight
    would stall the lockstep); returns the seconds."""
    import time

    import numpy as np

    from .control.base import Reference, VehicleState
    from .control.registry import make_controller
    from .guidance.compiled_reference import CompiledTrajectory
    from .guidance.reference import Trajectory
    from .guidance.setpoint_filter import SetpointShaper, Target

    t0 = time.perf_counter()
    ctrl = make_controller(controller, model_name)
    z3 = np.zeros(3)
    state = VehicleState(pos_ned_m=np.array([0.0, 0.0, -10.0]), vel_ned_mps=z3, euler_rad=z3,
                         omega_frd_radps=z3, flap_rad=np.zeros(2))
    ref = Reference(np.array([0.0, 0.0, -10.0]), z3, z3, z3, z3, z3)
    ctrl.reset(0.0, state)
    ctrl.update(0.004, state, ref)
    SetpointShaper().step(0.004, Target(np.zeros(3)), vehicle_pos_ned_m=z3)
    CompiledTrajectory(Trajectory({}, {})).at(0.0)
    return time.perf_counter() - t0


def parser() -> argparse.ArgumentParser:
    """The autopilot process's options."""
    ap = argparse.ArgumentParser(prog="python -m autopilot", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-I", "--instance", type=int, default=0)
    ap.add_argument("--model", choices=sorted(CONTROLLERS),
                    help=f"the model (default: the scenario file's, else {DEFAULT_MODEL})")
    ap.add_argument("--controller", help="controller name (sets CTL_CONTROLLER)")
    ap.add_argument("--identity", choices=IDENTITIES, default="generic")
    ap.add_argument("--scenario-file", help="scenario TOML whose model, control rate, "
                    "constraints and attitude reference to take")
    ap.add_argument("--control-rate-hz", type=float, help="control loop rate (sets "
                    "CTL_RATE_HZ; default: the scenario file's control_rate_hz, else the "
                    "stored CTL_RATE_HZ)")
    ap.add_argument("--home", type=float, nargs=3, metavar=("LAT", "LON", "ALT"),
                    default=DEFAULT_HOME)
    ap.add_argument("--params-file", help="where parameters persist")
    ap.add_argument("--signing-key-file", help="MAVLink 2 signing: 32 raw bytes or a "
                    "passphrase (SHA-256, as MAVProxy); GCS/API traffic is signed, and with "
                    "MAV_SIGN_REQ 1 only correctly signed messages are accepted")
    ap.add_argument("--tlog", help="write every MAVLink message of the GCS and API links to "
                    "this .tlog (MAVProxy's format; survives a kill up to the last message)")
    ap.add_argument("--airborne-start", action="store_true",
                    help="the scenario starts in flight: arm at the first state and hold there")
    ap.add_argument("--wait-gcs", action="store_true",
                    help="do not start the plant (simulated time stays at 0) until a heartbeat "
                         "is heard on the API link")
    ap.add_argument("--speedup", type=float, metavar="X",
                    help="the plant paces its steps in real time at X (default: lockstep): "
                         "the loop's overruns count against the wall period, and the loop "
                         "does not poll for the next state")
    ap.add_argument("--no-port-table", action="store_true",
                    help="do not print the port table (heli-sitl prints one for all instances)")
    ap.add_argument("--param-metadata", metavar="FILE", help="write the parameter table as "
                    "PX4-style JSON metadata (ranges, units, rebootRequired) and exit")
    ap.add_argument("-v", "--verbose", action="store_true")
    return ap


def _start(args, ports: Ports, key: bytes | None, beacon: BootBeacon):
    """Everything after the boot beacon: parameters, the vehicle with its controller, the
    node on the beacon's ground links, the kernels warmed up. Returns (node, store, params
    path, seconds the warm-up took); ValueError / OSError naming what is wrong."""
    from .control.registry import controller_names
    from .node import AutopilotNode, NodeOptions
    from .snapshot import GeoOrigin
    from .vehicle import Vehicle

    params_path = Path(args.params_file) if args.params_file else (
        _state_dir() / f"params-{args.instance}.txt")
    params_path.parent.mkdir(parents=True, exist_ok=True)
    scenario = scenario_settings(args.scenario_file, args.model, args.control_rate_hz)
    model = scenario.model
    store = ParamStore(path=params_path, model=model)  # the model: CTL_CONTROLLER's rule
    for problem in store.load_problems:
        print(f"autopilot: {params_path}: {problem}", file=sys.stderr)
    if args.controller:
        if args.controller not in controller_names(model):
            raise ValueError(f"no controller {args.controller!r} for {model}; "
                             f"available: {controller_names(model)}")
        store.set("CTL_CONTROLLER", controller_index(model, args.controller))
    if scenario.control_rate_hz is not None:
        store.set("CTL_RATE_HZ", scenario.control_rate_hz)
    vehicle = Vehicle(model, controller_name(store, model), store,
                      GeoOrigin(*args.home), bounds=scenario.bounds,
                      attitude_reference=scenario.attitude_reference,
                      airborne_start=args.airborne_start)
    node = AutopilotNode(vehicle, store, NodeOptions(ports, args.identity,
                                                     speedup=args.speedup,
                                                     signing_key=key, tlog=args.tlog,
                                                     wait_gcs=args.wait_gcs, boot=beacon))
    return node, store, params_path, warm_up(model, vehicle.controller_name)


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if args.param_metadata:
        Path(args.param_metadata).write_text(json.dumps(param_metadata(), indent=1) + "\n")
        return 0
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="autopilot: %(message)s")
    beacon = None
    try:
        ports = Ports(args.instance)
        if args.speedup is not None and not (math.isfinite(args.speedup) and args.speedup > 0):
            raise ValueError(f"--speedup must be a positive number, got {args.speedup}")
        key = load_key(args.signing_key_file) if args.signing_key_file else None
        # a HEARTBEAT (MAV_STATE_BOOT) now, while the rest loads: ground stations see the
        # vehicle within a fraction of a second, and that it is not ready yet
        model = scenario_model(read_scenario_file(args.scenario_file)
                               if args.scenario_file else None, args.model)
        beacon = BootBeacon(ports, args.identity, initial_mode(model_has_position(model)),
                            key).start()
        node, store, params_path, compile_s = _start(args, ports, key, beacon)
    except (LinkError, ValueError, OSError) as exc:
        if beacon is not None:
            beacon.close()
        print(f"autopilot: {exc}", file=sys.stderr)
        return 2
    except BaseException:
        if beacon is not None:
            beacon.close()
        raise
    if not args.no_port_table:
        print(ports.table(), flush=True)
    print(f"autopilot: {model}, controller {node.vehicle.controller_name} at "
          f"{store.get_int('CTL_RATE_HZ')} Hz (ready in {compile_s:.1f} s), identity "
          f"{args.identity}, parameters in {params_path}"
          + (f", telemetry log {args.tlog}" if args.tlog else ""), flush=True)
    if key is not None:
        print(f"autopilot: MAVLink signing on (key from {args.signing_key_file}; "
              f"MAV_SIGN_REQ {store.get_int('MAV_SIGN_REQ')})", flush=True)
    stop = {"flag": False}

    def on_signal(signum, _frame):
        stop["flag"] = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    # everything built so far (modules, compiled kernels, the dialect) lives for the whole run:
    # out of the collector's reach, so no collection in flight walks it (a full one took
    # 40-65 ms, a dozen control ticks)
    gc.collect()
    gc.freeze()
    beacon.stop()  # ready: the node's first heartbeat (STANDBY) follows at once
    try:
        node.run(lambda: stop["flag"])
    finally:
        node.close()
        print(f"autopilot: {node.stats.summary()}; HIL {node.hil.counters}; signing rejected "
              f"{node.signing_rejected}; ticks that waited for the reference stream "
              f"{node.reference_waits}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

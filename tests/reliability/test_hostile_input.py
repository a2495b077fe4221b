"""Hostile input against the real SITL (plant and autopilot processes, lockstep) while it
flies: invalid values at every edge get the right refusal, then a seeded fuzz campaign
(``hostile.Fuzzer``) on the GCS and API ports and the autopilot's HIL socket.

What must hold: each invalid command is DENIED with a STATUSTEXT; a non-finite PARAM_SET gets
PARAM_ERROR and the value is unchanged; a mission item with a non-finite altitude ends the
upload with a MISSION_ACK error and the old mission stays; a NaN setpoint is refused with a
STATUSTEXT. Under the fuzz the loop keeps its rate (CTL_HZ 250, no HIL state skipped: lockstep
answered every period; simulated time goes on afterwards), no
handler raises (the exit summary counts 0 handler errors), the vehicle holds where it was,
and every undecodable frame is counted. The test prints how many frames of which kinds.
"""

from __future__ import annotations

import math
import re
import signal
import socket
import time

import numpy as np

from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.modes import Mode
from autopilot.mavlink.ports import Ports

from .hostile import Fuzzer
from .procs import fly_to, logs, observer, sitl_pair, wait_for_log

SEED = 20260612
FRAMES = 12_000
HIL_FRAMES = 1_000


def test_invalid_values_are_refused_and_a_fuzz_campaign_does_not_disturb_the_flight(tmp_path):
    with sitl_pair(52, tmp_path) as (n, plant, ap):
        v = observer(n)
        journal = v.subscribe("STATUSTEXT")
        try:
            fly_to(v, 6.0)
            # -- refusals with the right codes, one edge at a time
            texts = v.subscribe("STATUSTEXT")
            ack = v.command_long(d.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                                 math.inf, check=False)
            assert ack.result == d.MAV_RESULT_DENIED
            v.wait_message("STATUSTEXT", lambda m: "denied" in m.text.lower() or "not"
                           in m.text, sim_timeout_s=None, timeout_s=15, sub=texts)
            ack = v.command_long(d.MAV_CMD_COMPONENT_ARM_DISARM, math.nan, check=False)
            assert ack.result == d.MAV_RESULT_DENIED and v.armed

            before = v.get_param("MPC_XY_CRUISE")
            with v.subscribe(["PARAM_ERROR", "PARAM_VALUE"]) as sub:
                v.send(v.mav.param_set_encode(v.sysid, 1, b"MPC_XY_CRUISE", math.nan,
                                              d.MAV_PARAM_TYPE_REAL32))
                err = v.wait_message(["PARAM_ERROR", "PARAM_VALUE"], lambda m: m.param_id
                                     == "MPC_XY_CRUISE", sim_timeout_s=None, timeout_s=15,
                                     sub=sub)
            assert err.get_type() == "PARAM_ERROR"
            assert v.get_param("MPC_XY_CRUISE") == before

            with v.subscribe(["MISSION_REQUEST_INT", "MISSION_ACK"]) as sub:
                v.send(v.mav.mission_count_encode(v.sysid, 1, 1, d.MAV_MISSION_TYPE_MISSION))
                req = v.wait_message(["MISSION_REQUEST_INT", "MISSION_ACK"], sub=sub,
                                     sim_timeout_s=None, timeout_s=15)
                assert req.get_type() == "MISSION_REQUEST_INT"
                v.send(v.mav.mission_item_int_encode(
                    v.sysid, 1, 0, d.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, d.MAV_CMD_NAV_WAYPOINT,
                    1, 1, 0, 2, 0, math.nan, 473977420, 85455940, math.nan,
                    d.MAV_MISSION_TYPE_MISSION))
                ack = v.wait_message("MISSION_ACK", sub=sub, sim_timeout_s=None, timeout_s=15)
            assert ack.type == d.MAV_MISSION_INVALID_PARAM7, ack

            v.send(v.mav.set_position_target_local_ned_encode(
                0, v.sysid, 1, d.MAV_FRAME_LOCAL_NED, 0b0000_1111_1111_1000, math.nan, 0.0,
                -6.0, 0, 0, 0, 0, 0, 0, math.nan, math.nan))
            v.wait_message("STATUSTEXT", lambda m: "setpoint refused" in m.text,
                           sim_timeout_s=None, timeout_s=15, sub=texts)

            # -- the fuzz campaign
            hold = v.position_ned_m()
            t0_sim = v.sim_time_s
            hil_port = int(re.search(r"autopilot at 127\.0\.0\.1:(\d+)",
                                     plant.log_path.read_text()).group(1))
            p = Ports(n)
            targets = [("127.0.0.1", p.gcs_local), ("127.0.0.1", p.api_local)]
            fuzz = Fuzzer(SEED, p.sysid)
            hil_fuzz = Fuzzer(SEED + 1, p.sysid)
            tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            wall0 = time.monotonic()
            for i in range(FRAMES):
                tx.sendto(fuzz.frame(), targets[i % 2])
                if i % (FRAMES // HIL_FRAMES) == 0:
                    tx.sendto(hil_fuzz.frame(), ("127.0.0.1", hil_port))
                if i % 100 == 99:
                    time.sleep(0.01)  # about 10,000 frames per second
            tx.close()
            fuzz_sim_s = v.sim_time_s - t0_sim
            fuzz_wall_s = time.monotonic() - wall0
            v.wait_until(lambda v: v.sim_time_s > t0_sim + fuzz_sim_s + 2.0, "2 s more",
                         sim_timeout_s=None, timeout_s=60)
            rate = v.wait_message("NAMED_VALUE_FLOAT", lambda m: m.name == "CTL_HZ",
                                  sim_timeout_s=3, timeout_s=30)
            assert rate.value == 250.0 and ap.poll() is None
            assert v.armed and v.mode is Mode.HOLD
            drift = float(np.linalg.norm(v.position_ned_m() - hold))
            assert drift < 1.0, f"the vehicle moved {drift:.2f} m under the fuzz"
            ap.send_signal(signal.SIGINT)
            summary = wait_for_log(ap.log_path, "autopilot: loop:", timeout_s=30)
            line = next(s for s in summary.splitlines() if s.startswith("autopilot: loop:"))
            handler_errors = int(re.search(r"(\d+) handler errors", line).group(1))
            bad = int(re.search(r"(\d+) bad frames", line).group(1))
            foreign = int(re.search(r"(\d+) foreign HIL", line).group(1))
            print(f"\nfuzz seed {SEED}: {sum(fuzz.kinds.values())} frames to the GCS/API "
                  f"ports, kinds {dict(fuzz.kinds)}; {len(fuzz.types)} message types with "
                  f"valid CRC; {sum(hil_fuzz.kinds.values())} to the HIL socket, kinds "
                  f"{dict(hil_fuzz.kinds)}; simulated {fuzz_sim_s:.2f} s in {fuzz_wall_s:.1f} s "
                  f"wall meanwhile; "
                  f"autopilot counted {bad} bad frames, {foreign} foreign HIL datagrams, "
                  f"{handler_errors} handler errors; drift {drift:.2f} m\n{line}")
            assert handler_errors == 0
            # lockstep kept every control period: no state skipped, none refused
            assert re.search(r"lost=0,", summary) and re.search(r"bad=0,", summary), summary
            # every datagram to the HIL socket from a stranger dropped (the oversized ones
            # earlier, by the link's size limit)
            assert foreign == sum(hil_fuzz.kinds.values()) - hil_fuzz.kinds["oversized"]
            assert bad >= fuzz.kinds["junk"]
        except BaseException:
            print(logs(tmp_path))
            while (m := journal.get(0.01)) is not None:
                print("STATUSTEXT", m.text)
            raise
        finally:
            v.close()

"""Nothing lost: SIGKILL the autopilot process (real processes, real UDP).

* During a flight with ``--tlog``: the .tlog reads with pymavlink's own reader
  (``mavutil.mavlink_connection``) up to the kill, and holds everything the ground saw before
  it: every STATUSTEXT, the commands it sent and their ACKs, and telemetry at least as recent
  as the last LOCAL_POSITION_NED received. A torn last record is skipped by the reader.
* During parameter saves (a stream of PARAM_SETs, each rewriting the file atomically): the
  parameter file loads without a problem after every kill, and holds the last value the
  autopilot had confirmed (PARAM_VALUE) or one sent after it, never a broken file.
"""

from __future__ import annotations

import os
import random
import signal
import threading
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from autopilot.mavlink.codec import dialect as d  # noqa: E402
from autopilot.params import ParamStore  # noqa: E402
from autopilot.tlog import Tlog  # noqa: E402
from autopilot.mavlink.codec import make_codec  # noqa: E402
from gcs_tools.client import Vehicle  # noqa: E402
from gcs_tools.link import instance_url  # noqa: E402
from tests.e2e.launch import free_instance  # noqa: E402

from .procs import autopilot_args, fly_to, logs, observer, process, sitl_pair  # noqa: E402


def _read_tlog(path) -> list:
    conn = mavutil.mavlink_connection(str(path), dialect="common")
    out = []
    while (m := conn.recv_match()) is not None:
        if m.get_type() != "BAD_DATA":
            out.append(m)
    conn.close()
    return out


def test_a_torn_last_record_is_skipped_by_pymavlinks_reader(tmp_path):
    path = tmp_path / "t.tlog"
    log, codec = Tlog(path), make_codec(1, 1)
    for i in range(10):
        log.record(codec.named_value_float_encode(i, b"N", float(i)).pack(codec))
    log.close()
    data = path.read_bytes()
    path.write_bytes(data[:-7])  # a kill in the middle of a write (cannot happen with one
    msgs = _read_tlog(path)      # write() per record, but a full disk can do it)
    assert [m.value for m in msgs] == [float(i) for i in range(9)]
    assert all(m._timestamp > 1.6e9 for m in msgs)  # the records' wall-clock stamps


def test_sigkill_during_a_flight_leaves_a_tlog_with_everything_up_to_the_kill(tmp_path):
    tlog = tmp_path / "flight.tlog"
    with sitl_pair(57, tmp_path, autopilot_extra=("--tlog", str(tlog))) as (n, _plant, ap):
        v = observer(n)
        texts = v.subscribe("STATUSTEXT")
        acks = v.subscribe("COMMAND_ACK")
        try:
            fly_to(v, 5.0)
            v.goto_local(5.0, 0.0, -5.0)
            time.sleep(1.0)  # mid-flight: moving to the new point
            last_pos = v.latest("LOCAL_POSITION_NED")
            ap.send_signal(signal.SIGKILL)
            ap.wait()
            size = tlog.stat().st_size
            seen_texts = []
            while (m := texts.get(0.01)) is not None:
                seen_texts.append(m.text)
            seen_acks = []
            while (m := acks.get(0.01)) is not None:
                seen_acks.append(m.command)
        except BaseException:
            print(logs(tmp_path))
            raise
        finally:
            v.close()
    msgs = _read_tlog(tlog)
    sent = [m for m in msgs if m.get_srcSystem() == n + 1]
    received = [m for m in msgs if m.get_srcSystem() == 246]  # the observer's sysid
    logged_texts = [m.text for m in sent if m.get_type() == "STATUSTEXT"]
    assert all(t in logged_texts for t in seen_texts), set(seen_texts) - set(logged_texts)
    commands = [m.command for m in received if m.get_type() in ("COMMAND_LONG", "COMMAND_INT")]
    assert {d.MAV_CMD_COMPONENT_ARM_DISARM, d.MAV_CMD_NAV_TAKEOFF,
            d.MAV_CMD_DO_REPOSITION} <= set(commands)
    logged_acks = [m.command for m in sent if m.get_type() == "COMMAND_ACK"]
    assert all(c in logged_acks for c in seen_acks)
    newest = max(m.time_boot_ms for m in sent if m.get_type() == "LOCAL_POSITION_NED")
    assert newest >= last_pos.time_boot_ms
    dialect_only = sum(1 for m in msgs if m.get_type().startswith("UNKNOWN"))
    print(f"\ntlog after SIGKILL mid-flight: {size} bytes, {len(msgs)} messages "
          f"({len(sent)} common-dialect sent, {dialect_only} of our HELI_* dialect that "
          f"pymavlink's common reader leaves undecoded, {len(received)} received from the "
          f"observer); the ground saw "
          f"{len(seen_texts)} STATUSTEXT and {len(seen_acks)} COMMAND_ACK, all in the log; "
          f"newest position in the log {newest} ms >= last seen {last_pos.time_boot_ms} ms")


def test_sigkill_during_parameter_saves_keeps_a_whole_parameter_file(tmp_path):
    rng = random.Random(5)
    results = []
    for attempt in range(3):
        n = free_instance(58)
        with process(autopilot_args(n, tmp_path), tmp_path, f"autopilot-{attempt}") as ap:
            v = Vehicle.connect(instance_url(n, "api", "udpout"), timeout_s=60)
            confirmed: dict[str, float] = {}
            sent: dict[str, list[float]] = {"MPC_XY_CRUISE": [], "NAV_ACC_RAD": []}
            stop = threading.Event()

            def on_value(sub):
                while not stop.is_set():
                    m = sub.get(0.05)
                    if m is not None and m.param_id in sent:
                        confirmed[m.param_id] = m.param_value

            sub = v.subscribe("PARAM_VALUE")
            reader = threading.Thread(target=on_value, args=(sub,), daemon=True)
            reader.start()
            try:
                deadline = time.monotonic() + rng.uniform(1.0, 3.0)
                i = 0
                while time.monotonic() < deadline:  # about 500 saves per second
                    name = ("MPC_XY_CRUISE", "NAV_ACC_RAD")[i % 2]
                    value = float(round(rng.uniform(1.0, 9.0), 2))
                    sent[name].append(value)
                    v.send(v.mav.param_set_encode(v.sysid, 1, name.encode(), value,
                                                  d.MAV_PARAM_TYPE_REAL32))
                    i += 1
                    time.sleep(0.002)
                ap.send_signal(signal.SIGKILL)
                ap.wait()
                time.sleep(0.2)
            finally:
                stop.set()
                reader.join()
                v.close()
        store = ParamStore(path=tmp_path / "params.txt")
        assert store.load_problems == [], store.load_problems
        for name, values in sent.items():
            got = store.get(name)
            if name in confirmed:
                # the last confirmed value, or one sent after it (saved, echo not yet out)
                after = values[max(i for i, x in enumerate(values)
                                   if abs(x - confirmed[name]) < 1e-4):]
                assert any(abs(got - x) < 1e-4 for x in after), (name, got, confirmed[name])
        results.append((i, {k: store.get(k) for k in sent}))
    print(f"\nparameter file after SIGKILL during saves: {results} (sets sent, values kept)")

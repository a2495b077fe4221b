"""``heli-gcs record --web``: the live recording of a flight served to a browser, as on
a headless machine (real SITL, real ``heli-gcs`` subprocess, everything on loopback).

* The server really serves: the web viewer's page and its WebAssembly over HTTP, and the
  recording over gRPC: Rerun's own client (``rerun URL --save F.rrd``) receives the flight
  (the vehicle's position climbing to the takeoff height) with its blueprint.
* In a real browser (headless Chromium, software WebGL): the viewer draws the flight. Its
  screenshot, unlike the blank viewer's (the same page without a recording), shows the
  position curves of the climb and the flight north across the height of their plots (pixels
  in the measured values' colour), and a second one a few seconds later differs from it
  (live). The SITL runs at x1 (real time is lockstep with a pacer here): at full lockstep
  speed the two processes take both cores and the software-rendered viewer falls minutes
  behind the telemetry. The
  screenshots are kept in ``test-artefacts/rerun_web/`` (``$HELI_TEST_ARTEFACTS`` overrides).
  Without Chromium the browser test is skipped, saying how to install it (``.ci/run`` does).
"""

from __future__ import annotations

import io
import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from rerun.chunk import RrdReader

from autopilot.mavlink.frames import geodetic_from_ned
from autopilot.mavlink.ports import Ports
from gcs_tools.rerun_layout import BLUE
from tests.e2e.browser import Chromium, find_chromium
from tests.e2e.launch import free_instance, log_tail, sitl_process, stop_process
from tests.e2e.sitl import SimWaits, mavutil

ROOT = Path(__file__).resolve().parents[2]
RERUN_BIN = Path(sys.executable).with_name("rerun")
TAKEOFF_M = 8.0
HOME = (47.397742, 8.545594, 488.0)


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _artefacts() -> Path:
    out = Path(os.environ.get("HELI_TEST_ARTEFACTS", ROOT / "test-artefacts")) / "rerun_web"
    out.mkdir(parents=True, exist_ok=True)
    return out


@pytest.fixture(scope="module")
def web_flight(tmp_path_factory):
    """A SITL (x1) taking off to 8 m and flying north, recorded by ``heli-gcs record --web
    --save``; yields (viewer URL, gRPC URL, web port, sysid, SimWaits, the record process)."""
    tmp = tmp_path_factory.mktemp("web")
    n = free_instance(47)
    web_port, grpc_port = _free_tcp_port(), _free_tcp_port()
    with sitl_process(n, tmp, "--speedup", "1") as sitl:
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{Ports(n).api_remote}",
                                          source_system=245, source_component=190)
        record_log = open(tmp / "record.log", "w+")
        record = None
        try:
            assert conn.wait_heartbeat(timeout=90) is not None, log_tail(sitl.log_path)
            record = subprocess.Popen(
                [sys.executable, "-m", "gcs_tools", "-I", str(n), "--timeout", "60", "record",
                 "--web", "--web-port", str(web_port), "--grpc-port", str(grpc_port),
                 "--web-host", "127.0.0.1", "--save", str(tmp / "flight.rrd")],
                stdout=record_log, stderr=subprocess.STDOUT, text=True)
            deadline, url = time.monotonic() + 60, None
            while url is None:
                assert record.poll() is None and time.monotonic() < deadline, (
                    Path(record_log.name).read_text())
                found = re.search(r"Rerun web viewer: (\S+)", Path(record_log.name).read_text())
                url = found.group(1) if found else time.sleep(0.2)
            w = SimWaits(conn)
            w.until(lambda m: m.onboard_control_sensors_health
                    & mavutil.mavlink.MAV_SYS_STATUS_PREARM_CHECK, "pre-arm checks passed",
                    sim_timeout_s=30, types="SYS_STATUS")
            c = mavutil.mavlink
            assert w.command(c.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == c.MAV_RESULT_ACCEPTED
            ack = w.command(c.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                            TAKEOFF_M)
            assert ack.result == c.MAV_RESULT_ACCEPTED
            w.until(lambda m: m.z < -(TAKEOFF_M - 0.5), "takeoff", sim_timeout_s=40,
                    types="LOCAL_POSITION_NED")
            lat, lon, alt = geodetic_from_ned(np.array([60.0, 0.0, -TAKEOFF_M]), *HOME)
            conn.mav.command_int_send(  # then north (a goto), for a trail in the 3D view
                conn.target_system, 1, c.MAV_FRAME_GLOBAL_INT, c.MAV_CMD_DO_REPOSITION, 0, 0,
                -1, 1, 0, math.nan, int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)),
                float(alt))
            yield url, f"rerun+http://127.0.0.1:{grpc_port}/proxy", web_port, n + 1, w, record
        finally:
            conn.close()
            if record is not None:
                stop_process(record, signal.SIGINT, grace_s=20.0)
            record_log.close()
            print(Path(record_log.name).read_text())
    # --save beside --web: the same recording in the file
    saved = {str(c.entity_path) for c in RrdReader(tmp / "flight.rrd").stream()}
    assert f"/vehicle{n + 1}/position/d/value" in saved, sorted(saved)[:20]


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # a stream saved as it came
def test_record_web_serves_the_viewer_and_the_live_recording(web_flight, tmp_path):
    url, grpc_url, web_port, sysid, _, record = web_flight
    assert url.startswith(f"http://127.0.0.1:{web_port}/?url=rerun%2Bhttp")
    # the web viewer shipped in rerun-sdk, over HTTP
    with urllib.request.urlopen(f"http://127.0.0.1:{web_port}/", timeout=10) as r:
        page = r.read().decode()
        assert r.status == 200 and r.headers["Content-Type"].startswith("text/html")
    assert "re_viewer" in page
    with urllib.request.urlopen(f"http://127.0.0.1:{web_port}/re_viewer_bg.wasm",
                                timeout=30) as r:
        assert r.status == 200 and r.read(4) == b"\0asm"
    # the recording over gRPC, received by Rerun's own client (saving what it receives for a
    # few seconds, then stopped as a user stops it): the flight, and its blueprint
    saved = tmp_path / "received.rrd"
    client = subprocess.Popen([str(RERUN_BIN), "--bind", "127.0.0.1", "--port",
                               str(_free_tcp_port()), grpc_url, "--save", str(saved)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(6.0)
    finally:
        stop_process(client, signal.SIGINT, grace_s=20.0)
    assert saved.exists() and saved.stat().st_size > 0, client.stderr.read()
    reader = RrdReader(saved)
    assert reader.recordings(), reader.recordings()
    down = [v for c in reader.stream() if str(c.entity_path) == f"/vehicle{sysid}/position/d/value"
            for b in [c.to_record_batch()] if "Scalars:scalars" in b.schema.names
            for v in b.column("Scalars:scalars").to_pylist()]
    down = np.asarray(down, dtype=float).ravel()
    assert down.size > 50 and down.min() < -(TAKEOFF_M - 1.0), down
    origins = {o for store in reader.blueprints() for c in reader.stream(store=store)
               for b in [c.to_record_batch()] if "ViewBlueprint:space_origin" in b.schema.names
               for row in b.column("ViewBlueprint:space_origin").to_pylist() for o in row}
    assert any(o.startswith(f"/vehicle{sysid}") for o in origins), origins  # its blueprint
    assert record.poll() is None  # still recording


def _differs(a: Image.Image, b: Image.Image) -> float:
    """The fraction of pixels whose colour differs by more than 24 (of 255) in any channel."""
    x = np.asarray(a.convert("RGB"), dtype=int)
    y = np.asarray(b.convert("RGB"), dtype=int)
    return float(np.mean(np.abs(x - y).max(axis=2) > 24))


def _curve_rows(shot: Image.Image) -> int:
    """How many pixel rows of the first row of time series (position n, e, d: the top right of
    ``rerun_layout``'s tracking tab) hold a curve in the measured values' colour
    (``rerun_layout.BLUE``): a few while the vehicle sits on the ground (flat lines), most of
    the plots' height once it has climbed and flown (the curves span their autoscaled axes)."""
    rgb = np.asarray(shot.convert("RGB"), dtype=int)
    w, h = shot.size
    region = rgb[int(0.10 * h):int(0.35 * h), w // 2 + 8:]
    blue = np.abs(region - np.array(BLUE)).max(axis=2) < 40
    return int(np.count_nonzero(blue.any(axis=1)))


def _flight_drawn(shot: Image.Image) -> bool:
    return _curve_rows(shot) > 60


def _until(browser: Chromium, ready, timeout_s: float) -> Image.Image:
    """Screenshots every 2 s until ``ready(shot)`` (or the timeout: the last one, for the
    caller's assertion to judge)."""
    deadline = time.monotonic() + timeout_s
    while True:
        shot = Image.open(io.BytesIO(browser.screenshot()))
        if ready(shot) or time.monotonic() > deadline:
            return shot
        time.sleep(2.0)


def _light(shot: Image.Image) -> bool:
    """The viewer has loaded: its page is light (the loading screen is dark)."""
    return np.asarray(shot.convert("L"), dtype=float).mean() > 120


def test_a_headless_browser_draws_the_live_flight(web_flight):
    exe = find_chromium()
    if exe is None:
        pytest.skip("headless Chromium not found: install Debian's package (apt-get install "
                    "chromium; .ci/run does) or set HELI_CHROMIUM to a Chromium executable")
    url, _, web_port, _, _, _ = web_flight
    out = _artefacts()
    browser = Chromium(exe)
    try:
        # GIVEN the blank viewer (the same page, no recording to connect to)
        browser.navigate(f"http://127.0.0.1:{web_port}/")
        blank = _until(browser, _light, 90)
        blank.save(out / "blank.png")
        # WHEN the page is opened with the printed URL during the flight
        browser.navigate(url)
        first = _until(browser, _flight_drawn, 150)
        first.save(out / "flight.png")
        time.sleep(4.0)
        later = Image.open(io.BytesIO(browser.screenshot()))
        later.save(out / "flight_later.png")
    finally:
        browser.close()
    # THEN it draws the flight in the blueprint's layout (unlike the blank viewer: the position
    # curves of the climb and the flight north); and it goes on live
    print(f"screenshots in {out}: flight vs blank {_differs(first, blank):.2f}, curve rows "
          f"{_curve_rows(first)} (blank {_curve_rows(blank)}); later vs flight "
          f"{_differs(later, first):.3f}")
    assert _light(blank) and not _flight_drawn(blank)
    assert _differs(first, blank) > 0.04 and _flight_drawn(first)
    assert _differs(later, first) > 0.002


def test_a_taken_port_is_a_clear_error_and_the_url_names_both_servers():
    from gcs_tools.link import LinkError
    from gcs_tools.rerun_bridge import WebViewer, open_recording
    web = WebViewer(web_port=9091, grpc_port=9877, host="sitl.example")
    assert web.url == ("http://sitl.example:9091/?url=rerun%2Bhttp%3A%2F%2Fsitl.example%3A9877"
                       "%2Fproxy")
    assert web.origins() == ["http://sitl.example:9091"] and WebViewer().origins() == []
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(LinkError, match=f"TCP port {port} for the Rerun gRPC server"):
            open_recording(web=WebViewer(grpc_port=port, web_port=_free_tcp_port(),
                                         bind_ip="127.0.0.1"))

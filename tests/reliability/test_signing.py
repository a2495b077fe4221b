"""MAVLink 2 signing.

Codec level (``autopilot.mavlink.signing`` over the real generated codec): the key file rules,
signed frames accepted, unsigned / wrongly signed / replayed ones refused, unsigned
RADIO_STATUS still accepted. End to end (real plant and autopilot, ``--signing-key-file`` and
MAV_SIGN_REQ 1): an unsigned and a wrongly signed client get no telemetry (they never become
peers of the link) and their COMMAND_LONGs no answer, a signed one (gcs_tools with
``signing_key``) is ACKed, the same signed packet replayed gets no answer, and
the key appears in no output.
"""

from __future__ import annotations

import hashlib
import re
import signal
import socket
import time

import pytest

from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.codec import make_codec, parse
from autopilot.mavlink.ports import Ports
from autopilot.mavlink.signing import (UNSIGNED_ALLOWED, SigningKeyError, enable_signing,
                                       load_key)
from gcs_tools.client import Vehicle, VehicleTimeout
from gcs_tools.link import instance_url

from .procs import logs, sitl_pair, wait_for_log

PASSPHRASE = b"correct horse battery staple"
KEY = hashlib.sha256(PASSPHRASE).digest()


def test_key_file_is_raw_32_bytes_or_a_passphrase_hashed_as_mavproxy_does(tmp_path):
    raw = bytes(range(32))
    (tmp_path / "raw").write_bytes(raw)
    (tmp_path / "pass").write_bytes(PASSPHRASE + b"\n")
    (tmp_path / "empty").write_bytes(b"  \n")
    assert load_key(tmp_path / "raw") == raw
    assert load_key(tmp_path / "pass") == KEY
    with pytest.raises(SigningKeyError, match="empty"):
        load_key(tmp_path / "empty")
    with pytest.raises(SigningKeyError, match="cannot read") as err:
        load_key(tmp_path / "missing")
    assert str(tmp_path / "missing") in str(err.value)


def _vehicle_rx():
    rx = make_codec(1, 1)
    enable_signing(rx, KEY, sign_outgoing=False,
                   allow_unsigned=lambda _c, mid: mid in UNSIGNED_ALLOWED)
    return rx


def _command(codec, target: int = 1) -> bytes:
    return codec.command_long_encode(target, 1, d.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0,
                                     0).pack(codec)


def test_codec_accepts_signed_refuses_unsigned_wrong_and_replayed_allows_radio_status():
    rx = _vehicle_rx()
    good = make_codec(245, 190)
    enable_signing(good, KEY, link_id=3)
    wrong = make_codec(245, 191)
    enable_signing(wrong, hashlib.sha256(b"wrong").digest())
    plain = make_codec(245, 192)

    frame = _command(good)
    msgs, bad = parse(rx, frame)
    assert [m.get_type() for m in msgs] == ["COMMAND_LONG"] and bad == 0
    assert parse(rx, frame) == ([], 1)  # the same signed frame again: a replay
    assert parse(rx, _command(wrong))[0] == []
    assert parse(rx, _command(plain))[0] == []
    radio = plain.radio_status_encode(200, 190, 100, 90, 80, 0, 0).pack(plain)
    assert [m.get_type() for m in parse(rx, radio)[0]] == ["RADIO_STATUS"]
    assert [m.get_type() for m in parse(rx, _command(good))[0]] == ["COMMAND_LONG"]
    assert rx.signing.reject_count == 3


def _acked(sock, rx, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        sock.settimeout(max(0.01, deadline - time.monotonic()))
        try:
            data = sock.recv(4096)
        except socket.timeout:
            return False
        for m in parse(rx, data)[0]:
            if m.get_type() == "COMMAND_ACK" and m.command == d.MAV_CMD_REQUEST_MESSAGE:
                return True
    return False


def test_a_vehicle_requiring_signatures_answers_only_correctly_signed_fresh_commands(tmp_path):
    (tmp_path / "key.txt").write_bytes(PASSPHRASE)
    with sitl_pair(56, tmp_path, {"MAV_SIGN_REQ": 1},
                   autopilot_extra=("--signing-key-file", str(tmp_path / "key.txt"))
                   ) as (n, _plant, ap):
        url = instance_url(n, "api", "udpout")
        try:
            signed = Vehicle.connect(url, timeout_s=90, signing_key=KEY, source_system=247)
            try:
                ack = signed.command_long(d.MAV_CMD_REQUEST_MESSAGE, 148)
                assert ack.result == d.MAV_RESULT_ACCEPTED
            finally:
                signed.close()
            for key, sysid in ((None, 248), (hashlib.sha256(b"wrong").digest(), 249)):
                # an unsigned or wrongly signed client never becomes a peer of the link: no
                # telemetry reaches it (so it never hears the vehicle it would command)
                with pytest.raises((VehicleTimeout, TimeoutError), match="no heartbeat"):
                    Vehicle.connect(url, timeout_s=5, signing_key=key, source_system=sysid)
            # ... and their commands are never answered
            for codec in (make_codec(248, 190), make_codec(249, 190)):
                if codec.srcSystem == 249:
                    enable_signing(codec, hashlib.sha256(b"wrong").digest())
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
                    sock.sendto(_command(codec, Ports(n).sysid), ("127.0.0.1", Ports(n).api_local))
                    assert not _acked(sock, make_codec(248, 190), 3.0)

            # a replay: the same signed bytes twice from a raw socket
            tx = make_codec(250, 190)
            enable_signing(tx, KEY, link_id=9)
            frame = _command(tx, Ports(n).sysid)
            rx = make_codec(250, 190)
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
                sock.sendto(frame, ("127.0.0.1", Ports(n).api_local))
                assert _acked(sock, rx, 10.0)
                sock.sendto(frame, ("127.0.0.1", Ports(n).api_local))
                assert not _acked(sock, rx, 3.0)
            ap.send_signal(signal.SIGINT)
            out = wait_for_log(ap.log_path, "signing rejected", timeout_s=30)
            assert int(re.search(r"signing rejected (\d+)", out).group(1)) >= 3
            for leak in (KEY.hex(), PASSPHRASE.decode()):
                assert leak not in out
        except BaseException:
            print(logs(tmp_path))
            raise

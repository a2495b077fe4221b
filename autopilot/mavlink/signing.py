"""MAVLink 2 message signing, the part both ends share (published with the dialect, so ground
tools use the same rules): the secret key from a file, and a codec set up to sign.

Key file: exactly 32 bytes is the raw secret key; anything else is a passphrase (its text,
surrounding whitespace stripped) whose SHA-256 is the key, as MAVProxy's ``signing setup
PASSPHRASE`` makes it. The key is never printed, logged or sent; errors name the file, never
its content. Timestamps are MAVLink's: 10 us units since 2015-01-01 00:00 UTC, started from
the wall clock so that a restarted sender is not taken for a replay.

Which unsigned messages a vehicle requiring signatures still accepts: RADIO_STATUS (the
MAVLink signing guide's example: radios inject it unsigned), nothing else.
"""

from __future__ import annotations

import hashlib
import time
from pathlib import Path

from .codec import dialect as d

KEY_LEN = 32
EPOCH_2015_S = 1420070400
UNSIGNED_ALLOWED = frozenset({d.MAVLINK_MSG_ID_RADIO_STATUS})


class SigningKeyError(ValueError):
    """The key file cannot be used (the message names the file, never the key)."""


def load_key(path: str | Path) -> bytes:
    """The 32-byte secret key from ``path`` (raw key, or a passphrase hashed with SHA-256)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"signing key file {p}: cannot read ({exc.strerror})") from None
    if len(data) == KEY_LEN:
        return data
    passphrase = data.strip()
    if not passphrase:
        raise SigningKeyError(f"signing key file {p} is empty: put 32 raw bytes or a "
                              f"passphrase in it")
    return hashlib.sha256(passphrase).digest()


def timestamp_now() -> int:
    """MAVLink's signing timestamp of the wall clock now."""
    return int((time.time() - EPOCH_2015_S) * 1e5)


def enable_signing(codec, key: bytes, link_id: int = 0, sign_outgoing: bool = True,
                   allow_unsigned=None) -> None:
    """Make a pymavlink ``MAVLink`` codec sign what it packs (``sign_outgoing``) and check
    the signatures of what it parses; ``allow_unsigned(codec, msg_id) -> bool`` decides on
    unsigned or wrongly signed messages (None: reject them all)."""
    if len(key) != KEY_LEN:
        raise SigningKeyError(f"a signing key has {KEY_LEN} bytes, got {len(key)}")
    s = codec.signing
    s.secret_key = bytes(key)
    s.link_id = int(link_id) & 0xFF
    s.timestamp = max(s.timestamp, timestamp_now())
    s.sign_outgoing = sign_outgoing
    s.allow_unsigned_callback = allow_unsigned

"""The project dialect's generated codec: pymavlink's generator run on ``dialect.xml`` at first
import, never written by hand.

The generated module is cached per dialect/pymavlink version under ``$HELI_SITL_CACHE`` (default
``~/.cache/heli-sitl``), with its compiled code beside it; both are written to a temporary name
and renamed, so two processes starting at once never see a half-written file. ``make_codec(sysid, compid)`` returns the
generated ``MAVLink`` object (MAVLink 2) over an in-memory buffer: ``pack``/``parse_buffer``
without any socket (the node owns the sockets).

For other tools (a plain pymavlink script, MAVProxy): ``install_for_pymavlink()`` (the command
``heli-gcs dialect --install``) runs the same generator into pymavlink's own MAVLink 2 dialect
directory as ``heli_sitl.py``, with ``dialect.xml`` beside it as ``heli_sitl.xml``, where
``mavutil.mavlink_connection(..., dialect="heli_sitl")`` (with ``MAVLINK20=1``) and
``mavproxy.py --dialect heli_sitl`` find it; ``pymavlink_dialect_status()`` says whether the
installed copy is this dialect.xml's.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import importlib.util
import marshal
import os
import re
import shutil
import sys
import tempfile
from pathlib import Path
from types import ModuleType

import pymavlink
from pymavlink.generator import mavgen

from .files import write_atomic

DIALECT_XML = Path(__file__).with_name("dialect.xml")
_INCLUDES = ("development.xml", "common.xml", "standard.xml", "minimal.xml")
_MODULE_NAME = "heli_sitl_dialect"
PYMAVLINK_NAME = "heli_sitl"
"""The dialect's name for pymavlink's ``dialect=`` and MAVProxy's ``--dialect``, once installed."""


def _cache_dir() -> Path:
    return Path(os.environ.get("HELI_SITL_CACHE", Path.home() / ".cache" / "heli-sitl"))


def _generate(target: Path, name: str = "generated") -> None:
    """pymavlink's generator on dialect.xml, into ``target`` (module ``DIALECT = name``)."""
    pymavlink_xml = Path(pymavlink.__file__).parent / "dialects" / "v20"
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for name in _INCLUDES:  # mavgen resolves includes next to the including file
            shutil.copy(pymavlink_xml / name, tmp / name)
        xml = tmp / "heli_sitl.xml"
        shutil.copy(DIALECT_XML, xml)
        out = tmp / f"{name}.py"
        opts = mavgen.Opts(str(out), wire_protocol=mavgen.mavparse.PROTOCOL_2_0,
                           language="Python3", validate=True, strict_units=False)
        log = io.StringIO()
        with contextlib.redirect_stdout(log):  # the generator narrates every step
            ok = mavgen.mavgen(opts, [str(xml)])
        if not ok:
            raise RuntimeError(f"pymavlink's generator rejected {DIALECT_XML}:\n{log.getvalue()}")
        target.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(target, out.read_bytes())


def _code(source: Path):
    """The compiled module, from a marshal cache beside it when one matches this Python.

    Why our own cache: compiling the 1.9 MB generated source costs each process ~0.25 s and
    ~65 MB of resident memory that the allocator never returns (measured), and Python's own
    ``__pycache__`` is not written where PYTHONDONTWRITEBYTECODE is set (as on CI machines).
    """
    cache = source.with_name(f"{source.stem}.{sys.implementation.cache_tag}.code")
    magic = importlib.util.MAGIC_NUMBER
    try:
        data = cache.read_bytes()
        if data.startswith(magic):
            return marshal.loads(data[len(magic):])
    except (OSError, ValueError, EOFError, TypeError):
        pass  # absent or damaged: compile again
    code = compile(source.read_bytes(), str(source), "exec")
    try:
        write_atomic(cache, magic + marshal.dumps(code))
    except OSError:
        pass  # a read-only cache still works, just slower
    return code


def _load() -> ModuleType:
    key = hashlib.sha256(DIALECT_XML.read_bytes()
                         + pymavlink.__version__.encode()).hexdigest()[:16]
    target = _cache_dir() / f"{_MODULE_NAME}_{key}.py"
    if not target.exists():
        _generate(target)
    module = ModuleType(_MODULE_NAME)
    module.__file__ = str(target)
    sys.modules[_MODULE_NAME] = module  # (dataclasses and pickling look modules up here)
    exec(_code(target), module.__dict__)
    return module


dialect = _load()
"""The generated module: message classes (``dialect.MAVLink_heli_rotor_state_message``), enums
(``dialect.MAV_CMD_NAV_TAKEOFF``), and the ``MAVLink`` codec class."""


def pymavlink_dialect_dir() -> Path:
    """pymavlink's MAVLink 2 dialect directory (of the pymavlink this process imports)."""
    return Path(pymavlink.__file__).parent / "dialects" / "v20"


def pymavlink_dialect_status(dialects_dir: Path | None = None) -> str:
    """``"current"`` (installed from this dialect.xml), ``"stale"`` (from another version of
    it) or ``"absent"``."""
    d = Path(dialects_dir) if dialects_dir is not None else pymavlink_dialect_dir()
    module, xml = d / f"{PYMAVLINK_NAME}.py", d / f"{PYMAVLINK_NAME}.xml"
    if not (module.exists() and xml.exists()):
        return "absent"
    return "current" if xml.read_bytes() == DIALECT_XML.read_bytes() else "stale"


def install_for_pymavlink(dialects_dir: Path | None = None) -> Path:
    """Generate the dialect for pymavlink and MAVProxy (see the module docstring) into
    ``dialects_dir`` (default ``pymavlink_dialect_dir()``); the module's path. Each file is
    written under a temporary name and renamed. OSError (a read-only pymavlink) propagates."""
    d = Path(dialects_dir) if dialects_dir is not None else pymavlink_dialect_dir()
    if not d.is_dir():
        raise FileNotFoundError(f"no pymavlink dialect directory {d}")
    module = d / f"{PYMAVLINK_NAME}.py"
    _generate(module, name=PYMAVLINK_NAME)
    write_atomic(d / f"{PYMAVLINK_NAME}.xml", DIALECT_XML.read_bytes())
    return module


def uninstall_for_pymavlink(dialects_dir: Path | None = None) -> list[Path]:
    """Remove what ``install_for_pymavlink`` wrote; the paths removed."""
    d = Path(dialects_dir) if dialects_dir is not None else pymavlink_dialect_dir()
    removed = []
    for path in (d / f"{PYMAVLINK_NAME}.py", d / f"{PYMAVLINK_NAME}.xml"):
        if path.exists():
            path.unlink()
            removed.append(path)
    return removed


def message_names() -> dict[int, str]:
    """The project dialect's own messages (those of dialect.xml), by id."""
    own = {int(m) for m in re.findall(rb'<message id="(\d+)"', DIALECT_XML.read_bytes())}
    return {mid: cls.msgname for mid, cls in dialect.mavlink_map.items() if mid in own}


class _Buffer:
    """The file-like object the generated codec writes packed bytes to."""

    def __init__(self):
        self.chunks: list[bytes] = []

    def write(self, data: bytes) -> None:
        self.chunks.append(bytes(data))

    def take(self) -> bytes:
        data, self.chunks = b"".join(self.chunks), []
        return data


def make_codec(sysid: int, compid: int):
    """A MAVLink 2 codec for ``sysid``/``compid``: ``codec.<message>_encode(...)`` builds a
    message, ``codec.pack(msg)``... see pymavlink; ``codec.parse_buffer(data)`` returns the
    decoded messages or None. ``codec.file`` is an in-memory buffer (``take()`` empties it)."""
    codec = dialect.MAVLink(_Buffer(), srcSystem=sysid, srcComponent=compid)
    codec.robust_parsing = True  # count and skip bad bytes instead of raising
    return codec


_V2_MARKER, _V2_OVERHEAD, _SIGNATURE_LEN = 0xFD, 12, 13


def parse(codec, data: bytes) -> tuple[list, int]:
    """Decode a datagram: the good messages, and how many bad frames (wrong CRC, truncated,
    unknown id, junk) were skipped and should be counted.

    A datagram that is exactly one MAVLink 2 frame (every datagram of the HIL link, most of
    the ground links') goes straight to the codec's ``decode``, which checks the CRC and the
    signature as the byte-stream parser does, without that parser's buffering (a third of the
    cost of a state message); anything else goes through ``parse_buffer``."""
    n = len(data)
    if (n > _V2_OVERHEAD and data[0] == _V2_MARKER and data[2] in (0, 1)
            and n == _V2_OVERHEAD + data[1] + _SIGNATURE_LEN * data[2]):
        try:
            msg = codec.decode(bytearray(data))
        except dialect.MAVError:
            codec.total_receive_errors += 1
            return [], 1
        codec.total_bytes_received += n
        codec.total_packets_received += 1
        return [msg], 0
    good, bad = [], 0
    for msg in codec.parse_buffer(data) or ():
        if msg.get_type() == "BAD_DATA":
            bad += 1
        else:
            good.append(msg)
    return good, bad

"""What a vehicle's messages say, read once for every ground tool: char[] fields as text,
STATUSTEXT chunks joined, enum values named, the HEARTBEAT's custom_mode layout, mode and arming,
and mode names as users type them. Pure functions of decoded messages: no link, no clock.
"""

from __future__ import annotations

from autopilot.mavlink.codec import dialect as d
from autopilot.mavlink.modes import MODE_TABLE, Mode, mode_from_custom

MODE_ALIASES = {  # names users of other stacks type, to our modes
    "LOITER": Mode.HOLD, "POSHOLD": Mode.HOLD, "BRAKE": Mode.HOLD, "POSCTL": Mode.HOLD,
    "ALT_HOLD": Mode.ALT_ATT, "ALTCTL": Mode.ALT_ATT, "AUTO": Mode.MISSION,
    "GUIDED": Mode.OFFBOARD, "RETURN": Mode.RTL}


def text(value) -> str:
    """A char[] field as text (pymavlink gives str or bytes, NUL-padded)."""
    if isinstance(value, bytes):
        value = value.decode("utf-8", "replace")
    return value.rstrip("\x00")


def join_statustext(msgs) -> str:
    """The texts of STATUSTEXT messages, chunks of one long text (same non-zero ``id``,
    MAVLink 2's chunking) joined back together, separate texts separated by "; "."""
    texts: list[str] = []
    last_id = None
    for m in msgs:
        chunk = text(m.text)
        if m.id and m.id == last_id and texts:
            texts[-1] += chunk
        else:
            texts.append(chunk)
        last_id = m.id or None
    return "; ".join(texts)


def enum_name(enum: str, value: int) -> str:
    """The dialect's name of ``value`` in ``enum`` (``MAV_RESULT_DENIED``), or "ENUM value"."""
    entry = d.enums.get(enum, {}).get(int(value))
    return entry.name if entry is not None else f"{enum} {value}"


def enum_short(enum: str, value: int) -> str:
    """The name without the enum's prefix (``DENIED``), or the number."""
    entry = d.enums.get(enum, {}).get(int(value))
    return entry.name.removeprefix(enum + "_") if entry else str(value)


def identity(heartbeat) -> str:
    """``"ardupilot"`` or ``"px4"``: the custom_mode layout a HEARTBEAT (or None) uses."""
    return ("ardupilot" if heartbeat is not None
            and heartbeat.autopilot == d.MAV_AUTOPILOT_ARDUPILOTMEGA else "px4")


def armed(heartbeat) -> bool:
    return bool(heartbeat is not None and heartbeat.base_mode & d.MAV_MODE_FLAG_SAFETY_ARMED)


def mode(heartbeat) -> Mode | None:
    """Our mode from a HEARTBEAT's custom_mode (None: no heartbeat, or not one of ours)."""
    return (None if heartbeat is None
            else mode_from_custom(int(heartbeat.custom_mode), identity(heartbeat)))


def parse_mode(name: Mode | str) -> Mode:
    """A ``Mode`` from itself or a name (ours, or what PX4/ArduPilot users type)."""
    if isinstance(name, Mode):
        return name
    key = str(name).strip().upper()
    if key in Mode.__members__:
        return Mode[key]
    if key in MODE_ALIASES:
        return MODE_ALIASES[key]
    raise ValueError(f"unknown mode {name!r}: one of "
                     f"{', '.join(r.mode.value for r in MODE_TABLE)} "
                     f"(or {', '.join(sorted(MODE_ALIASES))})")

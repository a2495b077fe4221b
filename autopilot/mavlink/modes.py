"""The one documented flight-mode table, driving the heartbeat, DO_SET_MODE, the standard-modes
messages and the guidance.

| mode      | what it does                                   | PX4 main.sub  | ArduCopter | standard mode  | needs horizontal position |
|-----------|------------------------------------------------|---------------|------------|----------------|------|
| HOLD      | hold the current position and heading          | AUTO.LOITER 4.3 | LOITER 5 | POSITION_HOLD 1 | yes |
| ALT_ATT   | hold altitude, track attitude references       | ALTCTL 2.0    | ALT_HOLD 2 | ALTITUDE_HOLD 4 | no  |
| TAKEOFF   | climb vertically to the takeoff altitude, hold | AUTO.TAKEOFF 4.2 | GUIDED 4 (*) | TAKEOFF 8  | no (vertical) |
| LAND      | descend, touch down, detect landing, disarm    | AUTO.LAND 4.6 | LAND 9     | LAND 7          | no  |
| RTL       | climb to the return altitude, fly home, land   | AUTO.RTL 4.5  | RTL 6      | SAFE_RECOVERY 5 | yes |
| MISSION   | fly the uploaded mission                       | AUTO.MISSION 4.4 | AUTO 3  | MISSION 6       | yes |
| OFFBOARD  | track external setpoints (offboard / guided)   | OFFBOARD 6.0  | GUIDED 4   | NON_STANDARD 0  | yes (position setpoints) |

(*) ArduCopter has no takeoff mode; an ArduPilot-identity takeoff runs in GUIDED, and GUIDED
decodes to OFFBOARD (in its GUIDED flavour: entered without setpoints, it holds). PX4's
custom_mode layout is ``main << 16 | sub << 24``.

Accepted on input only (DO_SET_MODE), ArduPilot identity: BRAKE 17 is HOLD. MAVSDK's
``Action.hold()`` sends BRAKE to an ArduPilot vehicle, and MAVSDK 4.1 aborts the whole process
when that is refused; the heartbeat then reports LOITER 5.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from .codec import dialect as d
from .conventions import IDENTITIES

# the flight-stack identities (conventions.IDENTITIES): the heartbeat's ``autopilot`` field
# below, and the custom_mode layout, ArduCopter's for ``ardupilot`` and PX4's otherwise
AUTOPILOT_FIELD = {"generic": d.MAV_AUTOPILOT_GENERIC, "px4": d.MAV_AUTOPILOT_PX4,
                   "ardupilot": d.MAV_AUTOPILOT_ARDUPILOTMEGA}


class Mode(Enum):
    HOLD = "HOLD"
    ALT_ATT = "ALT_ATT"
    TAKEOFF = "TAKEOFF"
    LAND = "LAND"
    RTL = "RTL"
    MISSION = "MISSION"
    OFFBOARD = "OFFBOARD"


@dataclass(frozen=True)
class ModeRow:
    mode: Mode
    px4_main: int
    px4_sub: int
    arducopter: int
    standard: int
    needs_position: bool
    description: str

    @property
    def px4_custom_mode(self) -> int:
        return (self.px4_main << 16) | (self.px4_sub << 24)


MODE_TABLE: tuple[ModeRow, ...] = (
    ModeRow(Mode.HOLD, 4, 3, 5, 1, True, "hold the current position and heading"),
    ModeRow(Mode.ALT_ATT, 2, 0, 2, 4, False, "hold altitude, track attitude references"),
    ModeRow(Mode.TAKEOFF, 4, 2, 4, 8, False, "climb vertically to the takeoff altitude, hold"),
    ModeRow(Mode.LAND, 4, 6, 9, 7, False, "descend, touch down, detect landing, disarm"),
    ModeRow(Mode.RTL, 4, 5, 6, 5, True, "climb to the return altitude, fly home, land"),
    ModeRow(Mode.MISSION, 4, 4, 3, 6, True, "fly the uploaded mission"),
    ModeRow(Mode.OFFBOARD, 6, 0, 4, 0, True, "track external setpoints"),
)
ROW = {r.mode: r for r in MODE_TABLE}
ARDUCOPTER_INPUT_ALIASES = {17: Mode.HOLD}  # BRAKE (see the module docstring)


def model_has_position(model_name: str) -> bool:
    """Whether a vehicle of this model knows its horizontal position (every model but the
    2018 paper's altitude/attitude one, ``flapping_attitude``)."""
    return model_name != "flapping_attitude"


def initial_mode(has_position: bool) -> Mode:
    """The mode a vehicle rests in: from boot until a command changes it (its heartbeats say so
    while it still loads, ``autopilot/boot.py``), after a disarm, and where a mode cannot be
    entered: HOLD, or ALT_ATT without a position."""
    return Mode.HOLD if has_position else Mode.ALT_ATT


def custom_mode(mode: Mode, identity: str) -> int:
    """The heartbeat's custom_mode of ``mode`` for the identity ``"px4"`` (PX4 layout, also used
    by the generic identity) or ``"ardupilot"`` (ArduCopter numbers)."""
    row = ROW[mode]
    return row.arducopter if identity == "ardupilot" else row.px4_custom_mode


def mode_from_custom(custom: int, identity: str) -> Mode | None:
    """Decode DO_SET_MODE's / a heartbeat's custom mode; None if no mode of ours matches. For
    PX4, ``custom`` is ``main << 16 | sub << 24`` (sub 0 accepted for AUTO as AUTO.LOITER)."""
    if identity == "ardupilot":
        if custom in ARDUCOPTER_INPUT_ALIASES:
            return ARDUCOPTER_INPUT_ALIASES[custom]
        for row in MODE_TABLE:  # GUIDED (4) is shared: it decodes to OFFBOARD, not TAKEOFF
            if row.arducopter == custom and row.mode is not Mode.TAKEOFF:
                return row.mode
        return None
    main, sub = (custom >> 16) & 0xFF, (custom >> 24) & 0xFF
    for row in MODE_TABLE:
        if row.px4_main == main and (row.px4_sub == sub or (main == 4 and sub == 0 and
                                                            row.mode is Mode.HOLD)):
            return row.mode
    return None


def mode_from_px4_main_sub(main: int, sub: int) -> Mode | None:
    """DO_SET_MODE carries PX4's main and sub mode in param2 and param3."""
    return mode_from_custom((int(main) << 16) | (int(sub) << 24), "px4")


def mode_from_standard(standard: int) -> Mode | None:
    for row in MODE_TABLE:
        if row.standard == standard and standard != 0:
            return row.mode
    return None

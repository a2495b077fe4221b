"""The mode table: every mode encodes and decodes in both identities and as a standard mode."""

import pytest

from autopilot.mavlink.modes import (MODE_TABLE, Mode, custom_mode, mode_from_custom,
                                           mode_from_px4_main_sub, mode_from_standard)


@pytest.mark.parametrize("row", MODE_TABLE, ids=lambda r: r.mode.value)
def test_px4_layout_round_trips(row):
    assert mode_from_custom(custom_mode(row.mode, "px4"), "px4") is row.mode
    assert mode_from_px4_main_sub(row.px4_main, row.px4_sub) is row.mode


def test_ardupilot_numbers_decode_to_our_modes():
    assert mode_from_custom(5, "ardupilot") is Mode.HOLD
    assert mode_from_custom(3, "ardupilot") is Mode.MISSION
    assert mode_from_custom(4, "ardupilot") is Mode.OFFBOARD  # GUIDED
    assert mode_from_custom(9, "ardupilot") is Mode.LAND
    assert mode_from_custom(0, "ardupilot") is None  # STABILIZE: not ours


def test_standard_modes_and_unknowns():
    assert mode_from_standard(6) is Mode.MISSION and mode_from_standard(0) is None
    assert mode_from_custom((5 << 16), "px4") is None  # ACRO: not ours
    assert mode_from_px4_main_sub(4, 0) is Mode.HOLD   # plain AUTO

"""``heli-sitl --count``: the instances' ports, files, homes and commands (no processes)."""

import argparse
import math

import numpy as np
import pytest

from autopilot.mavlink.frames import ned_from_geodetic
from autopilot.mavlink.ports import MAX_INSTANCE, instances, table_of
from sitl_plant.launcher import (
    build_commands,
    instance_args,
    instance_path,
    parse_offset_line,
)


def _args(**kw):
    base = dict(lockstep=True, speedup=1.0, instance=5, count=3, seed=7, home=None,
                identity="ardupilot", controller="hover", control_rate_hz=None,
                state_log="run/flight.states", tlog="run/{instance}.tlog", wait_gcs=True,
                free_running=False, signing_key_file=None)
    base.update(kw)
    return argparse.Namespace(**base)


def test_instances_are_consecutive_and_must_fit():
    group = instances(5, 3)
    assert [p.instance for p in group] == [5, 6, 7] and [p.sysid for p in group] == [6, 7, 8]
    assert len({p.api_remote for p in group}) == 3 and len({p.hil for p in group}) == 3
    with pytest.raises(ValueError, match="allows --count up to 2"):
        instances(MAX_INSTANCE - 1, 3)
    with pytest.raises(ValueError, match=">= 1"):
        instances(0, 0)
    table = table_of(group)
    assert table.count("\n") == 4 and "udpin:0.0.0.0:14550" in table
    assert "udp 127.0.0.1:4566" in table and "udpin:0.0.0.0:14547" in table


def test_each_instance_gets_its_own_files_and_the_same_other_options():
    assert instance_path("a/flight.states", 3, 1) == "a/flight.states"  # one instance: as given
    assert instance_path("a/flight.states", 3, 2) == "a/flight-I3.states"
    assert instance_path("a/{instance}/f.tlog", 3, 2) == "a/3/f.tlog"
    args = _args()
    one = instance_args(args, 2, 3, None)
    assert one.instance == 7 and one.state_log == "run/flight-I7.states"
    assert one.tlog == "run/7.tlog" and one.home is None and args.instance == 5
    cmds = build_commands(one, "x.toml", "six_dof")
    assert cmds["plant"][cmds["plant"].index("-I") + 1] == "7"
    assert cmds["autopilot"][cmds["autopilot"].index("-I") + 1] == "7"
    for option in ("--identity", "--controller", "--wait-gcs"):
        assert option in cmds["autopilot"]
    assert cmds["plant"][cmds["plant"].index("--seed") + 1] == "7"


def test_auto_offset_line_spaces_the_homes_along_a_bearing():
    assert parse_offset_line("90,10") == (90.0, 10.0)
    for bad in ("90", "90,-1", "a,b", "90,10,3", "nan,1"):
        with pytest.raises(ValueError, match="BEARING,DISTANCE"):
            parse_offset_line(bad)
    home = [47.0, 8.0, 500.0]
    args = _args(home=home)
    homes = [instance_args(args, k, 3, (90.0, 10.0)).home for k in range(3)]
    ned = [ned_from_geodetic(*h, *home) for h in homes]
    for k, p in enumerate(ned):
        assert np.allclose(p, [0.0, 10.0 * k, 0.0], atol=1e-3), (k, p)
    north = instance_args(args, 2, 3, (0.0, 5.0)).home
    assert math.isclose(float(ned_from_geodetic(*north, *home)[0]), 10.0, abs_tol=1e-3)

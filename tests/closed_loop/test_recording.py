"""A run written to .rrd is readable by Rerun's own reader, with the entities a user looks for."""

from rerun.chunk import RrdReader

from autopilot.control.registry import make_controller
from sitl_plant.closed_loop import run_closed_loop
from sitl_plant.recording import save_rrd
from sitl_plant.scenario import load_scenario


def test_runs_are_recorded_with_their_channels_bounds_and_blueprint(tmp_path):
    sc = load_scenario("ma2023_cave")
    res = run_closed_loop(sc.make_plant(), make_controller("hover", "six_dof"), sc.trajectory,
                          1.0, sc.control_period_us, scenario=sc.name)
    path = save_rrd(tmp_path / "cave.rrd", {"hover": res})
    reader = RrdReader(str(path))
    assert len(reader.recordings()) == 1 and len(reader.blueprints()) == 1
    rows = {}
    for chunk in reader.stream():
        rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + chunk.num_rows
    n = len(res.t_s)
    assert rows["/hover/world/heli"] == n
    for key in ("value", "ref", "lo", "hi"):
        assert rows[f"/hover/channels/pos_d_m/{key}"] >= n
    assert rows["/hover/inputs/t_mr_n"] == n
    assert rows["/hover/diag/err_pos_ned_m"] == n

"""The paper-reproduction command on a short horizon: every PNG, the .rrd and the table exist
and are readable (the .rrd through Rerun's own reader)."""

import json

import matplotlib.image as mpimg
import pytest
from rerun.chunk import RrdReader

from sitl_plant.figures import PAPERS, main, write_paper


@pytest.mark.parametrize("paper", sorted(PAPERS))
def test_figures_command_writes_readable_pngs_rrd_and_table(paper, tmp_path):
    written = write_paper(paper, tmp_path, horizon_s=0.4)
    pngs = [p for k, p in written.items() if k not in ("rrd", "table")]
    assert len(pngs) == {"2018": 14, "2023": 12}[paper]
    for path in pngs:
        image = mpimg.imread(path)
        assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100
    reader = RrdReader(str(written["rrd"]))
    entities = {str(c.entity_path) for c in reader.stream()}
    for run in PAPERS[paper].runs:
        assert f"/{run}/world/heli" in entities and f"/{run}/channels/pos_d_m/value" in entities
    assert len(reader.blueprints()) == 1
    table = json.loads((tmp_path / paper / "table.json").read_text())
    assert set(table) == set(PAPERS[paper].runs)
    assert "proposed" in written["table"].read_text()


def test_figures_main_runs_from_the_command_line_arguments(tmp_path, capsys):
    assert main(["--paper", "2018", "--out", str(tmp_path), "--horizon-s", "0.2"]) == 0
    assert "max_ratio_z" in capsys.readouterr().out

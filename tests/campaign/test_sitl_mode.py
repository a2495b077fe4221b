"""SITL mode: two samples of the 2023 comparison flown through the full stack (two SITL
instances in lockstep at once, the reference streamed by ``gcs_tools fly-scenario``) agree with
the in-process loop on their metrics within ``sitl_mode.TOLERANCE``: minimum margins 0.15 m
(position) and 0.05 rad (angles, flapping), RMS position errors 0.25 m, the same violation
verdict. 25 s of the cave, through the ceiling, where the SPA acts."""

from sitl_plant.campaign import load_campaign
from sitl_plant.campaign.sitl_mode import TOLERANCE, compare_sitl
from tests.e2e.launch import free_instance


def test_sitl_mode_agrees_with_the_in_process_loop(derived, tmp_path):
    c = load_campaign(derived("ma2023_comparison", samples=4))
    n0 = free_instance(66)
    n1 = free_instance(67 if n0 != 67 else 68)
    report = compare_sitl(c, [0, 1], "safe_sodo", tmp_path / "sitl", instance=[n0, n1],
                          duration_s=25.0, timeout_s=240.0)
    print(report.text())
    assert len(report.samples) == 2
    for s in report.samples:
        # the SITL flew the whole flight and reported its margins all along (10 Hz)
        assert s.messages > 150, report.text()
        assert set(s.diffs) == set(TOLERANCE), report.text()
        assert s.in_process["violated"] is False and s.sitl["violated"] is False
    assert report.agree, report.text()

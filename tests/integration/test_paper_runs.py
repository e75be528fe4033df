"""The paper's runs (Tables II, III and V settings): slow, run by ``make test-slow``.

Every robot arrives, no contact (min d_ij >= 0, min d_io >= 0), and the metrics written
to metrics.json match a brute-force recomputation from trajectories.npz.
"""

from __future__ import annotations

import pytest

from crover_opt.cli import main
from crover_opt.scenario import load_scenario
from tests.integration.test_closed_loop import check_run_folder

pytestmark = pytest.mark.slow


def _run(tmp_path, name, robots=None):
    out = tmp_path / "run"
    argv = ["run", name, "--out", str(out), "--quiet"]
    if robots is not None:
        argv += ["--robots", str(robots)]
    status = main(argv)
    scenario = load_scenario(name, robots=robots)
    metrics = check_run_folder(out, scenario)
    return status, metrics


@pytest.mark.parametrize("robots", [25, 50, 250])
@pytest.mark.parametrize("name", ["scenario1", "scenario2"])
def test_paper_scenarios_arrive_without_contact(tmp_path, name, robots):
    status, m = _run(tmp_path, name, robots)
    assert m["stopped"] == "arrived" and m["reached_fraction"] == 1.0
    assert m["min_dij_m"] >= 0 and m["min_dio_m"] >= 0
    assert status == 0 and m["success"]


@pytest.mark.parametrize("name", [
    "ddr_lab", "uav_lab", "agv_lab",
])
def test_lab_scenarios_with_their_robot_models(tmp_path, name):
    status, m = _run(tmp_path, name)
    assert m["stopped"] == "arrived" and m["reached_fraction"] == 1.0
    assert m["min_dij_m"] >= 0 and m["min_dio_m"] >= 0
    assert status == 0 and m["success"]

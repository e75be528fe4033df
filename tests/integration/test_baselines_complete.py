"""The paper's 25-robot runs of FC, Tube, PC and CC-ADOC complete scenario1 (Table II).

``crover run scenario1 --robots 25 --method fc|tube|pc|cc-adoc``: every robot arrives
without contact and the command exits 0 (a few minutes each on two cores, hence ``slow``).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from crover_opt.cli import main


@pytest.mark.slow
@pytest.mark.parametrize("method", ["fc", "tube", "pc", "cc-adoc"])
def test_scenario1_with_25_robots_completes(method, tmp_path):
    out = tmp_path / method
    status = main(["run", "scenario1", "--robots", "25", "--method", method,
                   "--out", str(out), "--quiet"])
    assert status == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["method"] == method and metrics["success"]
    assert metrics["stopped"] == "arrived" and metrics["reached_fraction"] == 1.0
    assert metrics["min_dij_m"] > 0 and metrics["min_dio_m"] > 0
    with np.load(out / "trajectories.npz") as run:
        assert run["positions"].shape[1] == 25

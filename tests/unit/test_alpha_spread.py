"""scripts/alpha_spread.py against brute force on small synthetic records."""

from __future__ import annotations

import json

import numpy as np
import pytest

from scripts.alpha_spread import binding_steps, compare, markdown, planned_components
from scripts.where_clearance_is_lost import crowding


def _step(k, weights, binding=0):
    return {"macro_step": k, "binding_cvar_rows": binding,
            "planned": {"weights": weights, "means": [[0, 0]] * len(weights),
                        "covariances": [np.eye(2).tolist()] * len(weights)}}


def test_planned_components_and_binding_steps():
    steps = [_step(0, [0.5, 0.5]), _step(1, [0.9, 0.0999, 0.0001], binding=2),
             _step(2, [0.25, 0.25, 0.25, 0.25], binding=1)]
    assert binding_steps(steps) == {1, 2}
    assert planned_components(steps, {1, 2}, 1e-3) == pytest.approx((2 + 4) / 2)
    assert planned_components(steps, {0}, 1e-3) == 2
    assert np.isnan(planned_components(steps, set(), 1e-3))


def test_neighbour_counts_against_brute_force():
    rng = np.random.default_rng(4)
    positions = rng.uniform(0, 5, size=(6, 40, 2))
    rows = rng.integers(0, 6, size=40)
    got = crowding(positions, rows, 1.0)
    for i, row in enumerate(rows):
        d = np.linalg.norm(positions[row] - positions[row, i], axis=1)
        assert got[i] == np.sum(d <= 1.0) - 1


def test_compare_pairs_seeds_and_reads_each_run(tmp_path):
    """Two robots in scenario2's open start area: robot 0 is alone, robot 1 has robot 2
    beside it at 0.5 m; at alpha 0.05 robot 2 is 3 m away instead."""
    def run(name, gap, weights_at_1):
        folder = tmp_path / name
        folder.mkdir()
        p = np.array([[[10.0, 80.0], [20.0, 80.0], [20.0 + gap, 80.0]]] * 3)
        np.savez(folder / "trajectories.npz", positions=p, radius=0.12, dt=0.1)
        steps = [_step(0, [1.0]), _step(1, weights_at_1, binding=int(len(weights_at_1) > 2))]
        (folder / "plan.json").write_text(json.dumps({"macro_steps": steps}))

    run("scenario2-crover-n3-a0.05-s4", 3.0, [0.4, 0.3, 0.3])
    run("scenario2-crover-n3-a0.3-s4", 0.5, [0.5, 0.5])
    (row,) = compare(tmp_path, 3, reach=1.0, min_weight=1e-3)
    assert row["seed"] == "4" and row["binding_steps"] == 1
    assert row["components_binding_0.05"] == 3 and row["components_binding_0.3"] == 2
    assert row["components_before_0.05"] == row["components_before_0.3"] == 1
    assert row["neighbours_0.05"] == 0.0
    assert row["neighbours_0.3"] == pytest.approx(2 / 3)
    table = markdown([row], "test", 1.0)
    assert "| planned components where (9i) binds at 0.05 | 3.000 | 2.000 | +1.000 | 1 of 1 |" \
        in table

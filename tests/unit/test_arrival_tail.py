"""scripts/arrival_tail.py against brute force on small synthetic trajectories."""

from __future__ import annotations

import numpy as np
import pytest

from crover_opt.gmm import GaussianMixture
from scripts.arrival_tail import analyse, leavers


def test_leavers_against_brute_force():
    rng = np.random.default_rng(2)
    inside = rng.random((30, 50)) < 0.4
    for after in (0, 7, 29):
        got = set(leavers(inside, after).tolist())
        want = {i for i in range(50)
                if any(inside[r, i] and (~inside[r + 1:, i]).any() for r in range(after, 30))}
        assert got == want


def test_analyse_tells_first_arrivals_from_leaving():
    target = GaussianMixture(np.array([1.0]), np.array([[0.0, 0.0]]), np.eye(2)[None])
    t = np.arange(11) * 1.0                                     # dt = 1 s, 11 rows
    # robot 0 walks in from x = 10 and stays; robot 1 is in from the start, leaves at
    # t = 8 (x = 3.5) and comes back at t = 10; robot 2 never arrives
    x0 = np.stack([np.maximum(10 - 1.5 * t, 0.5), 0 * t], axis=1)
    x1 = np.stack([np.where((t >= 8) & (t < 10), 3.5, 1.0), 0 * t], axis=1)
    x2 = np.stack([20 + 0 * t, 0 * t], axis=1)
    positions = np.stack([x0, x1, x2], axis=1)
    got = analyse(positions, 1.0, target, 3.0, at=[4.0, 5.0], after=0.0)
    assert got["never_arrived"] == 1
    assert got["last_first_arrival_s"] == pytest.approx(5.0)   # 10 - 1.5 t <= 3 at t = 5
    assert got["first_arrived_by"] == {4.0: 1, 5.0: 2}
    assert got["inside_at_end"] == 2
    assert got["leavers"] == 1
    assert got["leaving_mahalanobis_median"] == pytest.approx(3.5)
    assert analyse(positions, 1.0, target, 3.0, at=[], after=9.0)["leavers"] == 0
    sides = got["exits_by_component"]
    assert sides == [{"mean": [0.0, 0.0], "count": 1, "angle_median_deg": 0.0}]
    late = got["late_entries_by_component"][0]
    assert late["count"] >= 1 and late["angle_median_deg"] == pytest.approx(0.0)

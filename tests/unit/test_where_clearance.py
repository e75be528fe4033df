"""scripts/where_clearance_is_lost.py: each robot's closest approach to an obstacle, when and
where, on trajectories whose answer is known."""

from __future__ import annotations

import numpy as np

from crover_opt.geometry import Polygon
from scripts.where_clearance_is_lost import clearance_moments, crowding

WALLS = (Polygon.from_vertices([[4, 0], [6, 0], [6, 4], [4, 4]]),
         Polygon.from_vertices([[4, 5], [6, 5], [6, 9], [4, 9]]))


def test_closest_approach_in_a_passage_and_at_a_face():
    """Robot 0 drives through the 1 m passage 0.2 m off its centre line (closest 0.3 m
    less its radius, between two walls); robot 1 drives up to the face x = 4 at y = 2 and
    back (closest 0.5 m less its radius at row 5, beside one wall)."""
    x = np.linspace(0.0, 10.0, 11)
    robot0 = np.stack([x, np.full_like(x, 4.3)], axis=1)
    approach = np.concatenate([np.linspace(1.0, 3.5, 6), np.linspace(3.0, 0.5, 5)])
    robot1 = np.stack([approach, np.full_like(approach, 2.0)], axis=1)
    positions = np.stack([robot0, robot1], axis=1)           # (11, 2, 2)
    rows, clearance, between = clearance_moments(positions, 0.1, WALLS, gap=1.5)
    np.testing.assert_allclose(clearance, [0.3 - 0.1, 0.5 - 0.1], atol=1e-12)
    assert between.tolist() == [True, False]
    assert 4 <= rows[0] <= 6 and rows[1] == 5


def test_crowding_counts_neighbours_at_the_row_of_the_minimum():
    positions = np.zeros((2, 4, 2))
    positions[1] = [[0, 0], [0.3, 0], [0, 0.3], [5, 5]]
    positions[0] = [[0, 0], [3, 0], [0, 3], [5, 5]]
    count = crowding(positions, np.array([1, 0, 1, 1]), reach=0.5)
    assert count.tolist() == [2, 0, 2, 0]

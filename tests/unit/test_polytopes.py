"""Obstacle-free regions: the half-planes separate the disc from every nearby obstacle."""

from __future__ import annotations

import numpy as np

from crover_opt.geometry import Polygon, union_signed_distance
from crover_opt.micro.polytopes import obstacle_half_planes


def test_half_planes_keep_the_disc_clear():
    rng = np.random.default_rng(0)
    obstacles = [Polygon.from_vertices([[2, 2], [4, 2], [4, 3], [2, 3]]),
                 Polygon.from_vertices([[5, 0], [6, 1], [5, 2]]),
                 Polygon.from_vertices([[0, 4], [2, 4.5], [1, 6]])]
    radius = 0.2
    robots = rng.uniform(-1, 7, (60, 2))
    robots = robots[union_signed_distance(robots, obstacles) > radius]
    planes = obstacle_half_planes(robots, radius, obstacles, reach=3.0)
    for i, p in enumerate(robots):
        normal, offset = planes.for_robot(i)
        assert np.all(normal @ p <= offset + 1e-12)          # the robot itself is inside
        # Points of the region: samples around the robot that satisfy every half-plane.
        samples = p + rng.uniform(-2.5, 2.5, (4000, 2))
        inside = np.all(samples @ normal.T <= offset, axis=1)
        for o in obstacles:
            if o.signed_distance(p[None])[0][0] <= 3.0:       # an obstacle the robot sees
                assert np.all(o.signed_distance(samples[inside])[0] >= radius - 1e-9)


def test_reach_limits_the_obstacles_considered():
    obstacle = [Polygon.from_vertices([[10, 0], [11, 0], [11, 1]])]
    planes = obstacle_half_planes([[0.0, 0.0], [9.5, 0.2]], 0.1, obstacle, reach=2.0)
    assert list(planes.owner) == [1]


def test_workspace_rows_keep_the_disc_in_the_box():
    """With every edge in reach, a centre satisfies the rows exactly when its disc lies in
    the box (brute force on random centres, inside and outside)."""
    from crover_opt.micro.polytopes import workspace_half_planes

    bounds, radius = (0.0, 10.0, -2.0, 5.0), 0.3
    rng = np.random.default_rng(1)
    p = rng.uniform([-1, -3], [11, 6], (4000, 2))
    planes = workspace_half_planes(p, radius, bounds, reach=np.inf)
    assert np.bincount(planes.owner, minlength=len(p)).min() == 4
    ok = np.ones(len(p), bool)
    np.logical_and.at(ok, planes.owner, planes.normal[:, 0] * p[planes.owner, 0]
                      + planes.normal[:, 1] * p[planes.owner, 1] <= planes.offset)
    disc_in = ((p[:, 0] - radius >= 0) & (p[:, 0] + radius <= 10)
               & (p[:, 1] - radius >= -2) & (p[:, 1] + radius <= 5))
    np.testing.assert_array_equal(ok, disc_in)


def test_workspace_rows_only_for_edges_in_reach():
    from crover_opt.micro.polytopes import workspace_half_planes

    p = [[5.0, 5.0], [0.5, 5.0], [9.6, 0.3]]     # far from every edge; left; corner
    planes = workspace_half_planes(p, 0.1, (0, 10, 0, 10), reach=1.0)
    assert sorted(planes.owner.tolist()) == [1, 2, 2]
    np.testing.assert_array_equal(planes.for_robot(1)[0], [[-1.0, 0.0]])
    np.testing.assert_allclose(planes.for_robot(1)[1], [-0.1])       # -x <= -(0 + r)
    normal, offset = planes.for_robot(2)
    assert {tuple(n) for n in normal} == {(1.0, 0.0), (0.0, -1.0)}
    np.testing.assert_allclose(sorted(offset), [-0.1, 9.9])

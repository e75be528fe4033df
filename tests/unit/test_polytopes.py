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

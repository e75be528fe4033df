"""Obstacle-free convex regions around each robot (after Alonso-Mora et al.), section IV-C.

For every robot and every convex obstacle within ``reach``, the separating half-plane at the
obstacle's closest point ``o*``, with the outward normal ``n`` of eq. (4), shifted by the
robot's radius:

    n . p >= n . o* + radius        (written  -n . p <= -(n . o* + radius)).

A convex obstacle lies entirely on the far side of its supporting line at ``o*``, so any
centre ``p`` satisfying all of a robot's half-planes keeps the disc clear of those
obstacles.  The DMPC imposes them on the predicted positions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import signed_distances

__all__ = ["ObstaclePlanes", "obstacle_half_planes"]


@dataclass(frozen=True)
class ObstaclePlanes:
    """Position constraints ``normal[k] . p <= offset[k]`` of robot ``owner[k]``."""

    owner: np.ndarray
    normal: np.ndarray
    offset: np.ndarray

    def for_robot(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        mask = self.owner == i
        return self.normal[mask], self.offset[mask]


def obstacle_half_planes(positions, radius: float, obstacles, reach: float) -> ObstaclePlanes:
    """Separating half-planes of every (robot, convex obstacle) pair closer than ``reach``.

    Parameters
    ----------
    positions : (N, 2) robot centres, metres
    radius : robot radius, metres
    obstacles : convex Polygons (decompose non-convex obstacles first)
    reach : obstacles farther than this (signed distance of the centre) are ignored
    """
    p = np.atleast_2d(np.asarray(positions, dtype=float))
    if not obstacles:
        return ObstaclePlanes(np.zeros(0, dtype=int), np.zeros((0, 2)), np.zeros(0))
    sd, normal = signed_distances(p, obstacles)          # (N_o, N), (N_o, N, 2)
    obs_idx, robot = np.nonzero(sd <= reach)
    n = normal[obs_idx, robot]
    closest = p[robot] - sd[obs_idx, robot][:, None] * n  # o* = p - sd n   (eq. 4)
    offset = -(np.einsum("ij,ij->i", n, closest) + radius)
    return ObstaclePlanes(owner=robot, normal=-n, offset=offset)

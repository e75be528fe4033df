"""Obstacle-free convex regions around each robot (after Alonso-Mora et al.), section IV-C.

For every robot and every convex obstacle within ``reach``, the separating half-plane at the
obstacle's closest point ``o*``, with the outward normal ``n`` of eq. (4), shifted by the
robot's radius:

    n . p >= n . o* + radius        (written  -n . p <= -(n . o* + radius)).

A convex obstacle lies entirely on the far side of its supporting line at ``o*``, so any
centre ``p`` satisfying all of a robot's half-planes keeps the disc clear of those
obstacles.  The DMPC imposes them on the predicted positions.

The workspace ``W`` bounds the robots too (section III: the obstacles lie in ``W``, and the
robots move in it): :func:`workspace_half_planes` gives the rows that keep a disc inside
``W``'s box, ``x_min + radius <= x <= x_max - radius`` and the same in y, for the edges
within ``reach``.  They join the obstacle rows (``SwarmController(workspace=...)``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import signed_distances

__all__ = ["ObstaclePlanes", "obstacle_half_planes", "workspace_half_planes", "joined"]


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


def workspace_half_planes(positions, radius: float, bounds, reach: float) -> ObstaclePlanes:
    """The rows ``n . p <= b`` that keep each robot's disc inside the box ``bounds``
    (xmin, xmax, ymin, ymax), one per edge within ``reach`` of the centre, as
    :func:`obstacle_half_planes` keeps an obstacle's (an edge farther than that cannot be
    met in one solve); a centre already beyond an edge keeps that edge's row."""
    p = np.atleast_2d(np.asarray(positions, dtype=float))
    xmin, xmax, ymin, ymax = (float(v) for v in bounds)
    # Outward normals of the four edges and each edge's bound on n . p.
    normals = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])
    limits = np.array([-(xmin + radius), xmax - radius, -(ymin + radius), ymax - radius])
    distance = limits[None, :] - p @ normals.T + radius       # (N, 4): centre to each edge
    robot, edge = np.nonzero(distance <= reach)
    return ObstaclePlanes(owner=robot, normal=normals[edge], offset=limits[edge])


def joined(*planes: ObstaclePlanes) -> ObstaclePlanes:
    """The rows of several :class:`ObstaclePlanes`, in the order given."""
    return ObstaclePlanes(np.concatenate([q.owner for q in planes]),
                          np.concatenate([q.normal for q in planes]),
                          np.concatenate([q.offset for q in planes]))

"""The run metrics of INTERFACE.md section 4, computed from recorded trajectories alone.

Every function takes the positions ``(T + 1, N, 2)`` as written to ``trajectories.npz``, so
anyone can recompute ``metrics.json`` from the file (the tests do, with a brute-force
reference).  The paper's definitions (section VII-A):

* ``D_mean_m``: mean over robots of the path length ``sum_t |x_i(t) - x_i(t - 1)|``;
* ``min_dij_m``: min over time and pairs of ``|x_i - x_j| - 2 r`` (negative: contact);
* ``min_dio_m``: min over time, robots and obstacles of ``sd(x_i, O_l) - r`` (eq. 3);
* ``E_mean``: eq. (30) with eta = 1, ``(1 / 2N) sum_i sum_t (|x_i(t) - x_i(t - 1)| / dt)^2``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..geometry import signed_distances

__all__ = ["path_lengths", "min_pair_clearance", "pair_clearance_per_step",
           "obstacle_clearance_per_robot", "energy", "arrived", "trajectory_metrics"]


def path_lengths(positions) -> np.ndarray:
    """Each robot's path length, ``(N,)`` metres."""
    x = np.asarray(positions, dtype=float)
    return np.linalg.norm(np.diff(x, axis=0), axis=2).sum(axis=0)


def pair_clearance_per_step(positions, radius: float) -> np.ndarray:
    """Per controller step, the smallest ``|x_i - x_j| - 2 r`` over pairs, ``(T + 1,)``.

    The nearest neighbour of every robot by a k-d tree: O(N log N) per step.  With one
    robot there is no pair and the clearance is ``+inf``.
    """
    x = np.asarray(positions, dtype=float)
    if x.shape[1] < 2:
        return np.full(len(x), np.inf)
    out = np.empty(len(x))
    for t, frame in enumerate(x):
        dist, _ = cKDTree(frame).query(frame, k=2)
        out[t] = dist[:, 1].min() - 2 * radius
    return out


def min_pair_clearance(positions, radius: float) -> float:
    """``min_dij_m``: min over time and pairs of centre distance minus ``2 r``."""
    return float(pair_clearance_per_step(positions, radius).min())


def obstacle_clearance_per_robot(positions, radius: float, obstacles,
                                 chunk: int = 200_000) -> np.ndarray:
    """Each robot's smallest ``sd(x_i(t), O_l) - r`` over time and obstacles, ``(N,)``.

    ``obstacles`` are the map's polygons (convex or not; the signed distance is exact for
    any simple polygon).  With no obstacles it is ``+inf``.
    """
    x = np.asarray(positions, dtype=float)
    n_t, n = x.shape[:2]
    if not obstacles:
        return np.full(n, np.inf)
    flat = x.reshape(-1, 2)
    best = np.full(len(flat), np.inf)
    for start in range(0, len(flat), chunk):
        sd, _ = signed_distances(flat[start:start + chunk], obstacles)
        best[start:start + chunk] = sd.min(axis=0)
    return best.reshape(n_t, n).min(axis=0) - radius


def energy(positions, dt: float) -> float:
    """``E_mean``: eq. (30) with eta = 1 on the recorded steps."""
    x = np.asarray(positions, dtype=float)
    speed_sq = np.sum(np.diff(x, axis=0) ** 2, axis=2) / dt**2
    return float(speed_sq.sum() / (2 * x.shape[1]))


def arrived(points, target, reach_mahalanobis: float) -> np.ndarray:
    """Robots whose Mahalanobis distance to some target component is at most ``reach``."""
    return target.mahalanobis(np.atleast_2d(points)).min(axis=1) <= reach_mahalanobis


def trajectory_metrics(positions, dt: float, radius: float, obstacles, target,
                       reach_mahalanobis: float) -> dict:
    """The trajectory part of ``metrics.json`` (the keys INTERFACE.md section 4 defines)."""
    x = np.asarray(positions, dtype=float)
    min_dij = min_pair_clearance(x, radius)
    min_dio = float(obstacle_clearance_per_robot(x, radius, obstacles).min())
    return {
        "reached_fraction": float(arrived(x[-1], target, reach_mahalanobis).mean()),
        "D_mean_m": float(path_lengths(x).mean()),
        "min_dij_m": _finite_or_none(min_dij),
        "min_dio_m": _finite_or_none(min_dio),
        "E_mean": energy(x, dt),
    }


def _finite_or_none(value: float):
    """JSON has no infinity: a clearance with nothing to measure against is ``null``."""
    return float(value) if np.isfinite(value) else None

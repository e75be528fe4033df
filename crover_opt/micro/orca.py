"""Optimal Reciprocal Collision Avoidance (van den Berg, Guy, Lin, Manocha 2011).

For robot A and a neighbour B, ORCA_A|B is the half-plane of A's velocities that, with B
taking the other half of the responsibility (the reciprocal share 1/2), keeps them apart for
the time horizon ``tau``.  The half-planes are returned in normal form ``n . v <= b`` (unit
``n``), the form the DMPC's linear constraints take; :func:`orca_velocity` picks the
velocity closest to a preferred one by the paper's incremental 2-D linear programs (and, if
the half-planes leave nothing, the velocity that violates them least).

The construction follows the reference implementation RVO2 (``Agent::computeNewVelocity``)
line for line, compiled over all (robot, neighbour) pairs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from scipy.spatial import cKDTree

__all__ = ["HalfPlanes", "orca_half_planes", "orca_velocity", "neighbour_pairs",
           "pairs_within", "simulate_holonomic"]

_EPS = 1e-9


@dataclass(frozen=True)
class HalfPlanes:
    """Half-planes ``normal[k] . v <= offset[k]`` belonging to robot ``owner[k]``.

    ``point`` and ``direction`` are the RVO2 line form (the permitted side is to the left
    of ``direction`` through ``point``).
    """

    owner: np.ndarray
    normal: np.ndarray
    offset: np.ndarray
    point: np.ndarray
    direction: np.ndarray

    def for_robot(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        mask = self.owner == i
        return self.point[mask], self.direction[mask]


def neighbour_pairs(positions: np.ndarray, radius: float, max_neighbours: int | None = None,
                    *, tree: cKDTree | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Ordered pairs ``(i, j)``, ``i != j``, within ``radius`` (k-d tree, O(N) for bounded
    density); with ``max_neighbours`` only each robot's nearest ones (RVO2's
    ``maxNeighbors``: far robots in a crowd add constraints that mostly make the linear
    programs infeasible).  ``tree``: a k-d tree of ``positions`` already built."""
    tree = cKDTree(positions) if tree is None else tree
    if max_neighbours is not None:
        k = min(max_neighbours + 1, len(positions))
        dist, idx = tree.query(positions, k=k, distance_upper_bound=radius)
        # k = 1 (a single robot) gives 1-D answers
        dist, idx = dist.reshape(len(positions), k), idx.reshape(len(positions), k)
        i = np.repeat(np.arange(len(positions)), k).reshape(len(positions), k)
        keep = np.isfinite(dist) & (idx != i)
        return i[keep], idx[keep]
    pairs = tree.query_pairs(radius, output_type="ndarray")
    if len(pairs) == 0:
        empty = np.zeros(0, dtype=int)
        return empty, empty
    return (np.concatenate([pairs[:, 0], pairs[:, 1]]),
            np.concatenate([pairs[:, 1], pairs[:, 0]]))


def pairs_within(positions: np.ndarray, pairs: tuple[np.ndarray, np.ndarray], radius: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The pairs of ``pairs`` (from :func:`neighbour_pairs` at a radius at least
    ``radius``) whose robots are within ``radius``: the same set as
    ``neighbour_pairs(positions, radius)``, without a second search."""
    i, j = pairs
    gap = positions[j] - positions[i]
    keep = np.einsum("ij,ij->i", gap, gap) <= radius * radius
    return i[keep], j[keep]


def orca_half_planes(positions, velocities, radii, *, tau: float, dt: float,
                     pairs: tuple[np.ndarray, np.ndarray]) -> HalfPlanes:
    """ORCA half-planes of every ordered neighbour pair (RVO2's construction, vectorised).

    Parameters
    ----------
    positions, velocities : (N, 2) arrays, metres and metres per second
    radii : (N,) array or float, metres
    tau : time horizon, seconds
    dt : time step, seconds (used when two robots already overlap)
    pairs : ``(i, j)`` index arrays, see :func:`neighbour_pairs`
    """
    p = np.ascontiguousarray(positions, dtype=float)
    v = np.ascontiguousarray(velocities, dtype=float)
    r = np.ascontiguousarray(np.broadcast_to(np.asarray(radii, dtype=float), (len(p),)))
    i, j = (np.ascontiguousarray(k, dtype=np.int64) for k in pairs)
    normal, offset, point, direction = _orca_lines(p, v, r, i, j, 1.0 / tau, 1.0 / dt)
    return HalfPlanes(owner=i.copy(), normal=normal, offset=offset, point=point,
                      direction=direction)


@numba.njit(cache=True)
def _orca_lines(p, v, r, first, second, inv_tau, inv_dt):
    """RVO2's ORCA line of every pair ``(first[k], second[k])`` (``Agent::
    computeNewVelocity``), as ``normal . v <= offset`` and as RVO2's (point, direction)."""
    m = len(first)
    normal = np.empty((m, 2))
    offset = np.empty(m)
    point = np.empty((m, 2))
    direction = np.empty((m, 2))
    for k in range(m):
        i, j = first[k], second[k]
        rx, ry = p[j, 0] - p[i, 0], p[j, 1] - p[i, 1]
        vx, vy = v[i, 0] - v[j, 0], v[i, 1] - v[j, 1]
        dist_sq = rx * rx + ry * ry
        comb = r[i] + r[j]
        comb_sq = comb * comb
        if dist_sq > comb_sq:
            # no collision yet: the truncated velocity obstacle of horizon tau
            wx, wy = vx - inv_tau * rx, vy - inv_tau * ry
            w_len_sq = wx * wx + wy * wy
            dot1 = wx * rx + wy * ry
            if dot1 < 0.0 and dot1 * dot1 > comb_sq * w_len_sq:    # the cut-off circle
                w_len = math.sqrt(max(w_len_sq, _EPS * _EPS))
                ux, uy = wx / w_len, wy / w_len
                dx, dy = uy, -ux
                scale = comb * inv_tau - w_len
                ux, uy = scale * ux, scale * uy
            else:                                                  # a leg of the cone
                leg = math.sqrt(max(dist_sq - comb_sq, 0.0))
                ds = dist_sq if dist_sq > 0.0 else 1.0
                if rx * wy - ry * wx > 0.0:
                    dx, dy = (rx * leg - ry * comb) / ds, (rx * comb + ry * leg) / ds
                else:
                    dx, dy = -(rx * leg + ry * comb) / ds, -(-rx * comb + ry * leg) / ds
                dot2 = vx * dx + vy * dy
                ux, uy = dot2 * dx - vx, dot2 * dy - vy
        else:
            # already overlapping: the velocity obstacle of one time step
            wx, wy = vx - inv_dt * rx, vy - inv_dt * ry
            w_len = max(math.sqrt(wx * wx + wy * wy), _EPS)
            ux, uy = wx / w_len, wy / w_len
            dx, dy = uy, -ux
            scale = comb * inv_dt - w_len
            ux, uy = scale * ux, scale * uy
        px, py = v[i, 0] + 0.5 * ux, v[i, 1] + 0.5 * uy   # the reciprocal share: half each
        # det(d, point - x) <= 0  <=>  (d_y, -d_x) . x <= (d_y, -d_x) . point
        normal[k, 0], normal[k, 1] = dy, -dx
        offset[k] = dy * px - dx * py
        point[k, 0], point[k, 1] = px, py
        direction[k, 0], direction[k, 1] = dx, dy
    return normal, offset, point, direction


# ---------------------------------------------------------------- 2-D linear programs

def _det(a, b) -> float:
    return a[0] * b[1] - a[1] * b[0]


def _lp1(points, dirs, k, radius, opt_velocity, direction_opt, result):
    """RVO2 linearProgram1: the best point of line k within the speed circle and lines < k."""
    dot = points[k] @ dirs[k]
    disc = dot * dot + radius * radius - points[k] @ points[k]
    if disc < 0.0:
        return False, result
    sq = np.sqrt(disc)
    t_left, t_right = -dot - sq, -dot + sq
    for m in range(k):
        denom = _det(dirs[k], dirs[m])
        numer = _det(dirs[m], points[k] - points[m])
        if abs(denom) <= _EPS:
            if numer < 0.0:
                return False, result
            continue
        t = numer / denom
        if denom >= 0.0:
            t_right = min(t_right, t)
        else:
            t_left = max(t_left, t)
        if t_left > t_right:
            return False, result
    if direction_opt:
        t = t_right if opt_velocity @ dirs[k] > 0.0 else t_left
    else:
        t = dirs[k] @ (opt_velocity - points[k])
        t = min(max(t, t_left), t_right)
    return True, points[k] + t * dirs[k]


def _lp2(points, dirs, radius, opt_velocity, direction_opt):
    """RVO2 linearProgram2; returns (index of the first failed line or len, result)."""
    if direction_opt:
        result = opt_velocity * radius
    elif opt_velocity @ opt_velocity > radius * radius:
        result = opt_velocity / np.linalg.norm(opt_velocity) * radius
    else:
        result = opt_velocity.copy()
    for k in range(len(points)):
        if _det(dirs[k], points[k] - result) > 0.0:
            temp = result
            ok, result = _lp1(points, dirs, k, radius, opt_velocity, direction_opt, result)
            if not ok:
                return k, temp
    return len(points), result


def _lp3(points, dirs, begin, radius, result):
    """RVO2 linearProgram3: minimise the largest violation when no velocity satisfies all."""
    distance = 0.0
    for k in range(begin, len(points)):
        if _det(dirs[k], points[k] - result) > distance:
            proj_points, proj_dirs = [], []
            for m in range(k):
                determinant = _det(dirs[k], dirs[m])
                if abs(determinant) <= _EPS:
                    if dirs[k] @ dirs[m] > 0.0:
                        continue
                    point = 0.5 * (points[k] + points[m])
                else:
                    point = points[k] + (_det(dirs[m], points[k] - points[m]) / determinant) \
                        * dirs[k]
                d = dirs[m] - dirs[k]
                d = d / max(np.linalg.norm(d), _EPS)
                proj_points.append(point)
                proj_dirs.append(d)
            temp = result
            n = len(proj_points)
            pp = np.array(proj_points).reshape(n, 2)
            pd = np.array(proj_dirs).reshape(n, 2)
            fail, result = _lp2(pp, pd, radius, np.array([-dirs[k][1], dirs[k][0]]), True)
            if fail < n:
                result = temp  # should not happen in exact arithmetic
            distance = _det(dirs[k], points[k] - result)
    return result


def orca_velocity(points: np.ndarray, directions: np.ndarray, preferred: np.ndarray,
                  v_max: float) -> tuple[np.ndarray, bool]:
    """The velocity nearest ``preferred`` within ``|v| <= v_max`` and every half-plane.

    Returns ``(velocity, feasible)``; when no velocity satisfies every half-plane the one
    that minimises the largest violation is returned with ``feasible = False`` (RVO2).
    """
    pref = np.asarray(preferred, dtype=float)
    if len(points) == 0:
        n = np.linalg.norm(pref)
        return (pref if n <= v_max else pref / n * v_max), True
    fail, result = _lp2(points, directions, v_max, pref, False)
    if fail < len(points):
        return _lp3(points, directions, fail, v_max, result), False
    return result, True


def simulate_holonomic(start, goals, *, radius: float, v_max: float, dt: float = 0.1,
                       tau: float = 2.0, steps: int = 1000, neighbour_radius: float | None = None,
                       tol: float = 1e-3, perturbation: float = 1e-2, seed: int = 0,
                       max_neighbours: int | None = 10) -> tuple[np.ndarray, int]:
    """Holonomic robots driven by ORCA toward their goals (the ORCA papers' test setting).

    The preferred velocities get a small random perturbation (``perturbation`` m/s, as in
    RVO2's examples): in a perfectly symmetric head-on meeting ORCA's answer is to stop.

    Returns the positions ``(T + 1, N, 2)`` and the number of robot-steps whose linear
    program was infeasible.
    """
    rng = np.random.default_rng(seed)
    p = np.array(start, dtype=float)
    goals = np.asarray(goals, dtype=float)
    v = np.zeros_like(p)
    n = len(p)
    reach = neighbour_radius if neighbour_radius is not None else 2 * radius + 2 * v_max * tau
    history = [p.copy()]
    infeasible = 0
    for _ in range(steps):
        to_goal = goals - p
        dist = np.linalg.norm(to_goal, axis=1)
        if np.all(dist < tol):
            break
        speed = np.minimum(v_max, dist / dt)
        pref = np.where(dist[:, None] > 0, to_goal / np.maximum(dist, 1e-12)[:, None], 0.0) \
            * speed[:, None]
        angle = rng.uniform(0, 2 * np.pi, n)
        pref = pref + perturbation * rng.uniform(0, 1, n)[:, None] * np.c_[np.cos(angle),
                                                                          np.sin(angle)]
        planes = orca_half_planes(p, v, radius, tau=tau, dt=dt,
                                  pairs=neighbour_pairs(p, reach, max_neighbours))
        new_v = np.empty_like(v)
        order = np.argsort(planes.owner, kind="stable")
        owners = planes.owner[order]
        starts = np.searchsorted(owners, np.arange(n))
        ends = np.searchsorted(owners, np.arange(n), side="right")
        for i in range(n):
            sel = order[starts[i]:ends[i]]
            new_v[i], ok = orca_velocity(planes.point[sel], planes.direction[sel], pref[i],
                                         v_max)
            infeasible += not ok
        v = new_v
        p = p + v * dt
        history.append(p.copy())
    return np.array(history), infeasible

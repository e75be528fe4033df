"""Optimal Reciprocal Collision Avoidance (van den Berg, Guy, Lin, Manocha 2011).

For robot A and a neighbour B, ORCA_A|B is the half-plane of A's velocities that, with B
taking the other half of the responsibility (the reciprocal share 1/2), keeps them apart for
the time horizon ``tau``.  The half-planes are returned in normal form ``n . v <= b`` (unit
``n``), the form the DMPC's linear constraints take; :func:`orca_velocity` picks the
velocity closest to a preferred one by the paper's incremental 2-D linear programs (and, if
the half-planes leave nothing, the velocity that violates them least).

The construction follows the reference implementation RVO2 (``Agent::computeNewVelocity``)
line for line, vectorised over all (robot, neighbour) pairs.
"""

from __future__ import annotations

from dataclasses import dataclass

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
    p = np.asarray(positions, dtype=float)
    v = np.asarray(velocities, dtype=float)
    r = np.broadcast_to(np.asarray(radii, dtype=float), (len(p),))
    i, j = pairs
    rel_pos = p[j] - p[i]
    rel_vel = v[i] - v[j]
    dist_sq = np.einsum("ij,ij->i", rel_pos, rel_pos)
    comb = r[i] + r[j]
    comb_sq = comb**2
    inv_tau = 1.0 / tau

    direction = np.zeros_like(rel_pos)
    u = np.zeros_like(rel_pos)

    apart = dist_sq > comb_sq
    # --- no collision yet: the truncated velocity obstacle of horizon tau.
    w = rel_vel - inv_tau * rel_pos
    w_len_sq = np.einsum("ij,ij->i", w, w)
    dot1 = np.einsum("ij,ij->i", w, rel_pos)
    cutoff = apart & (dot1 < 0) & (dot1**2 > comb_sq * w_len_sq)
    w_len = np.sqrt(np.maximum(w_len_sq, _EPS**2))
    unit_w = w / w_len[:, None]
    direction[cutoff] = np.c_[unit_w[cutoff, 1], -unit_w[cutoff, 0]]
    u[cutoff] = ((comb[cutoff] * inv_tau - w_len[cutoff])[:, None]) * unit_w[cutoff]

    legs = apart & ~cutoff
    leg = np.sqrt(np.maximum(dist_sq - comb_sq, 0.0))
    left = legs & (rel_pos[:, 0] * w[:, 1] - rel_pos[:, 1] * w[:, 0] > 0)
    right = legs & ~left
    rx, ry = rel_pos[:, 0], rel_pos[:, 1]
    ds = np.where(dist_sq > 0, dist_sq, 1.0)
    direction[left] = (np.c_[rx * leg - ry * comb, rx * comb + ry * leg] / ds[:, None])[left]
    direction[right] = (-np.c_[rx * leg + ry * comb, -rx * comb + ry * leg] / ds[:, None])[right]
    dot2 = np.einsum("ij,ij->i", rel_vel, direction)
    u[legs] = (dot2[:, None] * direction - rel_vel)[legs]

    # --- already overlapping: the velocity obstacle of one time step.
    hit = ~apart
    if np.any(hit):
        inv_dt = 1.0 / dt
        w_hit = rel_vel[hit] - inv_dt * rel_pos[hit]
        w_hit_len = np.maximum(np.linalg.norm(w_hit, axis=1), _EPS)
        unit = w_hit / w_hit_len[:, None]
        direction[hit] = np.c_[unit[:, 1], -unit[:, 0]]
        u[hit] = ((comb[hit] * inv_dt - w_hit_len)[:, None]) * unit

    point = v[i] + 0.5 * u  # the reciprocal share: each robot takes half
    # det(d, point - x) <= 0  <=>  (d_y, -d_x) . x <= (d_y, -d_x) . point
    normal = np.c_[direction[:, 1], -direction[:, 0]]
    offset = np.einsum("ij,ij->i", normal, point)
    return HalfPlanes(owner=i.copy(), normal=normal, offset=offset, point=point,
                      direction=direction)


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

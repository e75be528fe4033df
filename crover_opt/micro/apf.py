"""Artificial potential field waypoints, eq. (11) (section IV-C.1).

``x_ref(s + 1) = x_ref(s) - psi * grad U(s)``, ``U = U_att + U_rep``:

* ``U_att`` is the integrated squared error between a Gaussian kernel density estimate of
  the robots (bandwidth ``h``) and the target mixture ``G`` of the step.  With
  ``int N(x; a, A) N(x; b, B) dx = N(a; b, A + B)`` it has the closed form

      ISE = (1/N^2) sum_ik N(x_i; x_k, 2 h^2 I)
            - (2/N) sum_ij w_j N(x_i; mu_j, Sigma_j + h^2 I) + int G^2,

  and its gradient in each robot's position is analytic.  Kernel pairs farther apart than
  ``cutoff`` bandwidths are dropped (k-d tree), so a step costs O(N) at bounded density.
  We scale it by N (``U_att = N * ISE``) so that the step size does not depend on N.
* ``U_rep`` sums ``k (1/d - 1/d0)^2`` over robot-robot clearances
  ``d = |x_i - x_k| - 2r`` and robot-obstacle clearances ``d = sd - r`` below ``d0``
  (Khatib's potential: inversely proportional to the distance, zero beyond ``d0``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from scipy.spatial import cKDTree

from ..geometry import signed_distances
from ..gmm import GaussianMixture, sqrtm_psd

__all__ = ["APFConfig", "attractive_potential", "attractive_gradient", "repulsive_potential",
           "repulsive_gradient", "apf_waypoints", "transport_targets", "quota_assignment"]


@dataclass(frozen=True)
class APFConfig:
    """Settings of the potential field; lengths in metres."""

    bandwidth: float = 1.0          # KDE bandwidth h
    cutoff: float = 5.0             # kernel pairs beyond cutoff * sqrt(2) h are dropped
    step: float = 0.5               # psi of eq. (11), relative (see apf_waypoints)
    max_step: float = 0.5           # longest waypoint move per APF iteration
    repulsion: float = 1e-3         # k of the robot-robot term
    obstacle_repulsion: float = 1e-3  # k of the robot-obstacle term
    influence: float = 0.25         # d0: clearance beyond which repulsion vanishes


def _gauss(diff: np.ndarray, var: float) -> np.ndarray:
    """Isotropic 2-D normal density of offsets ``diff`` (..., 2) with variance ``var``."""
    return np.exp(-0.5 * np.sum(diff * diff, axis=-1) / var) / (2 * np.pi * var)


def _kde_pairs(x: np.ndarray, h: float, cutoff: float, tree=None):
    reach = cutoff * np.sqrt(2.0) * h
    pairs = (cKDTree(x) if tree is None else tree).query_pairs(reach, output_type="ndarray")
    return pairs


def attractive_potential(positions, gmm: GaussianMixture, h: float,
                         cutoff: float = np.inf) -> float:
    """``N * ISE(KDE of positions, gmm)`` in closed form (the constant ``int G^2`` included)."""
    x = np.atleast_2d(np.asarray(positions, dtype=float))
    n = len(x)
    var = 2 * h * h
    self_term = n * _gauss(np.zeros(2), var)
    if np.isfinite(cutoff):
        pairs = _kde_pairs(x, h, cutoff)
        cross = 2 * _gauss(x[pairs[:, 0]] - x[pairs[:, 1]], var).sum() if len(pairs) else 0.0
    else:
        d = x[:, None, :] - x[None, :, :]
        cross = _gauss(d, var).sum() - self_term
    kde_sq = (self_term + cross) / n**2
    s = gmm.covariances + h * h * np.eye(2)
    kde_g = _mixture_density(x, gmm.weights, gmm.means, s).sum() / n
    g_sq = 0.0
    for wa, ma, ca in zip(gmm.weights, gmm.means, gmm.covariances, strict=True):
        g_sq += wa * _mixture_density(ma[None], gmm.weights, gmm.means,
                                      gmm.covariances + ca)[0]
    return float(n * (kde_sq - 2 * kde_g + g_sq))


def _mixture_density(x, weights, means, covs) -> np.ndarray:
    inv = np.linalg.inv(covs)
    det = np.linalg.det(covs)
    diff = x[:, None, :] - means[None, :, :]
    maha = np.einsum("nki,kij,nkj->nk", diff, inv, diff)
    return (np.exp(-0.5 * maha) / (2 * np.pi * np.sqrt(det))) @ weights


def attractive_gradient(positions, gmm: GaussianMixture, h: float,
                        cutoff: float = 5.0, *, tree=None) -> np.ndarray:
    """Gradient of :func:`attractive_potential` in every robot's position, ``(N, 2)``
    (``tree``: a ``cKDTree`` of the positions, if one is at hand)."""
    x = np.atleast_2d(np.asarray(positions, dtype=float))
    n = len(x)
    var = 2 * h * h
    grad = np.zeros_like(x)
    # d/dx_i of (1/N) sum_ik N(x_i - x_k; 0, 2h^2 I): each unordered pair appears twice.
    if np.isfinite(cutoff):
        pairs = _kde_pairs(x, h, cutoff, tree)
    else:
        ii, kk = np.triu_indices(n, 1)
        pairs = np.c_[ii, kk]
    if len(pairs):
        # The numpy expressions of _gauss and np.add.at, compiled (the crowd's millions of
        # pairs): the same operations in the same order, np.exp kept (numpy's own exp).
        pairs = np.ascontiguousarray(pairs, dtype=np.int64)
        diff, arg = _pair_offsets(x, pairs, var)
        _add_pair_gradient(grad, pairs, diff, np.exp(arg), var, 2 * np.pi * var, n)
    # d/dx_i of -2 sum_ij w_j N(x_i; mu_j, S_j), S_j = Sigma_j + h^2 I.
    s = gmm.covariances + h * h * np.eye(2)
    inv = np.linalg.inv(s)
    det = np.linalg.det(s)
    diff = x[:, None, :] - gmm.means[None, :, :]
    maha = np.einsum("nki,kij,nkj->nk", diff, inv, diff)
    dens = gmm.weights * np.exp(-0.5 * maha) / (2 * np.pi * np.sqrt(det))
    grad += 2 * np.einsum("nk,kij,nkj->ni", dens, inv, diff)
    return grad


@numba.njit(cache=True)
def _pair_offsets(x, pairs, var):
    """``diff = x[i] - x[k]`` per pair and ``-0.5 |diff|^2 / var``, as :func:`_gauss`
    computes them."""
    p = len(pairs)
    diff = np.empty((p, 2))
    arg = np.empty(p)
    for a in range(p):
        d0 = x[pairs[a, 0], 0] - x[pairs[a, 1], 0]
        d1 = x[pairs[a, 0], 1] - x[pairs[a, 1], 1]
        diff[a, 0], diff[a, 1] = d0, d1
        arg[a] = -0.5 * (d0 * d0 + d1 * d1) / var
    return diff, arg


@numba.njit(cache=True)
def _add_pair_gradient(grad, pairs, diff, expo, var, norm, n):
    """``np.add.at(grad, i, -2 g / n)`` then ``np.add.at(grad, k, 2 g / n)`` with
    ``g = (exp / norm / var) diff``: every pair's term in numpy's order (``-2 g / n`` is
    ``-(2 g / n)`` exactly, so each term is computed once)."""
    p = len(pairs)
    term = np.empty((p, 2))
    for a in range(p):
        w = expo[a] / norm / var
        t0 = 2 * (w * diff[a, 0]) / n
        t1 = 2 * (w * diff[a, 1]) / n
        term[a, 0], term[a, 1] = t0, t1
        i = pairs[a, 0]
        grad[i, 0] += -t0
        grad[i, 1] += -t1
    for a in range(p):
        k = pairs[a, 1]
        grad[k, 0] += term[a, 0]
        grad[k, 1] += term[a, 1]


def _repulsion_terms(clearance: np.ndarray, k: float, d0: float):
    """Value and derivative (in the clearance) of ``k (1/d - 1/d0)^2`` for ``d < d0``."""
    d = np.maximum(clearance, 1e-3 * d0)  # a contact is the steepest allowed push, not inf
    active = clearance < d0
    value = np.where(active, k * (1 / d - 1 / d0) ** 2, 0.0)
    slope = np.where(active, -2 * k * (1 / d - 1 / d0) / d**2, 0.0)
    return value, slope


def repulsive_potential(positions, radius: float, obstacles, cfg: APFConfig) -> float:
    x = np.atleast_2d(np.asarray(positions, dtype=float))
    total = 0.0
    pairs = cKDTree(x).query_pairs(2 * radius + cfg.influence, output_type="ndarray")
    if len(pairs):
        dist = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1)
        total += _repulsion_terms(dist - 2 * radius, cfg.repulsion, cfg.influence)[0].sum()
    if obstacles:
        sd, _ = signed_distances(x, obstacles)
        total += _repulsion_terms(sd - radius, cfg.obstacle_repulsion, cfg.influence)[0].sum()
    return float(total)


def repulsive_gradient(positions, radius: float, obstacles, cfg: APFConfig, *,
                       tree=None) -> np.ndarray:
    """Gradient of :func:`repulsive_potential`, ``(N, 2)``; O(N) with the k-d tree
    (``tree``: a ``cKDTree`` of the positions, if one is at hand)."""
    x = np.atleast_2d(np.asarray(positions, dtype=float))
    grad = np.zeros_like(x)
    tree = cKDTree(x) if tree is None else tree
    pairs = tree.query_pairs(2 * radius + cfg.influence, output_type="ndarray")
    if len(pairs):
        diff = x[pairs[:, 0]] - x[pairs[:, 1]]
        dist = np.maximum(np.linalg.norm(diff, axis=1), 1e-12)
        _, slope = _repulsion_terms(dist - 2 * radius, cfg.repulsion, cfg.influence)
        g = (slope / dist)[:, None] * diff
        np.add.at(grad, pairs[:, 0], g)
        np.add.at(grad, pairs[:, 1], -g)
    if obstacles:
        sd, normal = signed_distances(x, obstacles)  # grad of sd is the normal (eq. 4)
        _, slope = _repulsion_terms(sd - radius, cfg.obstacle_repulsion, cfg.influence)
        grad += np.einsum("ln,lni->ni", slope, normal)
    return grad


def transport_targets(positions, source: GaussianMixture, target: GaussianMixture,
                      coupling: np.ndarray, *, max_offset: float = 2.0,
                      counts: dict | None = None) -> np.ndarray:
    """Where each robot goes when ``source`` is transported to ``target`` by ``coupling``.

    The interpolated GMMs of section IV-A follow the W2 geodesic of each pair ``(i, j)``
    the coupling moves mass along, whose optimal map is affine:
    ``T_ij(x) = mu_j + A_ij (x - mu_i)``, ``A_ij = S_i^-1/2 (S_i^1/2 S_j S_i^1/2)^1/2 S_i^-1/2``.
    A robot belongs to the source component of highest responsibility; the robots of
    component ``i`` are split among its pairs in the proportions ``coupling[i, j]`` (largest
    remainder), by a minimum-cost assignment of squared travel
    (:func:`quota_assignment`), so that each pair gets its share of the swarm.  Offsets beyond
    ``max_offset`` standard deviations of their component are shortened to it: a robot that
    fell behind is led back into its component rather than kept behind.

    ``counts``, if given, has its ``"assignment_fallbacks"`` entry raised by the splits
    :func:`quota_assignment` had to make by its fallback.

    Returns ``(N, 2)`` end points.
    """
    x = np.atleast_2d(np.asarray(positions, dtype=float))
    coupling = np.asarray(coupling, dtype=float)
    resp = source.component_pdfs(x) * source.weights
    member = np.argmax(resp, axis=1)
    out = x.copy()
    for i in range(source.n_components):
        robots = np.nonzero(member == i)[0]
        if len(robots) == 0:
            continue
        row = coupling[i]
        js = np.nonzero(row > 1e-12)[0]
        if len(js) == 0:
            continue
        mi, si = source.means[i], source.covariances[i]
        offset = x[robots] - mi
        maha = np.sqrt(np.einsum("ni,ij,nj->n", offset, np.linalg.inv(si), offset))
        offset *= np.minimum(1.0, max_offset / np.maximum(maha, 1e-12))[:, None]
        r_half = sqrtm_psd(si)
        r_inv = np.linalg.inv(r_half)
        ends = np.empty((len(js), len(robots), 2))
        for a, j in enumerate(js):
            amap = r_inv @ sqrtm_psd(r_half @ target.covariances[j] @ r_half) @ r_inv
            ends[a] = target.means[j] + offset @ amap.T
        if len(js) == 1:
            out[robots] = ends[0]
            continue
        share = row[js] / row[js].sum() * len(robots)
        quota = np.floor(share).astype(int)
        rest = len(robots) - quota.sum()
        quota[np.argsort(-(share - quota), kind="stable")[:rest]] += 1
        travel = np.sum((ends - x[robots][None]) ** 2, axis=2).T            # (robots, pairs)
        pair = quota_assignment(travel, quota, counts=counts)
        out[robots] = ends[pair, np.arange(len(robots))]
    return out


def quota_assignment(cost, quota, *, counts: dict | None = None) -> np.ndarray:
    """The least-cost split of ``n`` robots among ``k`` groups of given sizes: ``group``
    ``(n,)`` minimising ``sum_r cost[r, group[r]]`` with ``quota[a]`` robots in group ``a``
    (``sum(quota) == n``).

    It is the assignment of the robots to ``n`` slots, ``quota[a]`` of them alike per group
    (``linear_sum_assignment`` on the ``n x n`` matrix answers it in O(n^3): 20 s for 3000
    robots), solved as a transportation problem with ``k`` sinks by successive shortest
    paths: robots are added one at a time, each along a least-cost path that may move one
    robot from each full group it passes to the next (Bellman-Ford on the ``k`` groups;
    the cheapest move from group ``a`` to ``b`` is the member of ``a`` first in the order
    of ``cost[:, b] - cost[:, a]``, which does not change as robots come and go). Each
    addition keeps the partial assignment optimal for its group sizes (the Hungarian
    method's invariant), so the result is an exact optimum; O(n k^2 log n + n k^3) time,
    O(n k^2) memory.

    Recovery: should a path not close (a cycle of moves whose gain the rounding tolerance
    misjudges; not met in any real run, forced in ``tests/unit/test_apf.py``), the split
    is made by ``linear_sum_assignment`` on the ``n x n`` slot matrix (the same optimum,
    slower) and ``counts["assignment_fallbacks"]`` is raised by one when ``counts`` is
    given.
    """
    cost = np.ascontiguousarray(cost, dtype=float)
    quota = np.asarray(quota, dtype=np.int64)
    n, k = cost.shape
    if quota.shape != (k,) or quota.min(initial=0) < 0 or quota.sum() != n:
        raise ValueError(f"quota must be {k} non-negative sizes summing to {n}, got {quota}")
    if k == 1:
        return np.zeros(n, dtype=np.int64)
    # order[a, b]: the robots by the cost of a move from a to b; rank its inverse.
    key = cost[:, None, :] - cost[:, :, None]                           # (n, a, b)
    order = np.ascontiguousarray(np.argsort(key, axis=0, kind="stable").transpose(1, 2, 0))
    rank = np.empty_like(order)
    np.put_along_axis(rank, order, np.arange(n)[None, None, :], axis=2)
    group = _successive_shortest_paths(cost, quota, order, rank)
    if np.any(group < 0):   # a path did not close (not met in a real run): slot assignment
        from scipy.optimize import linear_sum_assignment
        if counts is not None:
            counts["assignment_fallbacks"] = counts.get("assignment_fallbacks", 0) + 1
        slot_group = np.repeat(np.arange(k), quota)
        slots, who = linear_sum_assignment(cost[:, slot_group].T)
        group = np.empty(n, dtype=np.int64)
        group[who] = slot_group[slots]
    return group


@numba.njit(cache=True)
def _successive_shortest_paths(cost, quota, order, rank):
    """:func:`quota_assignment`'s loop; every entry -1 if a path would not close.

    ``members[a, b]`` is a segment tree of counts over ``order[a, b]``: its leaf ``p`` is 1
    while the robot ``order[a, b, p]`` is in group ``a``, so the cheapest move from ``a``
    to ``b`` is the tree's first leaf set, found in O(log n) (ties cost no more than
    distinct keys)."""
    n, k = cost.shape
    # A move's gain must beat the costs' rounding: a cycle of exactly tied moves (equal
    # costs) can sum to -1e-15 and would turn the path search round it.
    tol = 1e-12 * (1.0 + np.abs(cost).max())
    size = 1
    while size < n:
        size *= 2
    members = np.zeros((k, k, 2 * size), dtype=np.int32)
    group = np.full(n, -1, dtype=np.int64)
    count = np.zeros(k, dtype=np.int64)
    move_cost = np.empty((k, k))
    mover = np.empty((k, k), dtype=np.int64)
    dist = np.empty(k)
    pred = np.empty(k, dtype=np.int64)
    for r in range(n):
        for a in range(k):
            for b in range(k):
                move_cost[a, b] = np.inf
                mover[a, b] = -1
                if a == b or count[a] == 0:
                    continue
                node = 1
                while node < size:
                    node = 2 * node if members[a, b, 2 * node] > 0 else 2 * node + 1
                s = order[a, b, node - size]
                move_cost[a, b] = cost[s, b] - cost[s, a]
                mover[a, b] = s
        for b in range(k):
            dist[b] = cost[r, b]
            pred[b] = -1
        for _ in range(k - 1):                 # Bellman-Ford: no negative cycle at an optimum
            changed = False
            for a in range(k):
                if count[a] == 0:
                    continue
                for b in range(k):
                    if dist[a] + move_cost[a, b] < dist[b] - tol:
                        dist[b] = dist[a] + move_cost[a, b]
                        pred[b] = a
                        changed = True
            if not changed:
                break
        target, best = -1, np.inf
        for b in range(k):
            if count[b] < quota[b] and dist[b] < best:
                target, best = b, dist[b]
        count[target] += 1
        b, hops = target, 0
        while pred[b] != -1:
            hops += 1
            if hops > k:
                group[:] = -1
                return group
            a = pred[b]
            s = mover[a, b]
            _enter(members, rank, size, a, s, -1)
            _enter(members, rank, size, b, s, 1)
            group[s] = b
            b = a
        _enter(members, rank, size, b, r, 1)
        group[r] = b
    return group


@numba.njit(cache=True)
def _enter(members, rank, size, a, s, delta):
    """Robot ``s`` enters (``delta`` 1) or leaves (-1) group ``a``: its leaf in every tree
    ``members[a, c]``."""
    for c in range(members.shape[1]):
        if c == a:
            continue
        node = rank[a, c, s] + size
        while node >= 1:
            members[a, c, node] += delta
            node //= 2


def apf_waypoints(positions, mixtures, radius: float, obstacles, cfg: APFConfig,
                  *, ends=None, carrier=None) -> np.ndarray:
    """Waypoints of eq. (11) for a sequence of interpolated mixtures, ``(S + 1, N, 2)``.

    ``x_ref(0)`` are the robots' positions; each step descends ``U`` of the next mixture,
    every robot's move clipped to ``cfg.max_step``.  With ``ends`` (from
    :func:`transport_targets`) each step first advances every waypoint by ``1 / S`` of its
    robot's transport displacement and then descends ``U``: the attractive term of a KDE
    vanishes a few bandwidths away from the mixture, so on its own it cannot pull a robot
    along a mixture that moves faster than that; the transport step carries the robot
    along the geodesic and ``U`` corrects around it (spacing, obstacles, the mixture's shape).
    ``carrier`` ``(S + 1, N, 2)`` generalises ``ends`` to any path per robot (step ``s``
    advances by ``carrier[s] - carrier[s - 1]``), e.g. a polyline through the GCs of C.

    ``psi = cfg.step * pi * (h^2 + s^2)^2`` with ``s^2`` the mixture's mean variance: near
    the centre of one component of covariance ``s^2 I`` the attractive gradient is about
    ``(x - mu) / (pi (h^2 + s^2)^2)``, so ``cfg.step = 1`` is a Newton step there and the
    setting does not depend on the map's scale.
    """
    x = np.array(positions, dtype=float)
    out = [x.copy()]
    h2 = cfg.bandwidth**2
    if carrier is None and ends is not None:
        t = np.linspace(0.0, 1.0, len(mixtures) + 1)[:, None, None]
        carrier = x[None] + t * (np.asarray(ends, dtype=float) - x)[None]
    drift = None if carrier is None else np.diff(np.asarray(carrier, dtype=float), axis=0)
    for s, gmm in enumerate(mixtures):
        if drift is not None:
            x = x + drift[s]
        mean_var = float(gmm.weights @ np.trace(gmm.covariances, axis1=1, axis2=2)) / 2
        psi = cfg.step * np.pi * (h2 + mean_var) ** 2
        tree = cKDTree(x)       # one tree for both pair searches (the same pairs)
        grad = attractive_gradient(x, gmm, cfg.bandwidth, cfg.cutoff, tree=tree) \
            + repulsive_gradient(x, radius, obstacles, cfg, tree=tree)
        move = -psi * grad
        length = np.linalg.norm(move, axis=1, keepdims=True)
        move *= np.minimum(1.0, cfg.max_step / np.maximum(length, 1e-300))
        x = x + move
        out.append(x.copy())
    return np.array(out)

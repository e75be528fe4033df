"""Transport graph over the GC set: neighbours, W2 stage costs, Dijkstra terminal costs.

Weight may move between two GCs in one macro step only when their means are within the
transport radius and the straight segment between them clears every obstacle (section IV-A,
Fig. 3).  The stage cost of a move is ``W2^2`` (eq. 1, computed once per map).  The terminal
cost ``Q(m, n)`` of (9a) is the length, in summed ``W2^2``, of the cheapest chain of moves
from GC ``m`` to target component ``n`` (Dijkstra on the graph whose nodes are the GCs and
the target components, scipy.sparse.csgraph).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp
import shapely
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from ..geometry import union_signed_distance
from ..gmm import GaussianMixture
from ..guidance import polyline_points
from .discretization import GCSet

__all__ = [
    "TRANSPORT_RADIUS_FACTOR",
    "TransportGraph",
    "transport_radius",
    "macro_step_duration",
    "segments_clear",
    "build_transport_graph",
    "source_edges",
    "cost_to_go",
    "gc_packing",
    "congested_cost_to_go",
    "straggler_paths",
]

# Default transport radius in grid spacings: 1.5 reaches the 8-neighbourhood (diagonal at
# sqrt(2) = 1.41) and no farther.
TRANSPORT_RADIUS_FACTOR = 1.5
# Fraction of v_max the robots are asked to sustain while tracking the plan.
TRACKING_SPEED_FRACTION = 0.7


def transport_radius(planner, robot) -> float:
    """How far GC means may be apart for weight to move between them in one macro step.

    ``planner.transport_radius`` if set; else ``TRACKING_SPEED_FRACTION * v_max *
    macro_step`` when ``planner.macro_step`` is set; else 1.5 grid spacings.
    """
    if planner.transport_radius is not None:
        return float(planner.transport_radius)
    if planner.macro_step is not None:
        return TRACKING_SPEED_FRACTION * robot.v_max * planner.macro_step
    return TRANSPORT_RADIUS_FACTOR * planner.grid_spacing


def macro_step_duration(planner, robot) -> float:
    """Simulated seconds per macro step: the time to cover the transport radius at the
    tracking speed, unless ``planner.macro_step`` is set."""
    if planner.macro_step is not None:
        return float(planner.macro_step)
    return transport_radius(planner, robot) / (TRACKING_SPEED_FRACTION * robot.v_max)


def segments_clear(starts: np.ndarray, ends: np.ndarray, obstacles, *,
                   clearance: float = 0.0) -> np.ndarray:
    """Whether each segment ``starts[i] -> ends[i]`` misses every obstacle, ``(E,)``.

    With ``clearance`` > 0 a segment must also keep that distance from every obstacle, or,
    where its start is nearer than that, the start's distance: a robot's disc of radius
    ``clearance`` moved along it touches nothing it was not already closer to (a path
    leading away from a wall is clear; one that cuts a corner, or ends nearer a wall than
    the clearance, is not).
    """
    starts = np.atleast_2d(starts)
    ends = np.atleast_2d(ends)
    clear = np.ones(len(starts), dtype=bool)
    if not obstacles or len(starts) == 0:
        return clear
    if clearance > 0:
        lines = shapely.linestrings(np.stack([starts, ends], axis=1))
        gap = np.full(len(lines), np.inf)
        for obstacle in obstacles:
            gap = np.minimum(gap, shapely.distance(lines, obstacle.to_shapely()))
        own = union_signed_distance(starts, obstacles)
        return (gap > 0) & (gap >= np.minimum(clearance, own) - 1e-9)
    moving = np.any(starts != ends, axis=1)
    lines = shapely.linestrings(np.stack([starts[moving], ends[moving]], axis=1))
    hit = np.zeros(len(lines), dtype=bool)
    for obstacle in obstacles:
        shape = obstacle.to_shapely()
        shapely.prepare(shape)
        hit |= shapely.intersects(lines, shape)
    clear[moving] = ~hit
    points = ~moving
    if np.any(points):
        clear[points] = union_signed_distance(starts[points], obstacles) > 0
    return clear


@dataclass(frozen=True, eq=False)
class TransportGraph:
    """Neighbourhoods of the GCs (CSR, each GC its own neighbour) and their costs.

    Attributes
    ----------
    gcs : GCSet
    radius : float, metres
    indptr, indices : CSR arrays; the neighbours of GC ``g`` are
        ``indices[indptr[g]:indptr[g + 1]]``
    edge_cost : W2^2 of each CSR entry
    target : GaussianMixture, the target distribution
    terminal_cost : (G, N_target) array, Q(m, n); ``inf`` where ``n`` cannot be reached
    """

    gcs: GCSet
    radius: float
    indptr: np.ndarray
    indices: np.ndarray
    edge_cost: np.ndarray
    target: GaussianMixture
    terminal_cost: np.ndarray
    obstacles: tuple

    @cached_property
    def target_edges(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The last hops into the target components (:func:`source_edges` of the target),
        fixed with the graph: built once, not at every cost-to-go."""
        return source_edges(self, self.target)

    def degree(self, nodes) -> np.ndarray:
        nodes = np.asarray(nodes)
        return self.indptr[nodes + 1] - self.indptr[nodes]


def _neighbour_pairs(points_a, points_b, radius, obstacles, clearance: float = 0.0):
    """All pairs (i, j) with |a_i - b_j| <= radius and a clear segment (keeping
    ``clearance``, :func:`segments_clear`)."""
    tree_b = cKDTree(points_b)
    lists = tree_b.query_ball_point(points_a, radius)
    counts = np.array([len(x) for x in lists])
    rows = np.repeat(np.arange(len(points_a)), counts)
    cols = np.fromiter((j for x in lists for j in x), dtype=int, count=int(counts.sum()))
    ok = segments_clear(points_a[rows], points_b[cols], obstacles, clearance=clearance)
    return rows[ok], cols[ok]


def build_transport_graph(gcs: GCSet, target: GaussianMixture, radius: float,
                          obstacles=(), *, clearance: float = 0.0) -> TransportGraph:
    """Neighbours within ``radius``, W2^2 edge costs and Dijkstra terminal costs.

    An edge is a segment a robot can follow: it keeps ``clearance`` (metres, the room the
    GC means leave a robot) from every obstacle (:func:`segments_clear`), so that no hop
    cuts an obstacle's corner closer than its GCs stand to it.
    """
    obstacles = tuple(obstacles)
    rows, cols = _neighbour_pairs(gcs.means, gcs.means, radius, obstacles, clearance)
    order = np.lexsort((cols, rows))
    rows, cols = rows[order], cols[order]
    cost = _pair_w2(gcs.means, gcs.covariances, rows, gcs.means, gcs.covariances, cols)
    g = gcs.size
    indptr = np.zeros(g + 1, dtype=int)
    np.add.at(indptr, rows + 1, 1)
    indptr = np.cumsum(indptr)

    # Target components as extra nodes, linked to the GCs within the radius (or, when none
    # is, to the nearest reachable GCs), so that Dijkstra ends exactly at each target.
    t = target.n_components
    t_rows, t_cols = _neighbour_pairs(target.means, gcs.means, radius, obstacles, clearance)
    for n in range(t):
        if not np.any(t_rows == n):
            order_n = np.argsort(np.linalg.norm(gcs.means - target.means[n], axis=1))
            for m in order_n:
                if segments_clear(target.means[n:n + 1], gcs.means[m:m + 1], obstacles,
                                  clearance=clearance)[0]:
                    t_rows = np.append(t_rows, n)
                    t_cols = np.append(t_cols, m)
                    break
    t_cost = _pair_w2(target.means, target.covariances, t_rows, gcs.means, gcs.covariances,
                      t_cols)
    # GC moves go both ways (W2 is symmetric; both directions are in rows/cols).  A target
    # node only ever ends a chain: its links point from the GC to the target, and Dijkstra
    # runs from each target over the reversed graph, so no chain passes through a target.
    # A zero cost would read as "no edge" in a sparse matrix, so self-loops are left out
    # (they never shorten a path) and other costs are kept above zero.
    moving = rows != cols
    src = np.concatenate([rows[moving], t_cols])
    dst = np.concatenate([cols[moving], g + t_rows])
    w = np.maximum(np.concatenate([cost[moving], t_cost]), 1e-12)
    graph = sp.coo_matrix((w, (src, dst)), shape=(g + t, g + t)).tocsr()
    dist = dijkstra(graph.T.tocsr(), directed=True, indices=np.arange(g, g + t))
    terminal = dist[:, :g].T.copy()
    return TransportGraph(gcs=gcs, radius=float(radius), indptr=indptr, indices=cols,
                          edge_cost=cost, target=target, terminal_cost=terminal,
                          obstacles=obstacles)


def _pair_w2(m1, c1, i, m2, c2, j) -> np.ndarray:
    """W2^2 between component ``i[e]`` of (m1, c1) and ``j[e]`` of (m2, c2), per pair."""
    if len(i) == 0:
        return np.zeros(0)
    a_cov, b_cov = c1[i], c2[j]
    mean_term = np.sum((m1[i] - m2[j]) ** 2, axis=1)
    tr12 = np.einsum("eij,eji->e", a_cov, b_cov)
    det_prod = np.linalg.det(a_cov) * np.linalg.det(b_cov)
    cross = np.sqrt(np.clip(tr12 + 2.0 * np.sqrt(np.clip(det_prod, 0, None)), 0, None))
    w2sq = mean_term + np.trace(a_cov, axis1=1, axis2=2) + np.trace(b_cov, axis1=1, axis2=2) \
        - 2.0 * cross
    return np.clip(w2sq, 0.0, None)


def source_edges(graph: TransportGraph, source: GaussianMixture
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First-hop moves from the components of the current swarm GMM to GCs.

    The current GMM (from EM or EstGMM) need not consist of GCs.  Each component links to the
    GCs within the transport radius that can still reach every target; a component with none
    (an outlier far from the grid) links to its nearest such GC.

    Returns ``(indptr, indices, cost)`` in CSR form over the source components.
    """
    gcs = graph.gcs
    reachable = np.all(np.isfinite(graph.terminal_cost), axis=1)
    rows, cols = _neighbour_pairs(source.means, gcs.means, graph.radius, graph.obstacles)
    keep = reachable[cols]
    rows, cols = rows[keep], cols[keep]
    missing = np.setdiff1d(np.arange(source.n_components), rows)
    candidates = np.nonzero(reachable)[0]
    for i in missing:
        d = np.linalg.norm(gcs.means[candidates] - source.means[i], axis=1)
        best = candidates[np.argsort(d)]
        clear = segments_clear(np.repeat(source.means[i:i + 1], min(len(best), 32), axis=0),
                               gcs.means[best[:32]], graph.obstacles)
        pick = best[:32][clear][0] if np.any(clear) else best[0]
        rows = np.append(rows, i)
        cols = np.append(cols, pick)
    order = np.lexsort((cols, rows))
    rows, cols = rows[order], cols[order]
    cost = _pair_w2(source.means, source.covariances, rows, gcs.means, gcs.covariances, cols)
    indptr = np.zeros(source.n_components + 1, dtype=int)
    np.add.at(indptr, rows + 1, 1)
    return np.cumsum(indptr), cols, cost


def cost_to_go(graph: TransportGraph, *, node_cost=None, node_factor=None) -> np.ndarray:
    """Cost-to-go ``(G, N_target)`` from every GC to every target component of moves priced
    ``W2^2 * node_factor[b] + node_cost[b]`` into GC ``b`` (Dijkstra over the reversed
    graph; the last hop into a target component as :func:`source_edges` links it); ``inf``
    where the transport graph's terminal cost is.  With neither it is that terminal cost Q.
    """
    g, t = graph.gcs.size, graph.target.n_components
    rows = np.repeat(np.arange(g), np.diff(graph.indptr))
    cols = graph.indices
    moving = rows != cols
    t_indptr, t_cols, t_cost = graph.target_edges
    t_rows = np.repeat(np.arange(t), np.diff(t_indptr))
    w = graph.edge_cost[moving]
    if node_factor is not None:
        w = w * np.asarray(node_factor, dtype=float)[cols[moving]]
    if node_cost is not None:
        w = w + np.asarray(node_cost, dtype=float)[cols[moving]]
    src = np.concatenate([rows[moving], t_cols])
    dst = np.concatenate([cols[moving], g + t_rows])
    # A zero weight would read as "no edge" in the sparse matrix.
    adj = sp.coo_matrix((np.maximum(np.concatenate([w, t_cost]), 1e-12), (src, dst)),
                        shape=(g + t, g + t)).tocsr()
    value = dijkstra(adj.T.tocsr(), directed=True, indices=np.arange(g, g + t))[:, :g].T
    value[~np.isfinite(graph.terminal_cost)] = np.inf
    return value


def gc_packing(points, graph: TransportGraph, robot_radius: float,
               grid_spacing: float) -> np.ndarray:
    """Packing fraction of the robots in each GC's cell ``(G,)``: the robots whose nearest
    GC mean it is, times a robot's footprint ``pi r^2``, over the cell's area ``s^2``."""
    nearest = cKDTree(graph.gcs.means).query(np.atleast_2d(points))[1]
    count = np.bincount(nearest, minlength=graph.gcs.size)
    return count * np.pi * robot_radius ** 2 / grid_spacing ** 2


def congested_cost_to_go(points, graph: TransportGraph, robot_radius: float,
                         grid_spacing: float, peak_packing: float) -> np.ndarray:
    """The stragglers' cost-to-go ``(G,)`` around crowds: a move into GC ``b`` costs
    ``W2^2 (1 + (packing_b / peak_packing)^2)`` (:func:`gc_packing` of the robots now).

    A crowd's flow (robots per metre and second) peaks at a packing fraction and falls
    beyond it (``scripts/fundamental_diagram.py``: 0.10-0.13 on scenario1, 0.19 robots/(m s)
    at 0.4-0.5 against 1.31 at the peak).  A straggler sent along its shortest path joins
    the queue of a jammed passage and lengthens it; priced this way, it takes a free
    passage when one is not much longer.  Empty cells cost ``W2^2`` as in Q.
    """
    packing = gc_packing(points, graph, robot_radius, grid_spacing)
    factor = 1.0 + (packing / peak_packing) ** 2
    return cost_to_go(graph, node_factor=factor).min(axis=1)


def straggler_paths(points, graph, budget: float, n_steps: int, *,
                    to_go=None, clearance: float = 0.0) -> np.ndarray:
    """Paths along the transport graph toward the target for robots far from the swarm.

    A robot that no component of the swarm's mixture accounts for (a straggler) is planned
    for individually: from its GC (the one of highest density at the robot, as in EstGMM)
    it follows the successors of least ``W2^2 + min_n Q(., n)`` (edge cost plus Dijkstra
    cost-to-go, the terms of eq. 9a), i.e. its shortest path to the target in C, for
    ``budget`` metres (what the robot can drive in one macro step).  Half of the robot's
    offset from its GC's mean is kept, so that the stragglers of one GC do not all aim at
    one point.  The graph's edges are collision-free segments, so the robot is led around
    obstacles that the straight pull of the APF would push it against.

    ``to_go`` ``(G,)`` replaces the cost-to-go ``min_n Q(., n)`` (e.g.
    :func:`congested_cost_to_go`; its hop costs stay ``W2^2``).

    ``clearance`` (metres, see :func:`segments_clear`): the first GC must be seen with that
    clearance, and from the first leg of the path that would not keep it on, the robot's
    offset is dropped (the path runs through the GC means: a robot beside a passage's wall
    is not led along it).

    Returns the paths sampled at ``n_steps + 1`` evenly spaced arc lengths,
    ``(n_steps + 1, n, 2)``.
    """
    gcs = graph.gcs
    p = np.atleast_2d(points)
    # The robot's GC: of the most likely ones, the first whose mean it can see (a wall
    # between robot and GC would make the path's first leg run into it).
    dens = gcs.component_pdfs(p)
    ranked = np.argsort(-dens, axis=1, kind="stable")[:, :16]
    seen = segments_clear(np.repeat(p, ranked.shape[1], axis=0),
                          gcs.means[ranked.ravel()], graph.obstacles,
                          clearance=clearance).reshape(ranked.shape)
    to_go = graph.terminal_cost.min(axis=1) if to_go is None else np.asarray(to_go)
    # Of those within a transport radius, the one of least cost-to-go: a straggler's first
    # GC never lies behind it, so its path makes progress from one macro step to the next.
    near = np.linalg.norm(gcs.means[ranked] - p[:, None, :], axis=2) <= graph.radius
    score = np.where(seen & near, to_go[ranked], np.inf)
    first = np.where(np.isfinite(score).any(axis=1), np.argmin(score, axis=1),
                     np.where(seen.any(axis=1), np.argmax(seen, axis=1), 0))
    here = ranked[np.arange(len(p)), first]
    paths, offsets = [], 0.5 * (p - gcs.means[here])
    for k, g in enumerate(here):
        hops = [g]
        length = np.linalg.norm(gcs.means[g] + offsets[k] - p[k])
        while length < budget:
            nbrs = graph.indices[graph.indptr[g]:graph.indptr[g + 1]]
            cost = graph.edge_cost[graph.indptr[g]:graph.indptr[g + 1]] + to_go[nbrs]
            cost[nbrs == g] = np.inf            # staying always ties with the best hop
            best = int(np.argmin(cost))
            if not np.isfinite(cost[best]) or to_go[nbrs[best]] >= to_go[g]:
                break                           # the bottom of the cost-to-go: arrived
            length += np.linalg.norm(gcs.means[nbrs[best]] - gcs.means[g])
            g = nbrs[best]
            hops.append(g)
        paths.append(hops)
    corners = [np.vstack([p[k], gcs.means[hops] + offsets[k]])
               for k, hops in enumerate(paths)]
    if clearance > 0 and graph.obstacles:
        # every leg of every path in one test; from a leg that would not keep the clearance
        # on, the path runs through the means
        legs = np.concatenate([c[:-1] for c in corners])
        ends = np.concatenate([c[1:] for c in corners])
        clear = segments_clear(legs, ends, graph.obstacles, clearance=clearance)
        start = 0
        for k, c in enumerate(corners):
            ok = clear[start:start + len(c) - 1]
            start += len(c) - 1
            if not ok.all():
                first = int(np.argmin(ok)) + 1  # the corner the first bad leg ends at
                c[first:] -= offsets[k]
    out = np.empty((n_steps + 1, len(p), 2))
    for k, c in enumerate(corners):
        length = float(np.sum(np.linalg.norm(np.diff(c, axis=0), axis=1)))
        out[:, k] = polyline_points(c, min(budget, length), n_steps)
    return out

"""Sampling-based planning over the free workspace, shared by the FC and Tube RRT* baselines.

The paper obtains "the global reference trajectories of FC and Tube ... by a sampling-based
method" (section VII-B).  This module holds that method once:

* :class:`FreeSpace`: the map as the planners see it -- clearance of points (the exact
  signed distance to the obstacles as drawn, :func:`crover_opt.geometry.union_signed_distance`),
  clearance of segments (shapely's exact distance to the obstacles' union), free samples;
* :class:`Tree` and :func:`grow_rrt_star`: the RRT* loop of Karaman & Frazzoli (sample,
  nearest, steer, near set, choose parent, rewire) with the problem-specific pieces --
  steering, the near set, the edge cost, the goal test -- passed in.  Rewiring propagates
  the cost change to the whole subtree, so every node's cost is its path's cost;
* :func:`rrt_star_path`: the plain RRT* on segments inflated by a clearance (FC's global
  reference path), with a greedy shortcut pass;
* :func:`sample_targets`: end points drawn from the target mixture for the final hand-over
  (both baselines deliver each robot to a point of its own in the target area).

Tube RRT* (:mod:`crover_opt.baselines.tube`) is the same loop on discs: its own steering
(the disc of the new node must reach into the nearest one), near set (overlapping discs)
and cost (length traded against the gap between consecutive discs).

Everything random draws from a ``numpy.random.Generator`` the caller seeds (the scenario's
``swarm.seed``), so a seed fixes a run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import shapely

__all__ = ["FreeSpace", "SampledPathGuidance", "Tree", "RRTStarConfig", "SampledPath",
           "grow_rrt_star",
           "rrt_star_path", "shortcut", "sample_targets", "swarm_goal", "assign",
           "locate_on_polyline"]


class FreeSpace:
    """The workspace rectangle minus the obstacles.

    Parameters
    ----------
    bounds : (xmin, xmax, ymin, ymax), metres
    obstacles : Polygons (convex or not), the map as drawn
    """

    def __init__(self, bounds, obstacles) -> None:
        self.bounds = tuple(float(b) for b in bounds)
        self.obstacles = tuple(obstacles)
        shapes = [o.to_shapely() for o in self.obstacles]
        self._union = shapely.union_all(shapes) if shapes else None
        self._boundary = None
        if self._union is not None:
            self._boundary = self._union.boundary
            shapely.prepare(self._union)
            shapely.prepare(self._boundary)

    @property
    def union(self):
        """The obstacles' union as a shapely geometry (None without obstacles)."""
        return self._union

    def clearance(self, points) -> np.ndarray:
        """Signed distance of each point to the obstacles (negative inside), ``(n,)``.

        GEOS's exact point-boundary distance (the same number as
        :func:`crover_opt.geometry.union_signed_distance`, twenty times faster for single
        points, which the tree's steering asks for one at a time)."""
        p = np.atleast_2d(np.asarray(points, dtype=float))
        if self._union is None:
            return np.full(len(p), np.inf)
        d = shapely.distance(shapely.points(p), self._boundary)
        inside = shapely.contains_xy(self._union, p[:, 0], p[:, 1])
        return np.where(inside, -d, d)

    def inside(self, points, margin: float = 0.0) -> np.ndarray:
        """Whether each point lies in the workspace shrunk by ``margin``."""
        p = np.atleast_2d(np.asarray(points, dtype=float))
        x0, x1, y0, y1 = self.bounds
        return ((p[:, 0] >= x0 + margin) & (p[:, 0] <= x1 - margin)
                & (p[:, 1] >= y0 + margin) & (p[:, 1] <= y1 - margin))

    def is_free(self, points, clearance: float = 0.0, *, margin: float | None = None
                ) -> np.ndarray:
        """Points at least ``clearance`` from every obstacle and inside the workspace shrunk
        by ``margin`` (default: ``clearance``)."""
        p = np.atleast_2d(np.asarray(points, dtype=float))
        ok = self.inside(p, clearance if margin is None else margin)
        if np.any(ok):
            ok[ok] = self.clearance(p[ok]) >= clearance
        return ok

    def segments_free(self, starts, ends, clearance: float = 0.0, *,
                      margin: float | None = None) -> np.ndarray:
        """Segments ``starts[i] -> ends[i]`` whose every point is at least ``clearance`` from
        the obstacles (exact distance) and inside the workspace shrunk by ``margin``
        (default ``clearance``; the rectangle is convex, so the end points decide)."""
        a = np.atleast_2d(np.asarray(starts, dtype=float))
        b = np.atleast_2d(np.asarray(ends, dtype=float))
        m = clearance if margin is None else margin
        ok = self.inside(a, m) & self.inside(b, m)
        if self._union is None or not np.any(ok):
            return ok
        lines = shapely.linestrings(np.stack([a[ok], b[ok]], axis=1))
        if clearance > 0:
            hit = shapely.dwithin(lines, self._union, clearance)
        else:
            hit = shapely.intersects(lines, self._union)
        ok[ok] = ~hit
        return ok

    def sample_free(self, rng: np.random.Generator, n: int = 1, clearance: float = 0.0,
                    *, margin: float | None = None, max_batches: int = 1000) -> np.ndarray:
        """``n`` uniform samples of the free space (rejection), ``(n, 2)``."""
        x0, x1, y0, y1 = self.bounds
        out: list[np.ndarray] = []
        count = 0
        for _ in range(max_batches):
            cand = rng.uniform([x0, y0], [x1, y1], size=(max(4 * (n - count), 16), 2))
            cand = cand[self.is_free(cand, clearance, margin=margin)]
            out.append(cand[: n - count])
            count += len(out[-1])
            if count >= n:
                return np.concatenate(out)
        raise RuntimeError(f"no free sample with clearance {clearance} m after "
                           f"{max_batches} batches")

    def nearest_free(self, point, clearance: float = 0.0, *, step: float | None = None
                     ) -> np.ndarray:
        """``point`` if it is free with ``clearance``, else the nearest free point of a
        square grid around it (spacing ``step``, default 1 % of the workspace's side)."""
        p = np.asarray(point, dtype=float)
        if self.is_free(p, clearance)[0]:
            return p
        x0, x1, y0, y1 = self.bounds
        step = step or 0.01 * max(x1 - x0, y1 - y0)
        for ring in range(1, 10_000):
            k = np.arange(-ring, ring + 1)
            gx, gy = np.meshgrid(k, k)
            on_ring = (np.abs(gx) == ring) | (np.abs(gy) == ring)
            cand = p + step * np.c_[gx[on_ring], gy[on_ring]]
            free = self.is_free(cand, clearance)
            if np.any(free):
                cand = cand[free]
                return cand[np.argmin(np.linalg.norm(cand - p, axis=1))]
            if ring * step > 2 * max(x1 - x0, y1 - y0):
                break
        raise RuntimeError(f"no free point with clearance {clearance} m near {p.tolist()}")


class Tree:
    """An RRT* tree: points, parents, path costs, children, and one float of data per node
    (Tube RRT* keeps each disc's radius there)."""

    def __init__(self, root, data: float = 0.0, capacity: int = 1024) -> None:
        self._points = np.empty((capacity, 2))
        self._data = np.empty(capacity)
        self._cost = np.empty(capacity)
        self.parent: list[int] = [-1]
        self.children: list[list[int]] = [[]]
        self._points[0] = root
        self._data[0] = data
        self._cost[0] = 0.0
        self.size = 1

    @property
    def points(self) -> np.ndarray:
        return self._points[: self.size]

    @property
    def data(self) -> np.ndarray:
        return self._data[: self.size]

    @property
    def cost(self) -> np.ndarray:
        return self._cost[: self.size]

    def add(self, point, parent: int, cost: float, data: float = 0.0) -> int:
        if self.size == len(self._points):
            grow = len(self._points)
            self._points = np.concatenate([self._points, np.empty((grow, 2))])
            self._data = np.concatenate([self._data, np.empty(grow)])
            self._cost = np.concatenate([self._cost, np.empty(grow)])
        k = self.size
        self._points[k] = point
        self._data[k] = data
        self._cost[k] = cost
        self.parent.append(parent)
        self.children.append([])
        self.children[parent].append(k)
        self.size += 1
        return k

    def reparent(self, node: int, parent: int, cost: float) -> None:
        """Give ``node`` a new parent and path cost; its subtree's costs shift with it."""
        self.children[self.parent[node]].remove(node)
        self.parent[node] = parent
        self.children[parent].append(node)
        delta = cost - self._cost[node]
        stack = [node]
        while stack:
            k = stack.pop()
            self._cost[k] += delta
            stack.extend(self.children[k])

    def nearest(self, point) -> int:
        d = self.points - np.asarray(point)
        return int(np.argmin(np.einsum("ij,ij->i", d, d)))

    def within(self, point, radius: float) -> np.ndarray:
        d = self.points - np.asarray(point)
        return np.flatnonzero(np.einsum("ij,ij->i", d, d) <= radius * radius)

    def path_to(self, node: int) -> list[int]:
        """Node indices from the root to ``node``."""
        out = [node]
        while self.parent[out[-1]] >= 0:
            out.append(self.parent[out[-1]])
        return out[::-1]


def grow_rrt_star(tree: Tree, *, iterations: int, sample: Callable[[], np.ndarray],
                  steer: Callable[[int, np.ndarray], tuple[np.ndarray, float] | None],
                  near: Callable[[np.ndarray, float, int], np.ndarray],
                  edge_cost: Callable[[int, np.ndarray, float], float],
                  edge_free: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> int:
    """The RRT* loop on ``tree`` (in place); returns the number of nodes added.

    sample() : a random point
    steer(nearest, point) : the new node ``(point, data)`` grown from node ``nearest``
        toward ``point``, or None to reject the sample
    near(point, data, nearest) : candidate parents / rewiring neighbours (node indices;
        ``nearest`` is always among them)
    edge_cost(nodes, point, data) : costs ``(k,)`` of the edges from ``nodes`` ``(k,)`` to
        a node at ``point`` (symmetric: rewiring uses them from the new node back)
    edge_free(starts, ends) : which straight edges are admissible, ``(k,)`` bool
    """
    added = 0
    for _ in range(iterations):
        x = sample()
        nearest = tree.nearest(x)
        grown = steer(nearest, x)
        if grown is None:
            continue
        x_new, data = grown
        cands = np.asarray(near(x_new, data, nearest), dtype=int)
        cands = np.unique(np.append(cands, nearest))
        free = edge_free(tree.points[cands], np.broadcast_to(x_new, (len(cands), 2)))
        cands = cands[free]
        if len(cands) == 0:
            continue
        edges = np.asarray(edge_cost(cands, x_new, data), dtype=float)
        through = tree.cost[cands] + edges
        best = int(np.argmin(through))
        new = tree.add(x_new, int(cands[best]), float(through[best]), data)
        added += 1
        rewired = tree.cost[new] + edges                     # rewire
        for k, c in zip(cands, rewired, strict=True):
            if k != cands[best] and c < tree.cost[k] - 1e-12 \
                    and not _is_ancestor(tree, int(k), new):
                tree.reparent(int(k), new, float(c))
    return added


def _is_ancestor(tree: Tree, node: int, of: int) -> bool:
    k = of
    while k >= 0:
        if k == node:
            return True
        k = tree.parent[k]
    return False


@dataclass(frozen=True)
class RRTStarConfig:
    """Settings of the plain RRT* (FC's global path).

    iterations : samples drawn (the search continues after the goal is first reached)
    step : longest edge, metres; None: 5 % of the workspace's larger side
    goal_bias : probability of sampling the goal itself
    gamma : the near-set radius is ``min(step, gamma sqrt(log n / n))``; None: from the
        free area (Karaman & Frazzoli's gamma_RRT* bound with a factor 1.1)
    """

    iterations: int = 2000
    step: float | None = None
    goal_bias: float = 0.05
    gamma: float | None = None


def locate_on_polyline(cum, seg, arc):
    """Where arc lengths ``arc`` fall on a polyline: segment ``k`` and fraction ``lam``.

    ``cum`` (M,) are the cumulative lengths at the corners (``cum[0] = 0``), ``seg`` (M-1,)
    the segments' lengths; ``arc`` is clipped to ``[0, cum[-1]]``; a zero-length segment
    gives ``lam = 0``.  The point is ``p[k] + lam (p[k+1] - p[k])`` (FC's reference path,
    Tube RRT*'s centre line).
    """
    arc = np.clip(np.asarray(arc, dtype=float), 0.0, cum[-1])
    k = np.clip(np.searchsorted(cum, arc, side="right") - 1, 0, len(seg) - 1)
    lam = np.divide(arc - cum[k], seg[k], out=np.zeros_like(arc), where=seg[k] > 0)
    return k, lam


@dataclass(frozen=True)
class SampledPath:
    """A path found by sampling: corners ``(M, 2)``, its length, and how it was found."""

    points: np.ndarray
    length: float
    clearance: float
    found: bool
    nodes: int


def rrt_star_path(space: FreeSpace, start, goal, *, clearance: float,
                  rng: np.random.Generator, config: RRTStarConfig | None = None,
                  smooth: bool = True) -> SampledPath:
    """A collision-free path from ``start`` to ``goal`` by RRT*, every point at least
    ``clearance`` from the obstacles and the workspace's edges.

    Without a solution the straight segment is returned with ``found = False``.
    """
    cfg = config or RRTStarConfig()
    start = np.asarray(start, dtype=float)
    goal = np.asarray(goal, dtype=float)
    x0, x1, y0, y1 = space.bounds
    step = cfg.step or 0.05 * max(x1 - x0, y1 - y0)
    area = (x1 - x0) * (y1 - y0)
    gamma = cfg.gamma or 1.1 * 2.0 * math.sqrt(1.5 * area / math.pi)
    tree = Tree(start)

    def sample():
        if rng.random() < cfg.goal_bias:
            return goal
        return space.sample_free(rng, 1, clearance)[0]

    def steer(nearest, x):
        p = tree.points[nearest]
        d = np.linalg.norm(x - p)
        if d < 1e-9:
            return None
        return (p + (x - p) * min(1.0, step / d), 0.0)

    def near(x, data, nearest):
        n = tree.size + 1
        return tree.within(x, min(step, gamma * math.sqrt(math.log(n) / n)))

    def edge_cost(nodes, x, data):
        return np.linalg.norm(tree.points[nodes] - x, axis=1)

    def edge_free(a, b):
        return space.segments_free(a, b, clearance)

    if space.segments_free(start, goal, clearance)[0]:
        pts = np.array([start, goal])
        return SampledPath(pts, float(np.linalg.norm(goal - start)), clearance, True, 1)
    grow_rrt_star(tree, iterations=cfg.iterations, sample=sample, steer=steer, near=near,
                  edge_cost=edge_cost, edge_free=edge_free)
    close = tree.within(goal, step)
    close = close[space.segments_free(tree.points[close],
                                      np.broadcast_to(goal, (len(close), 2)), clearance)]
    if len(close) == 0:
        pts = np.array([start, goal])
        return SampledPath(pts, float(np.linalg.norm(goal - start)), clearance, False,
                           tree.size)
    total = tree.cost[close] + np.linalg.norm(tree.points[close] - goal, axis=1)
    end = int(close[np.argmin(total)])
    pts = np.vstack([tree.points[tree.path_to(end)], goal])
    if smooth:
        pts = shortcut(pts, space, clearance)
    length = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
    return SampledPath(pts, length, clearance, True, tree.size)


def shortcut(points, space: FreeSpace, clearance: float) -> np.ndarray:
    """Greedy shortcutting: from each kept corner, jump to the farthest later corner that
    is visible with ``clearance`` (never longer than the input, same end points)."""
    pts = np.asarray(points, dtype=float)
    keep = [0]
    i = 0
    while i < len(pts) - 1:
        later = np.arange(len(pts) - 1, i, -1)
        ok = space.segments_free(np.broadcast_to(pts[i], (len(later), 2)), pts[later],
                                 clearance)
        j = int(later[np.argmax(ok)]) if np.any(ok) else i + 1
        keep.append(j)
        i = j
    return pts[keep]


class SampledPathGuidance:
    """What the two guidances over a sampled reference path (FC, Tube RRT*) share: the
    scenario's free space and convex obstacles, no risk weight, the loop's controller.
    Subclasses set ``name`` and the rest of their state."""

    kappa = None
    control = None

    def __init__(self, scenario, model, config) -> None:
        self.scenario, self.model, self.config = scenario, model, config
        self.obstacles = scenario.convex_obstacles
        self.space = FreeSpace(scenario.workspace.bounds, scenario.obstacles)


def swarm_goal(scenario, space: FreeSpace, clearance: float) -> np.ndarray:
    """Where the swarm's reference path ends: the target mixture's mean when it is free
    (with ``clearance``), else the nearest free point to it."""
    target = scenario.swarm.target
    mean = target.weights @ target.means
    return space.nearest_free(mean, clearance)


def sample_targets(scenario, n: int, *, radius: float, rng: np.random.Generator,
                   visible_from=None, clearance: float | None = None,
                   spacing: float | None = None, max_draws: int | None = None
                   ) -> np.ndarray:
    """``n`` end points in the target area, ``(n, 2)``.

    Drawn from the target mixture and kept when the Mahalanobis distance to some component
    is at most ``reach_mahalanobis - 0.5`` (so that a robot a little off its point has still
    arrived), the point is ``clearance`` (default ``2 radius``) off the obstacles and inside
    the workspace, at least ``spacing`` (default ``3 radius``) from the points kept before
    and, with ``visible_from``, the segment from that point is ``radius`` off the obstacles
    (the hand-over is a straight line).  Constraints are relaxed in that order's reverse
    (visibility, then spacing) when the area cannot hold ``n`` such points.
    """
    sw = scenario.swarm
    target = sw.target
    reach = max(0.5 * sw.reach_mahalanobis, sw.reach_mahalanobis - 0.5)
    clearance = 2 * radius if clearance is None else clearance
    spacing = 3 * radius if spacing is None else spacing
    space = FreeSpace(scenario.workspace.bounds, scenario.obstacles)
    max_draws = max_draws or 400 * n + 20_000
    for relax in range(3):
        kept: list[np.ndarray] = []
        tree_pts = np.empty((0, 2))
        draws = 0
        while len(kept) < n and draws < max_draws:
            batch = max(2 * (n - len(kept)), 64)
            cand = target.sample(batch, seed=rng)
            draws += batch
            ok = target.mahalanobis(cand).min(axis=1) <= reach
            ok &= space.is_free(cand, clearance)
            if relax == 0 and visible_from is not None and np.any(ok):
                idx = np.flatnonzero(ok)
                vis = space.segments_free(np.broadcast_to(visible_from, (len(idx), 2)),
                                          cand[idx], radius, margin=0.0)
                ok[idx[~vis]] = False
            gap = spacing if relax < 2 else 2.2 * radius
            for p in cand[ok]:
                if len(tree_pts) and np.min(np.sum((tree_pts - p) ** 2, axis=1)) < gap ** 2:
                    continue
                kept.append(p)
                tree_pts = np.vstack([tree_pts, p])
                if len(kept) == n:
                    break
        if len(kept) == n:
            return np.array(kept)
    raise RuntimeError(f"the target area cannot hold {n} robots of radius {radius} m")


def assign(starts, ends) -> np.ndarray:
    """Minimum total squared distance matching (Turpin et al.'s CAPT): ``perm`` with robot
    ``i`` going to ``ends[perm[i]]``."""
    from scipy.optimize import linear_sum_assignment

    a = np.asarray(starts, dtype=float)
    b = np.asarray(ends, dtype=float)
    cost = np.sum((a[:, None, :] - b[None, :, :]) ** 2, axis=2)
    rows, cols = linear_sum_assignment(cost)
    perm = np.empty(len(a), dtype=int)
    perm[rows] = cols
    return perm



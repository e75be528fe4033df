"""Tube RRT*: the swarm moves along a homotopic tube of free discs (ref. [40]).

After Mao, Lv and Quan, "Tube RRT*: efficient homotopic path planning for swarm robotics
passing-through large-scale obstacle environments" (2024; the authors' MATLAB code,
``planTubeRRTStar``), the paper's Tube baseline.

**The tube** (:func:`tube_rrt_star`) is an RRT* whose nodes are discs: a node's radius is
its distance to the nearest obstacle, at most ``r_max`` (nodes below ``r_min`` are
dropped).  Per iteration, as in the original:

* a free sample is drawn in the workspace and the nearest node found;
* *TubeSteer*: the sample is pulled toward the nearest node until one of the two discs
  contains the other's centre (the pair then shares a wide gap);
* the near set is every node whose disc overlaps the new one (centres closer than 0.8 of
  the radii's sum); the parent minimises the cost, and the near nodes are rewired through
  the new node when that is cheaper;
* the cost of an edge trades length against the gap between the two discs:
  ``|c_i - c_j| / |start - goal| + k_gap / (1 + A_ij / (pi r_max^2))`` with ``A_ij`` the
  area of the two discs' intersection (the original's intersection volume, in 2-D);
* the search continues after the goal is first reached (``iterations`` samples); the tube
  is the cheapest branch to a node whose disc holds the goal within ``min(r, r_max)``.

Consecutive discs overlap, so the tube is one connected, obstacle-free corridor with the
start (the root's centre) and the goal inside.

**The swarm in the tube** (:class:`TubeGuidance`).  Every pair of consecutive discs, shrunk
by the robots' footprint, crosses in a chord (a gap of the tube); the tube's cross-sections
are these chords, with the first and last discs' diameters at the ends.  Two consecutive
cross-sections lie in a common (shrunk) disc, so every point between them is clear of the
obstacles with the robot's footprint.  The robots move in ``lanes x rows``: each keeps a
lateral fraction ``f`` in [-1, 1] of the cross-section (squeezed where the tube is
narrower than the block) and a row behind the lead, and the lead advances along the tube
at ``speed_share`` of the top speed.  The robots first gather into the block's staging
positions at the tube's entry; the lead holds while any robot lags behind its point by more than it
covers in a DMPC horizon (at most ``hold_limit`` seconds at a time), a robot behind its
point pursuing it at ``chase_share`` of the top speed; past
the tube's end each robot goes straight to a point of its own in the target area (drawn
from the target mixture, matched by CAPT).  The DMPC tracks the points (the same
controller and obstacle constraints as C-ROVER's); nothing else pushes a robot into the
tube: the references are inside it.

Simplifications, and why:

* The original works in 3-D with an occupancy map; here the map is planar with polygons,
  so a disc's radius is the exact distance to the polygons, "volume" is area, and
  ``r_max``/``r_min`` (15 m / 3 m in the original's 240 m map) are the same shares of the
  workspace's larger side.
* As in the original, a disc's radius is its distance to the *obstacles* only: the
  workspace's edge is not an obstacle, so a disc near the edge reaches outside it, and a
  block of robots as wide as the tube follows the tube there.  This is the method's
  published weakness -- the paper's Fig. 6 caption: "most robots move outside the workspace
  when the swarm size exceeds 25" -- and it is not corrected here.
* The original passes the swarm through the tube with a distributed tube-following
  controller; here the robots track points inside the tube with the shared DMPC, so that
  the comparison is of planners, not controllers.

The RRT*, the targets and hence the whole run are seeded from ``swarm.seed``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..guidance import GuidedStep, gaussian_record
from .sampling import (
    FreeSpace,
    SampledPathGuidance,
    Tree,
    assign,
    grow_rrt_star,
    locate_on_polyline,
    sample_targets,
    swarm_goal,
)

__all__ = ["TubeConfig", "Tube", "lens_area", "tube_rrt_star", "TubeGuidance",
           "make_guidance"]


@dataclass(frozen=True)
class TubeConfig:
    """Tube RRT*'s settings (the original's where it has them, else scaled to the robot).

    iterations : RRT* samples (the original's MaxIterations)
    max_radius_share, min_radius_share : r_max and r_min as shares of the workspace's
        larger side (the original: 15 m and 3 m in a 240 m map)
    gap_weight : k of the gap term of the edge cost (the original's costIntVol)
    near_overlap : discs are neighbours when their centres are closer than this share of
        the sum of their radii (the original's NearTube)
    spacing_radii : lane and row spacing of the block, robot radii
    footprint_radii : the discs are shrunk by this many radii for the robots' centres
    speed_share, chase_share : the lead's speed and a lagging robot's catch-up speed,
        shares of the top speed
    period : seconds between re-plans (a macro step)
    lag_horizons, hold_limit : the lead holds while a robot is farther from its point than
        it travels at top speed in this many DMPC horizons, for at most ``hold_limit``
        seconds at a time
    """

    iterations: int = 2000
    max_radius_share: float = 1.0 / 16.0
    min_radius_share: float = 1.0 / 80.0
    gap_weight: float = 0.015
    near_overlap: float = 0.8
    spacing_radii: float = 8.0
    footprint_radii: float = 1.5
    speed_share: float = 0.7
    chase_share: float = 0.9
    period: float = 1.0
    lag_horizons: float = 1.0
    hold_limit: float = 90.0


def lens_area(d, r1, r2):
    """Area of the intersection of two discs with centres ``d`` apart (vectorised)."""
    d, r1, r2 = np.broadcast_arrays(np.asarray(d, float), np.asarray(r1, float),
                                    np.asarray(r2, float))
    out = np.zeros(d.shape)
    small = np.minimum(r1, r2)
    inside = d <= np.abs(r1 - r2)
    out[inside] = np.pi * small[inside] ** 2
    part = ~inside & (d < r1 + r2)
    if np.any(part):
        dd, a, b = d[part], r1[part], r2[part]
        c1 = np.clip((dd**2 + a**2 - b**2) / (2 * dd * a), -1.0, 1.0)
        c2 = np.clip((dd**2 + b**2 - a**2) / (2 * dd * b), -1.0, 1.0)
        k = (-dd + a + b) * (dd + a - b) * (dd - a + b) * (dd + a + b)
        out[part] = a**2 * np.arccos(c1) + b**2 * np.arccos(c2) - 0.5 * np.sqrt(
            np.clip(k, 0.0, None))
    return out if out.ndim else float(out)


@dataclass(frozen=True)
class Tube:
    """A chain of overlapping free discs from the start to the goal.

    centres : (K, 2), radii : (K,), metres; ``found`` is False when no disc reached the
    goal (the tube then ends at the disc nearest to it); ``cost`` is the branch's cost;
    ``nodes`` the tree's size.
    """

    centres: np.ndarray
    radii: np.ndarray
    start: np.ndarray
    goal: np.ndarray
    found: bool
    cost: float
    nodes: int

    def contains(self, points, margin: float = 0.0) -> np.ndarray:
        """Whether each point lies in some disc shrunk by ``margin``."""
        p = np.atleast_2d(points)
        d = np.linalg.norm(p[:, None, :] - self.centres[None], axis=2)
        return np.any(d <= self.radii[None] - margin, axis=1)

    def cross_sections(self, margin: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The tube's cross-sections for centres kept ``margin`` inside the discs.

        Returns midpoints ``(M, 2)``, half-widths ``(M,)`` and lateral unit normals
        ``(M, 2)`` (to the left of the direction of travel), ``M = K + 1``: the first disc's
        diameter, the chord of every consecutive pair of shrunk discs (the smaller disc's
        diameter when one holds the other), the last disc's diameter.  Cross-sections ``k``
        and ``k + 1`` lie in shrunk disc ``k``.
        """
        c = self.centres
        rho = np.maximum(self.radii - margin, 0.0)
        k_n = len(c)
        if k_n == 1:
            u = self.goal - c[0]
            nu = np.linalg.norm(u)
            u = u / nu if nu > 0 else np.array([1.0, 0.0])
            n = np.array([-u[1], u[0]])
            return np.array([c[0], c[0]]), np.array([rho[0], rho[0]]), np.array([n, n])
        mids, halves, normals = [], [], []
        edge = np.diff(c, axis=0)
        length = np.linalg.norm(edge, axis=1)
        u = edge / np.maximum(length, 1e-300)[:, None]
        left = np.c_[-u[:, 1], u[:, 0]]
        mids.append(c[0])
        halves.append(rho[0])
        normals.append(left[0])
        for k in range(1, k_n):
            d, r0, r1 = length[k - 1], rho[k - 1], rho[k]
            if d + min(r0, r1) <= max(r0, r1):          # one shrunk disc holds the other
                small = k - 1 if r0 <= r1 else k
                mids.append(c[small])
                halves.append(rho[small])
            else:
                a = (d**2 + r0**2 - r1**2) / (2 * d)
                mids.append(c[k - 1] + a * u[k - 1])
                halves.append(math.sqrt(max(r0**2 - a**2, 0.0)))
            normals.append(left[k - 1])
        mids.append(c[-1])
        halves.append(rho[-1])
        normals.append(left[-1])
        return np.array(mids), np.array(halves), np.array(normals)


def tube_rrt_star(space: FreeSpace, start, goal, *, rng: np.random.Generator,
                  config: TubeConfig | None = None) -> Tube:
    """Tube RRT* from ``start`` to ``goal`` (see the module docstring)."""
    cfg = config or TubeConfig()
    start = np.asarray(start, dtype=float)
    goal = np.asarray(goal, dtype=float)
    x0, x1, y0, y1 = space.bounds
    side = max(x1 - x0, y1 - y0)
    r_max, r_min = cfg.max_radius_share * side, cfg.min_radius_share * side
    norm_length = max(float(np.linalg.norm(goal - start)), 1e-9)
    gap_norm = math.pi * r_max**2

    def radius(x) -> float:
        return float(min(space.clearance(x)[0], r_max))

    tree = Tree(start, data=radius(start))

    def sample():
        return space.sample_free(rng, 1, 0.0, margin=0.0)[0]

    def steer(nearest, x):                                   # TubeSteer
        p, r_near = tree.points[nearest], tree.data[nearest]
        dist = float(np.linalg.norm(x - p))
        if dist < 1e-9:
            return None
        direction = (x - p) / dist
        point = x
        while True:
            r = radius(point)
            if max(r, r_near) >= dist:
                break
            dist = max(r, r_near)
            point = p + dist * direction
        if r < r_min:
            return None
        return point, r

    def near(x, r, nearest):                                  # NearTube
        d = np.linalg.norm(tree.points - x, axis=1)
        return np.flatnonzero(d < cfg.near_overlap * (tree.data + r))

    def edge_cost(nodes, x, r):
        d = np.linalg.norm(tree.points[nodes] - x, axis=1)
        gap = lens_area(d, tree.data[nodes], r) / gap_norm
        return d / norm_length + cfg.gap_weight / (1.0 + gap)

    def edge_free(a, b):
        return space.segments_free(a, b, 0.0, margin=0.0)

    grow_rrt_star(tree, iterations=cfg.iterations, sample=sample, steer=steer, near=near,
                  edge_cost=edge_cost, edge_free=edge_free)
    d_goal = np.linalg.norm(tree.points - goal, axis=1)
    reach = d_goal < np.minimum(tree.data, r_max)
    found = bool(np.any(reach))
    if found:
        idx = np.flatnonzero(reach)
        end = int(idx[np.argmin(tree.cost[idx])])
    else:
        end = int(np.argmin(d_goal))
    branch = tree.path_to(end)
    return Tube(tree.points[branch].copy(), tree.data[branch].copy(), start, goal, found,
                float(tree.cost[end]), tree.size)


class TubeGuidance(SampledPathGuidance):
    """Tube RRT*'s guidance for the closed loop (see the module docstring)."""

    name = "tube"

    def __init__(self, scenario, model, config: TubeConfig | None = None) -> None:
        super().__init__(scenario, model, config or TubeConfig())
        cfg = self.config
        n = scenario.n_robots
        self.spacing = cfg.spacing_radii * model.radius
        self.margin = cfg.footprint_radii * model.radius
        self.lanes = max(1, math.ceil(math.sqrt(n)))
        self.rows = math.ceil(n / self.lanes)
        self.speed = cfg.speed_share * model.v_max
        self.lag_tol = (cfg.lag_horizons * model.v_max * scenario.controller.horizon
                        * model.dt)
        self.tube: Tube | None = None
        self.lead = 0.0
        self.hold_time = 0.0
        self._start_record: dict = {}
        self._failures = 0

    # the tube's coordinates -------------------------------------------------------------

    def _build(self, tube: Tube) -> None:
        mids, halves, normals = tube.cross_sections(self.margin)
        seg = np.linalg.norm(np.diff(mids, axis=0), axis=1)
        self._mids, self._normals = mids, normals
        self._cum = np.concatenate([[0.0], np.cumsum(seg)])
        w_pref = (self.lanes - 1) * self.spacing / 2.0
        self._width = np.minimum(halves, w_pref)             # lateral half-width used
        self.length = float(self._cum[-1])

    def tube_points(self, arc, fraction) -> np.ndarray:
        """Points at arc lengths ``arc`` (N,) of the centre line, lateral ``fraction`` (N,)
        of the (squeezed) cross-section, ``(N, 2)``; clipped to the tube's two ends."""
        k, lam = locate_on_polyline(self._cum, np.diff(self._cum), arc)
        f = np.asarray(fraction, dtype=float)
        a = self._mids[k] + (f * self._width[k])[:, None] * self._normals[k]
        b = self._mids[k + 1] + (f * self._width[k + 1])[:, None] * self._normals[k + 1]
        return a + lam[:, None] * (b - a)

    def references(self, lead: float) -> np.ndarray:
        """Every robot's point when the lead is at arc length ``lead``, ``(N, 2)``: in its
        lane and row inside the tube, then on the straight line to its target point."""
        arc = lead - self.row * self.spacing
        pts = self.tube_points(arc, self.fraction)
        beyond = arc - self.length
        out = beyond > 0
        if np.any(out):
            gap = self.targets[out] - self.exits[out]
            dist = np.linalg.norm(gap, axis=1)
            step = np.minimum(beyond[out], dist)
            direction = np.divide(gap, dist[:, None], out=np.zeros_like(gap),
                                  where=dist[:, None] > 0)
            pts[out] = self.exits[out] + step[:, None] * direction
        return pts

    # the protocol ---------------------------------------------------------------------------

    def start(self, positions) -> None:
        sc, cfg = self.scenario, self.config
        n = len(positions)
        rng = np.random.default_rng(sc.swarm.seed)
        x0, x1, y0, y1 = sc.workspace.bounds
        r_min = cfg.min_radius_share * max(x1 - x0, y1 - y0)
        start = self.space.nearest_free(np.mean(positions, axis=0), r_min)
        goal = swarm_goal(sc, self.space, r_min)
        tube = tube_rrt_star(self.space, start, goal, rng=rng, config=cfg)
        self._failures += 0 if tube.found else 1
        self.tube = tube
        self._build(tube)
        # the block: lanes across, rows behind the lead, staged inside the tube's start
        slots = [(r, c) for r in range(self.rows)
                 for c in range(min(self.lanes, n - r * self.lanes))]
        row = np.array([r for r, _ in slots], dtype=float)
        per_row = np.array([min(self.lanes, n - r * self.lanes) for r, _ in slots])
        lane = np.array([c for _, c in slots], dtype=float) + (self.lanes - per_row) / 2.0
        frac = (2.0 * lane / (self.lanes - 1) - 1.0) if self.lanes > 1 else np.zeros(n)
        self.lead = (self.rows - 1) * self.spacing
        self.row, self.fraction = row, frac
        staging = self.tube_points(self.lead - row * self.spacing, frac)
        perm = assign(positions, staging)                 # robot i takes slot perm[i]
        self.row, self.fraction = row[perm], frac[perm]
        self.exits = self.tube_points(np.full(n, self.length), self.fraction)
        targets = sample_targets(sc, n, radius=self.model.radius, rng=rng,
                                 visible_from=tube.centres[-1])
        self.targets = targets[assign(self.exits, targets)]
        self._start_record = {"tube": {"centres": tube.centres.tolist(),
                                       "radii": tube.radii.tolist(), "found": tube.found,
                                       "cost": tube.cost, "nodes": tube.nodes,
                                       "length_m": self.length}}

    def step(self, p_now, macro_step: int) -> GuidedStep:
        cfg, model = self.config, self.model
        t0 = time.perf_counter()
        dt = model.dt
        steps = max(1, int(round(cfg.period / dt)))
        n_points = steps + self.scenario.controller.horizon
        here = self.references(self.lead)
        gap = np.linalg.norm(p_now - here, axis=1)
        lag = float(gap.max())
        held = lag > self.lag_tol and self.hold_time < cfg.hold_limit
        self.hold_time = self.hold_time + steps * dt if held else 0.0
        speed = 0.0 if held else self.speed
        t_plan = time.perf_counter() - t0
        t1 = time.perf_counter()
        leads = self.lead + speed * dt * np.arange(n_points + 1)
        wanted = np.stack([self.references(s) for s in leads])      # (S + 1, N, 2)
        # A robot behind its point pursues it: its waypoint at time tau is at most
        # chase_share * v_max * tau from where it is (a reference it can follow; a point
        # metres away would make the DMPC ask for more than the model can do).
        reach = cfg.chase_share * model.v_max * dt * np.arange(n_points + 1)
        offset = wanted - p_now[None]
        dist = np.linalg.norm(offset, axis=2)
        shrink = np.minimum(1.0, np.divide(reach[:, None], dist, out=np.ones_like(dist),
                                           where=dist > 0))
        waypoints = p_now[None] + shrink[:, :, None] * offset
        chasing = gap > self.lag_tol
        self.lead = float(leads[steps])
        failures, self._failures = self._failures, 0
        record = {"macro_step": macro_step, "held": bool(held), "lag_m": lag,
                  "lead_arc_m": float(self.lead), "chasing": int(chasing.sum()),
                  # robots in no disc (also those still gathering or already past the end)
                  "outside_tube": int(np.sum(~self.tube.contains(p_now))),
                  "planned": gaussian_record(waypoints[steps]), **self._start_record}
        self._start_record = {}
        return GuidedStep(waypoints, steps, dt, record, failures, t_plan,
                          time.perf_counter() - t1)

    def observe(self, positions) -> int:
        return 0


def make_guidance(scenario, model, config=None) -> TubeGuidance:
    """Tube RRT*'s guidance (``--method tube``); ``config`` a LoopConfig (unused) or None."""
    return TubeGuidance(scenario, model)

"""FC: multi-robot formation control in a convex region along a sampled path (ref. [19]).

After Alonso-Mora, Montijano, Nägeli, Hilliges, Schwager and Rus, "Distributed multi-robot
formation control in dynamic environments" (Autonomous Robots 43, 2019), the paper's FC
baseline.  The swarm is one formation: a template shape (a grid of ``lanes x rows`` slots)
with parameters centre ``t``, scale ``s`` (the spacing between neighbouring slots, metres)
and orientation ``theta``.  Every re-plan (``FCConfig.period`` seconds):

1. **Global reference.**  An RRT* path (:mod:`crover_opt.baselines.sampling`, greedily
   shortcut) from the swarm's centroid to the target's mean, inflated by the preferred
   formation's radius (by the most squeezed formation's half-width when the wide path does
   not exist); the formation's goal is the path point ``speed * (period + DMPC horizon)``
   ahead of its progress.
2. **Largest obstacle-free convex region** (:func:`convex_region`): IRIS (Deits & Tedrake)
   -- separating lines tangent to an inflating ellipse, then the maximum-volume inscribed
   ellipse of the polygon (Drake's ``HPolyhedron.MaximumVolumeInscribedEllipsoid``, the SDP
   step of ``pydrake.geometry.optimization.Iris``) -- with [19]'s modification: every line
   keeps the current formation's footprint and the goal direction on the free side (when
   the tangent line would cut them, the line through the obstacle's point closest to them,
   normal to the connecting segment, takes its place).  So the previous formation is always
   a feasible point of the next optimisation.
3. **Formation optimisation** (:func:`optimise_formation`): for every template (square,
   narrow, narrower) and orientation candidate, a QP in ``(t, s)`` -- distance to the goal,
   deviation from the preferred spacing, orientation and shape penalties -- subject to all
   slots' discs lying in the region (linear in ``(t, s)`` at fixed ``theta``); the best of
   them wins.  The formation squeezes (smaller ``s``) or reshapes (fewer lanes, turned), it
   never splits.
4. **Slots to robots** by the minimum total squared distance (CAPT); each robot's DMPC
   tracks the straight line to its slot (the same controller as C-ROVER's).

Simplifications, and why:

* [19] optimises the orientation within SCP and the region in 4-D position-time space
  (dynamic obstacles); here the obstacles are static, so the region is planar and the
  orientation is a discrete set of candidates (eight headings, mod pi since the templates
  are symmetric), each candidate an exact convex QP -- a global optimum over the grid
  instead of a local SCP optimum.
* The region and formation are computed centrally (the consensus of [19] gives every robot
  the same data; the answer is the same).
* [19]'s region contains the robots' convex hull; here it contains the planned
  formation's footprint (its slots' discs) and the goal direction, which the robots track.
  The formation waits (holds its progress) while any robot is farther from where it
  should be than it travels in a DMPC horizon, for at most ``hold_limit`` seconds at a
  time, so that one blocked robot cannot freeze the swarm for ever.  At the start the
  robots first gather into the formation (its footprint is a few metres; the start GMM
  spans 140 m).
* At the path's end the formation is released: every robot goes straight to a point of
  its own in the target area (drawn from the target mixture, visible from the formation,
  matched by CAPT), as the paper's FC delivers the swarm to the target distribution.

The RRT*, the targets and hence the whole run are seeded from ``swarm.seed``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.ops import nearest_points

from ..guidance import GuidedStep, gaussian_record
from .sampling import (
    RRTStarConfig,
    SampledPathGuidance,
    assign,
    locate_on_polyline,
    rrt_star_path,
    sample_targets,
    swarm_goal,
)

__all__ = ["FCConfig", "Template", "Formation", "ConvexRegion", "convex_region",
           "optimise_formation", "FormationGuidance", "make_guidance"]


@dataclass(frozen=True)
class FCConfig:
    """FC's settings (none of them is the paper's; each is scaled to the robot).

    spacing_radii, min_spacing_radii : preferred and smallest slot spacing, robot radii
    footprint_radii : each slot's disc of this many radii must lie in the convex region
    speed_share : the formation's speed along the path, share of the robots' top speed
    chase_share : top speed of a robot catching up with its slot, share of the top speed
    period : seconds between re-plans (a macro step)
    lag_horizons : the formation holds while a robot is farther from where it should be
        than it travels at top speed in this many DMPC horizons
    hold_limit : seconds of holding after which the formation moves on anyway
    region_iterations : IRIS iterations at most; region_tolerance: relative growth of the
        ellipse's area below which IRIS stops
    weights : (goal, scale, heading, shape, switch, turn) of the formation cost
    headings : orientation candidates per re-plan (spread over pi)
    max_turn : largest change of orientation per re-plan, radians
    """

    spacing_radii: float = 8.0
    min_spacing_radii: float = 3.0
    footprint_radii: float = 1.5
    speed_share: float = 0.6
    chase_share: float = 0.9
    period: float = 1.0
    lag_horizons: float = 1.0
    hold_limit: float = 90.0
    region_iterations: int = 8
    region_tolerance: float = 0.02
    weights: tuple = (1.0, 1.0, 0.3, 0.2, 0.05, 0.05)
    headings: int = 8
    max_turn: float = math.pi / 4
    rrt: RRTStarConfig = field(default_factory=RRTStarConfig)


# ------------------------------------------------------------------------- formations

@dataclass(frozen=True)
class Template:
    """A grid of ``lanes`` slots across the heading and ``rows`` along it, unit spacing.

    points : (N, 2) slot coordinates in the formation's frame (x along the heading),
        centred on the grid's bounding box; the last row is partly filled, centred
    hull : (<= 4, 2) corners of the bounding box (every slot lies in their hull)
    """

    lanes: int
    rows: int
    points: np.ndarray
    hull: np.ndarray

    @classmethod
    def grid(cls, n: int, lanes: int) -> Template:
        lanes = max(1, min(int(lanes), n))
        rows = math.ceil(n / lanes)
        pts = []
        for r in range(rows):
            in_row = min(lanes, n - r * lanes)
            offset = (lanes - in_row) / 2.0
            for c in range(in_row):
                pts.append(((rows - 1) / 2.0 - r, c + offset - (lanes - 1) / 2.0))
        hx, hy = (rows - 1) / 2.0, (lanes - 1) / 2.0
        hull = np.unique(np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]]), axis=0)
        return cls(lanes, rows, np.array(pts, dtype=float), hull)

    @property
    def half_width(self) -> float:
        """Half the extent across the heading at unit spacing."""
        return (self.lanes - 1) / 2.0

    @property
    def circumradius(self) -> float:
        return float(np.max(np.linalg.norm(self.hull, axis=1)))


def templates_for(n: int) -> tuple[Template, ...]:
    """Square, narrow (half the lanes) and narrower (a quarter) grids for ``n`` slots."""
    square = math.ceil(math.sqrt(n))
    lanes = sorted({max(1, square), max(1, math.ceil(square / 2)),
                    max(1, math.ceil(square / 4))}, reverse=True)
    return tuple(Template.grid(n, k) for k in lanes)


def _rotation(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


@dataclass(frozen=True)
class Formation:
    """A template placed in the plane: centre (metres), spacing (metres), heading (rad)."""

    template: int
    centre: np.ndarray
    spacing: float
    theta: float

    def slots(self, templates) -> np.ndarray:
        """The slots' positions, ``(N, 2)``."""
        pts = templates[self.template].points
        return self.centre + self.spacing * pts @ _rotation(self.theta).T

    def hull(self, templates) -> np.ndarray:
        """The corners of the slots' bounding box, ``(<= 4, 2)``."""
        pts = templates[self.template].hull
        return self.centre + self.spacing * pts @ _rotation(self.theta).T

    def record(self, templates) -> dict:
        t = templates[self.template]
        return {"lanes": t.lanes, "rows": t.rows, "centre": self.centre.tolist(),
                "spacing_m": float(self.spacing), "theta_rad": float(self.theta)}


# ------------------------------------------------------------------- convex region (IRIS)

@dataclass(frozen=True)
class ConvexRegion:
    """``{x : A x <= b}`` (rows of unit norm) with its inscribed ellipse
    ``{C u + d : |u| <= 1}``; ``kept`` is whether every separating line kept the given
    points (inflated by the given radius) on the free side."""

    A: np.ndarray
    b: np.ndarray
    C: np.ndarray
    d: np.ndarray
    iterations: int
    kept: bool
    failures: int = 0

    def contains(self, points, margin: float = 0.0) -> np.ndarray:
        p = np.atleast_2d(points)
        return np.all(p @ self.A.T <= self.b - margin + 1e-9, axis=1)

    @property
    def ellipse_area(self) -> float:
        return float(math.pi * abs(np.linalg.det(self.C)))

    def vertices(self) -> np.ndarray:
        """The polygon's corners (counter-clockwise), ``(m, 2)``."""
        from scipy.spatial import HalfspaceIntersection

        hs = HalfspaceIntersection(np.c_[self.A, -self.b], self.d)
        pts = hs.intersections
        c = pts.mean(axis=0)
        return pts[np.argsort(np.arctan2(pts[:, 1] - c[1], pts[:, 0] - c[0]))]


def _closest_to_origin(vertices: np.ndarray) -> np.ndarray:
    """The point of a convex polygon (vertices in order) closest to the origin."""
    a = vertices
    b = np.roll(vertices, -1, axis=0)
    e = b - a
    t = np.clip(-np.einsum("ij,ij->i", a, e) / np.maximum(np.einsum("ij,ij->i", e, e),
                                                           1e-300), 0.0, 1.0)
    q = a + t[:, None] * e
    # inside (the origin left of every counter-clockwise edge): the origin itself
    cross = e[:, 0] * (-a[:, 1]) - e[:, 1] * (-a[:, 0])
    if np.all(cross >= 0) or np.all(cross <= 0):
        return np.zeros(2)
    return q[np.argmin(np.einsum("ij,ij->i", q, q))]


def convex_region(obstacles, bounds, keep, *, keep_radius: float = 0.0,
                  keep_inside: bool = True, iterations: int = 8,
                  tolerance: float = 0.02) -> ConvexRegion:
    """A large obstacle-free convex polygon containing ``keep`` (IRIS with [19]'s change).

    IRIS (Deits & Tedrake 2014) from a circle of radius 0.01 m at the centroid of ``keep``
    (Drake's start): per iteration, the obstacles in order of their distance in the
    ellipse's metric each get the line tangent to the inflated ellipse at their closest
    point, unless an earlier line already excludes them; then the maximum-volume inscribed
    ellipse of the polygon (Drake's SDP).  With ``keep_inside`` ([19]), a tangent line that
    would cut the hull of ``keep`` inflated by ``keep_radius`` is replaced by the line through
    the obstacle's point nearest that hull, normal to the segment joining them; the area
    can then shrink between iterations, so the iterate with the largest ellipse is
    returned.  With ``keep_inside=False`` this is Drake's ``Iris``.

    Parameters
    ----------
    obstacles : convex Polygons
    bounds : (xmin, xmax, ymin, ymax), the domain
    keep : (k, 2) points whose hull, inflated by ``keep_radius``, must lie in the region
        (the formation's footprint and its goal); it must be clear of the obstacles by
        more than ``keep_radius``
    iterations, tolerance : IRIS stops after ``iterations`` or when the ellipse's area grew
        by less than ``tolerance`` (relative)
    """
    from pydrake.geometry.optimization import HPolyhedron

    keep = np.atleast_2d(np.asarray(keep, dtype=float))
    x0, x1, y0, y1 = bounds
    dom_a = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    dom_b = np.array([x1, -x0, y1, -y0])
    verts = [np.asarray(o.vertices, dtype=float) for o in obstacles]
    shapes = [o.to_shapely() for o in obstacles]
    hull_shape = shapely.MultiPoint(keep).convex_hull
    d = keep.mean(axis=0)
    C = 0.01 * np.eye(2)
    area = math.pi * np.linalg.det(C)
    best = None
    failures, done = 0, 0
    for done in range(1, iterations + 1):  # noqa: B007 (the count is returned)
        c_inv = np.linalg.inv(C)
        closest = [_closest_to_origin((v - d) @ c_inv.T) for v in verts]
        order = np.argsort([float(y @ y) for y in closest])
        rows, offs = [dom_a], [dom_b]
        excluded = np.zeros(len(verts), dtype=bool)
        kept = True
        for j in order:
            if excluded[j]:
                continue
            y = closest[j]
            if not np.any(y):     # the ellipse's centre in an obstacle: no tangent line
                continue
            x = C @ y + d
            a = c_inv.T @ y
            a /= np.linalg.norm(a)
            off = float(a @ x)
            if np.max(keep @ a) + keep_radius > off + 1e-9:
                if keep_inside:
                    # [19]: the line through the obstacle's point nearest the footprint
                    p_obs, p_keep = nearest_points(shapes[j], hull_shape)
                    gap = np.array(p_obs.coords[0]) - np.array(p_keep.coords[0])
                    dist = float(np.linalg.norm(gap))
                    # (touching counts: the last formation may lie flush on a side)
                    if dist > 1e-12 and dist >= keep_radius - 1e-9:
                        a = gap / dist
                        off = float(a @ np.array(p_obs.coords[0]))
                    else:
                        kept = False
                else:
                    kept = False
            rows.append(a[None, :])
            offs.append(np.array([off]))
            excluded |= np.array([np.min(v @ a) >= off - 1e-9 for v in verts])
        A, b = np.vstack(rows), np.concatenate(offs)
        try:
            ellipse = HPolyhedron(A, b).MaximumVolumeInscribedEllipsoid()
        except RuntimeError:
            failures += 1
            break
        C_new, d_new = np.linalg.inv(ellipse.A()), ellipse.center()
        area_new = math.pi * abs(np.linalg.det(C_new))
        grown = (area_new - area) / max(area, 1e-300)
        C, d, area = C_new, d_new, area_new
        if best is None or area > best[-1] or not keep_inside:
            best = (A, b, C, d, kept, area)
        if grown < tolerance:
            break
    if best is None:                  # the first SDP failed: the domain alone
        return ConvexRegion(dom_a, dom_b, C, d, done, False, failures)
    A, b, C, d, kept, _ = best
    return ConvexRegion(A, b, C, d, done, kept, failures)


# ------------------------------------------------------------------ formation optimisation

def _wrap_half_turn(angle):
    """An angle mod pi into [-pi/2, pi/2) (the templates look the same turned by pi)."""
    return (np.asarray(angle) + math.pi / 2) % math.pi - math.pi / 2


def optimise_formation(region: ConvexRegion, templates, goal, heading: float, *,
                       spacing: tuple[float, float], inflation: float,
                       previous: Formation | None, weights, headings: int = 8,
                       max_turn: float = math.pi / 4, scale: float = 1.0
                       ) -> tuple[Formation | None, float, int]:
    """The best formation inside ``region``: ``(formation or None, cost, QPs solved)``.

    For each template and candidate heading the QP in ``z = (t_x, t_y, s)``

        min  w_g |t - goal|^2 / scale^2 + w_s ((s - s_pref) / s_pref)^2
        s.t. a_i . (t + s R(theta) v) <= b_i - inflation   every region row i, hull corner v
             s_min <= s <= s_pref

    plus the constant penalties of the heading (``w_h`` times its squared deviation from
    ``heading``, in quarter turns), of the shape (``w_shape`` per halving of the lanes),
    of a template switch and of the turn from the previous heading.
    """
    from pydrake.solvers import ClarabelSolver, MathematicalProgram

    w_goal, w_scale, w_head, w_shape, w_switch, w_turn = weights
    s_min, s_pref = spacing
    goal = np.asarray(goal, dtype=float)
    cands = heading + np.arange(headings) * math.pi / headings
    if previous is not None:
        cands = np.append(cands, previous.theta)
        cands = cands[np.abs(_wrap_half_turn(cands - previous.theta)) <= max_turn + 1e-9]
    cands = np.unique(np.round(cands, 12))
    solver = ClarabelSolver()
    square = templates[0].lanes
    best, best_cost, solved = None, np.inf, 0
    # in the shifted variables z - (goal, s_pref) the cost has no constant (the solver's
    # tolerances are relative to the objective's size)
    origin = np.array([goal[0], goal[1], s_pref])
    q = np.diag([2 * w_goal / scale**2, 2 * w_goal / scale**2, 2 * w_scale / s_pref**2])
    for k, tpl in enumerate(templates):
        shape_cost = w_shape * math.log2(square / tpl.lanes)
        if previous is not None and k != previous.template:
            shape_cost += w_switch
        for theta in cands:
            corners = tpl.hull @ _rotation(float(theta)).T            # (m, 2)
            rows = np.vstack([np.c_[region.A, region.A @ v] for v in corners])
            ub = np.tile(region.b - inflation, len(corners))
            prog = MathematicalProgram()
            z = prog.NewContinuousVariables(3, "z")
            prog.AddLinearConstraint(rows, np.full(len(ub), -np.inf), ub - rows @ origin, z)
            prog.AddBoundingBoxConstraint([-np.inf, -np.inf, s_min - s_pref],
                                          [np.inf, np.inf, 0.0], z)
            prog.AddQuadraticCost(q, np.zeros(3), 0.0, z, is_convex=True)
            result = solver.Solve(prog)
            solved += 1
            if not result.is_success():
                continue
            sol = origin + result.GetSolution(z)
            if np.max(rows @ sol - ub) > 1e-6:
                continue
            cost = float(result.get_optimal_cost()) + shape_cost
            cost += w_head * float(_wrap_half_turn(theta - heading) / (math.pi / 2)) ** 2
            if previous is not None:
                cost += w_turn * float(_wrap_half_turn(theta - previous.theta)
                                       / (math.pi / 4)) ** 2
            if cost < best_cost:
                best_cost = cost
                best = Formation(k, sol[:2].copy(), float(sol[2]), float(theta))
    return best, best_cost, solved


# --------------------------------------------------------------------------- the guidance

class FormationGuidance(SampledPathGuidance):
    """FC's guidance for the closed loop (see the module docstring)."""

    name = "fc"

    def __init__(self, scenario, model, config: FCConfig | None = None) -> None:
        super().__init__(scenario, model, config or FCConfig())
        cfg = self.config
        r = model.radius
        self.s_pref = cfg.spacing_radii * r
        self.s_min = cfg.min_spacing_radii * r
        self.inflation = cfg.footprint_radii * r
        self.templates = templates_for(scenario.n_robots)
        self.horizon_s = scenario.controller.horizon * model.dt
        self.span = cfg.period + self.horizon_s         # seconds a plan's waypoints cover
        self.speed = cfg.speed_share * model.v_max
        self.lag_tol = cfg.lag_horizons * model.v_max * self.horizon_s
        self.path = None
        self.formation: Formation | None = None
        self.progress = 0.0
        self.hold_time = 0.0
        self.released = False
        self.targets = None
        self._ends = None
        self._start_failures = 0
        self._start_record: dict = {}

    # the path ---------------------------------------------------------------------------

    def _path_point(self, s: float) -> tuple[np.ndarray, float]:
        """The path's point at arc length ``s`` and the heading there."""
        pts = self.path.points
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        k, lam = locate_on_polyline(cum, seg, s)
        k, lam = int(k), float(lam)
        direction = pts[k + 1] - pts[k]
        return pts[k] + lam * direction, math.atan2(direction[1], direction[0])

    def start(self, positions) -> None:
        cfg, sc = self.config, self.scenario
        rng = np.random.default_rng(sc.swarm.seed)
        narrow = self.templates[-1]
        wide = self.templates[0]
        c_min = narrow.half_width * self.s_min + self.inflation
        c_pref = wide.circumradius * self.s_pref + self.inflation
        start = self.space.nearest_free(np.mean(positions, axis=0), c_min)
        path = None
        for clearance in (c_pref, c_min):
            goal = swarm_goal(sc, self.space, clearance)
            path = rrt_star_path(self.space, self.space.nearest_free(start, clearance), goal,
                                 clearance=clearance, rng=rng, config=cfg.rrt)
            if path.found:
                break
        if not path.found:
            self._start_failures += 1
        self.path = path
        self.rng = rng
        heading = self._path_point(0.0)[1]
        origin = path.points[0]
        region = convex_region(self.obstacles, sc.workspace.bounds, origin[None],
                               iterations=cfg.region_iterations,
                               tolerance=cfg.region_tolerance)
        formation, _, _ = optimise_formation(
            region, self.templates, origin, heading, spacing=(self.s_min, self.s_pref),
            inflation=self.inflation, previous=None, weights=cfg.weights,
            headings=cfg.headings, max_turn=cfg.max_turn, scale=self.speed * self.span)
        if formation is None:        # no room even for the narrowest: place it anyway
            self._start_failures += 1
            formation = Formation(len(self.templates) - 1, origin, self.s_min, heading)
        self.formation = formation
        slots = formation.slots(self.templates)
        self._ends = slots[assign(positions, slots)]
        self._start_record = {"path": path.points.tolist(), "path_length_m": path.length,
                              "path_clearance_m": path.clearance, "path_found": path.found}

    # one re-plan --------------------------------------------------------------------------

    def _forward_point(self, goal: np.ndarray) -> np.ndarray:
        """The farthest point toward ``goal`` whose hull with the formation's footprint is
        clear of the obstacles by the inflation (bisection)."""
        hull = self.formation.hull(self.templates)
        union = self.space.union

        def clear(p):
            if union is None:
                return True
            shape = shapely.MultiPoint(np.vstack([hull, p])).convex_hull
            return not shapely.dwithin(shape, union, self.inflation)

        centre = self.formation.centre
        if clear(goal):
            return goal
        lo, hi = 0.0, 1.0
        for _ in range(12):
            mid = 0.5 * (lo + hi)
            if clear(centre + mid * (goal - centre)):
                lo = mid
            else:
                hi = mid
        return centre + lo * (goal - centre)

    def step(self, p_now, macro_step: int) -> GuidedStep:
        cfg, model = self.config, self.model
        t0 = time.perf_counter()
        dt = model.dt
        steps = max(1, int(round(cfg.period / dt)))
        n_points = steps + self.scenario.controller.horizon
        # How far the robots are behind: the last plan's slots were to be reached after
        # ``span`` seconds at the formation's speed; ``period`` later a robot in formation
        # is within the speed times the rest of the span of its slot.
        remaining = self.speed * (self.span - steps * dt)
        lag = float(np.max(np.linalg.norm(p_now - self._ends, axis=1)) - remaining)
        lag = max(lag, 0.0)
        held = lag > self.lag_tol and self.hold_time < cfg.hold_limit
        if held:
            self.hold_time += steps * dt
        else:
            self.hold_time = 0.0
            self.progress = min(self.progress + self.speed * steps * dt, self.path.length)
        failures = self._start_failures
        self._start_failures = 0
        record = {"macro_step": macro_step, "held": bool(held), "lag_m": lag,
                  "path_progress_m": float(self.progress), **self._start_record}
        self._start_record = {}
        at_end = self.progress >= self.path.length - 1e-9
        if not self.released and at_end and not held:
            self.released = True
            self.targets = sample_targets(self.scenario, len(p_now), radius=model.radius,
                                          rng=self.rng, visible_from=self.formation.centre)
        if self.released:
            ends = self.targets[assign(p_now, self.targets)]
            t_plan = time.perf_counter() - t0
            t1 = time.perf_counter()
            waypoints = _lines(p_now, ends, self.span, cfg.chase_share * model.v_max, dt,
                               n_points)
            self._ends = ends
            record.update(released=True, planned=gaussian_record(ends))
            return GuidedStep(waypoints, steps, dt, record, failures, t_plan,
                              time.perf_counter() - t1)
        goal, heading = self._path_point(self.progress + self.speed * self.span)
        forward = self._forward_point(goal)
        keep = np.vstack([self.formation.hull(self.templates), forward])
        region = convex_region(self.obstacles, self.scenario.workspace.bounds, keep,
                               keep_radius=self.inflation, iterations=cfg.region_iterations,
                               tolerance=cfg.region_tolerance)
        formation, cost, n_qps = optimise_formation(
            region, self.templates, goal, heading, spacing=(self.s_min, self.s_pref),
            inflation=self.inflation, previous=self.formation, weights=cfg.weights,
            headings=cfg.headings, max_turn=cfg.max_turn, scale=self.speed * self.span)
        failures += region.failures
        if formation is None:        # cannot happen while the region keeps the footprint
            formation = self.formation
            failures += 1
        self.formation = formation
        slots = formation.slots(self.templates)
        ends = slots[assign(p_now, slots)]
        t_plan = time.perf_counter() - t0
        t1 = time.perf_counter()
        waypoints = _lines(p_now, ends, self.span, cfg.chase_share * model.v_max, dt,
                           n_points)
        self._ends = ends
        record.update(released=False, formation=formation.record(self.templates),
                      cost=float(cost), qps=n_qps, state=gaussian_record(slots),
                      region={"A": region.A.tolist(), "b": region.b.tolist(),
                              "iterations": region.iterations, "kept": region.kept})
        return GuidedStep(waypoints, steps, dt, record, failures, t_plan,
                          time.perf_counter() - t1)

    def observe(self, positions) -> int:
        return 0


def _lines(p_now, ends, span: float, v_cap: float, dt: float, n_points: int) -> np.ndarray:
    """Waypoints ``(n_points + 1, N, 2)`` every ``dt``: each robot on the straight line to
    its end point, arriving after ``span`` seconds or at ``v_cap``, whichever is later."""
    gap = ends - p_now
    dist = np.linalg.norm(gap, axis=1)
    direction = np.divide(gap, dist[:, None], out=np.zeros_like(gap),
                          where=dist[:, None] > 0)
    speed = np.minimum(dist / span, v_cap)
    travel = np.minimum(speed[None, :] * dt * np.arange(n_points + 1)[:, None], dist[None, :])
    return p_now[None] + travel[:, :, None] * direction[None]


def make_guidance(scenario, model, config=None) -> FormationGuidance:
    """FC's guidance (``--method fc``); ``config`` a LoopConfig (unused) or None."""
    return FormationGuidance(scenario, model)

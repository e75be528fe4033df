"""PC: predictive control without a macroscopic layer (the paper's PC baseline [11, 12]).

Every robot gets a goal of its own, drawn from the target mixture (non-overlapping, off the
circles below) and assigned by a minimum-total-distance matching; its predictive controller
(the same DMPC of eq. (12), linearised, as C-ROVER's) tracks the straight line toward that
goal at 90 % of the top speed, re-planned every second.  As the paper says of PC:

* **circle obstacles**: each convex piece of the map is replaced by its smallest enclosing
  circle, given to the controller as the 32-gon around it (the circles cover the
  obstacles, so they close gaps narrower than their bulge: the paper's "robots block
  passage corners" in scenario 2);
* **soft collision constraints**: the ORCA rows (robot-robot) and the circles' rows may be
  violated at a price (``SOFT_COLLISION_WEIGHT`` per metre, a slack for each kind,
  micro/fast_dmpc.py), and none of C-ROVER's hard safety (buffered-Voronoi rows, the
  first-move filter) is applied: in a crowd robots touch and are pushed into obstacles,
  which the metrics show (negative ``min_dij_m``, ``min_dio_m``), as in the paper's
  Table II.

A predictive controller heading straight for its goal stalls where the goal lies behind a
circle or beyond the corner where two circles overlap; the controller resolves this the way
distributed predictive planners usually do, by a right-hand rule (here Bug2 around the
union of the circles, :meth:`TargetPointGuidance._resolve_deadlocks`).  That is our
addition: the paper does not say how its PC leaves such deadlocks, and without one 36 % of
25 robots on scenario1 never arrive.  Where the circles close a passage (scenario 2) the
union has no way through it, and the robots go round the union without arriving.

There is no macroscopic planning, so ``t_p`` is only the assignment at the start.
"""

from __future__ import annotations

import itertools
import time

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..geometry import Polygon
from ..guidance import GuidedStep
from ..scenario import sample_start_positions

__all__ = ["TargetPointGuidance", "circle_cover", "COVER_CELL", "trace_union_boundary",
           "union_boundary_point"]

# None: one enclosing circle per convex piece; a side in metres: a finer grid cover.
COVER_CELL = None
# Sides of the polygon that stands in for each circle: with 12 the flat faces hold a robot
# whose goal is behind them; with 32 the robots slide round (scenario1, 25 robots).
CIRCLE_SIDES = 32
# Price per metre of violating the robot-robot rows, and the obstacle rows (the DMPC's soft
# collision constraints, micro/fast_dmpc.py).  Measured with the Bug2 rule on scenario1,
# 25 robots, start seeds 0-2 (scripts/pc_weight_sweep.py): 300 lets robots drive through
# the circles (min d_io -16.5 m); 1000, 3000 and 10000 keep them out (min d_io 0.031 m)
# and all 9 runs arrive, but 1000 and 10000 let pairs touch (worst min d_ij -0.036 and
# -0.009 m); 3000 keeps them apart (0.015 m).  The paper's PC is safe at 25 robots and
# loses safety from 250 on (Table II): 3000 is the price that reproduces the former.
SOFT_COLLISION_WEIGHT = 3000.0
# Seconds between re-plans of the straight-line references.
REPLAN_PERIOD = 1.0
# Share of the top speed the references ask for.
SPEED_SHARE = 0.9
# Deadlock resolution (right-hand rule, see TargetPointGuidance._resolve_deadlocks).
DEADLOCK_SPEED_SHARE = 0.1
DEADLOCK_WINDOW = 5          # re-plans
# A circle within this many re-plan travels of a robot counts as touching it (Bug2's
# leaving rule in TargetPointGuidance._resolve_deadlocks).
FOLLOW_REACH = 1.0
# A circle-following robot's reference runs this many robot radii outside the circle
# through the corners of the polygon that stands for it (or where the robot is, if
# farther): clear of the polygon by more than the controller's inflated radius
# (1.1 radii), so that the references never lead into the obstacle rows.  (Measured on
# scenario1, 25 robots: references on the circle itself, 2 radii out, ran inside the
# 32-gons' corners, which stick out 0.145 m on a 30 m circle; 3 of 25 robots stood still
# against the polygons, facing them.)
FOLLOW_OFFSET = 2.0


def circle_cover(obstacles, cell: float | None = None) -> list[tuple[np.ndarray, float]]:
    """Circles ``(centre, radius)`` whose union covers every obstacle.

    ``cell`` None: the smallest circle enclosing each convex piece (the paper's circular
    obstacles).  Otherwise each piece is cut by a square grid of that side and every part
    gets the circle about its vertex centroid through its farthest vertex (a finer cover).
    """
    import shapely
    from shapely.geometry import box

    circles = []
    for poly in obstacles:
        shape = poly.to_shapely()
        if cell is None:
            disc = shapely.minimum_bounding_circle(shape)
            centre = np.array(disc.centroid.coords[0])
            radius = float(np.max(np.linalg.norm(poly.vertices - centre, axis=1)))
            circles.append((centre, radius))
            continue
        x0, y0, x1, y1 = shape.bounds
        for x in np.arange(x0, x1, cell):
            for y in np.arange(y0, y1, cell):
                part = shape.intersection(box(x, y, min(x + cell, x1), min(y + cell, y1)))
                if part.area > 0:
                    corners = np.array(part.exterior.coords)[:-1]
                    c = corners.mean(axis=0)
                    circles.append((c, float(np.max(np.linalg.norm(corners - c, axis=1)))))
    return circles


def circle_polygons(circles, sides: int = CIRCLE_SIDES) -> tuple[Polygon, ...]:
    """Each circle as the regular polygon circumscribing it (it contains the circle)."""
    angles = 2 * np.pi * np.arange(sides) / sides
    scale = 1.0 / np.cos(np.pi / sides)
    return tuple(Polygon.from_vertices(c + r * scale * np.c_[np.cos(angles), np.sin(angles)])
                 for c, r in circles)


def union_boundary_point(centres, radii, p) -> tuple[int, np.ndarray]:
    """The point of the boundary of the union of the discs ``(centres, radii)`` nearest to
    ``p`` (outside or inside the union), and the disc along whose rim the boundary runs on
    from it clockwise.

    The nearest boundary point is the radial projection of ``p`` on some rim that no other
    disc covers, or a corner where two rims cross outside every third disc.
    """
    centres, radii, p = np.asarray(centres, float), np.asarray(radii, float), np.asarray(p, float)
    best = (np.inf, -1, p)

    def uncovered(x, skip):
        d = np.linalg.norm(centres - x, axis=1) - radii
        d[list(skip)] = np.inf
        return np.all(d >= -_EPS * (1.0 + radii))

    for k, (c, r) in enumerate(zip(centres, radii, strict=True)):
        u = p - c
        norm = np.linalg.norm(u)
        q = c + r * (u / norm if norm > 0 else np.array([1.0, 0.0]))
        if uncovered(q, {k}) and np.linalg.norm(q - p) < best[0]:
            best = (np.linalg.norm(q - p), k, q)
    for k, j in itertools.combinations(range(len(radii)), 2):
        for x in _crossings(centres[k], radii[k], centres[j], radii[j]):
            if uncovered(x, {k, j}) and np.linalg.norm(x - p) < best[0]:
                u = (x - centres[k]) / radii[k]
                leaves = np.array([u[1], -u[0]]) @ (x - centres[j]) > 0   # k's cw tangent
                best = (np.linalg.norm(x - p), k if leaves else j, x)
    return best[1], best[2]


def trace_union_boundary(centres, radii, k, point, lengths) -> np.ndarray:
    """Points at the arc ``lengths`` (from 0, increasing) along the boundary of the union of
    the discs, clockwise (the union on the right), from ``point`` on the rim of disc ``k``.

    Along disc k's rim the boundary runs until the rim enters another disc; there (a corner
    of the union) it turns onto that disc's rim.
    """
    centres, radii = np.asarray(centres, float), np.asarray(radii, float)
    lengths = np.asarray(lengths, float)
    out = np.empty((len(lengths), 2))
    theta = _angle(point - centres[k])
    done, i = 0.0, 0
    for _ in range(2 * len(radii) + 2):
        span, nxt = 2 * np.pi, -1            # clockwise angle to the first entry
        for j in range(len(radii)):
            entry = _entry_angle(centres[k], radii[k], centres[j], radii[j]) if j != k else None
            if entry is None:
                continue
            delta = (theta - entry) % (2 * np.pi)
            if delta > 2 * np.pi - _EPS:
                delta = 0.0
            if delta < span:
                span, nxt = delta, j
        end = done + span * radii[k]
        while i < len(lengths) and (lengths[i] <= end or nxt < 0):
            angle = theta - (lengths[i] - done) / radii[k]
            out[i] = centres[k] + radii[k] * np.array([np.cos(angle), np.sin(angle)])
            i += 1
        if i == len(lengths):
            return out
        theta_corner = theta - span
        corner = centres[k] + radii[k] * np.array([np.cos(theta_corner), np.sin(theta_corner)])
        done, k = end, nxt
        theta = _angle(corner - centres[k])
    out[i:] = out[i - 1] if i else point     # cannot happen for discs in general position
    return out


_EPS = 1e-9


def _angle(v) -> float:
    return float(np.arctan2(v[1], v[0]))


def _crossings(c1, r1, c2, r2) -> list[np.ndarray]:
    """The points where two circles' rims cross (none if they do not)."""
    e = c2 - c1
    d = float(np.linalg.norm(e))
    if not abs(r1 - r2) < d < r1 + r2:
        return []
    a = (r1 * r1 - r2 * r2 + d * d) / (2 * d)
    h = np.sqrt(max(r1 * r1 - a * a, 0.0))
    e = e / d
    n = np.array([-e[1], e[0]])
    return [c1 + a * e + h * n, c1 + a * e - h * n]


def _entry_angle(c1, r1, c2, r2) -> float | None:
    """The angle on circle 1 where its rim, run clockwise, enters disc 2 (None: never)."""
    e = c2 - c1
    d = float(np.linalg.norm(e))
    if not abs(r1 - r2) < d < r1 + r2:
        return None
    half = np.arccos(np.clip((r1 * r1 - r2 * r2 + d * d) / (2 * d * r1), -1.0, 1.0))
    return _angle(e) + half


class TargetPointGuidance:
    """Straight-line references toward assigned target points (the loop's guidance), with
    PC's controller: soft collision rows, no hard safety filter."""

    name = "pc"
    kappa = None

    def __init__(self, scenario, model, *, cell: float | None = COVER_CELL,
                 sides: int = CIRCLE_SIDES,
                 soft_collision_weight: float = SOFT_COLLISION_WEIGHT) -> None:
        from ..micro.controller import ControlConfig
        from ..micro.dmpc import DMPCConfig

        self.scenario, self.model = scenario, model
        self.circles = circle_cover(scenario.convex_obstacles, cell)
        self.sides = sides
        self.obstacles = circle_polygons(self.circles, sides)
        self.control = ControlConfig(dmpc=DMPCConfig(horizon=scenario.controller.horizon),
                                     hard_safety=False,
                                     soft_collision_weight=soft_collision_weight)
        self.targets = None
        self._history = None                    # (positions, goal distances) per re-plan
        self._following = None                  # the circle each robot follows, or -1
        self._hit = None

    def start(self, positions) -> None:
        sw = self.scenario.swarm
        # goals off the circles, which the robots cannot enter (off the map's obstacles
        # only, a goal inside a circle would be unreachable)
        points = sample_start_positions(sw.target, len(positions), self.model.radius,
                                        self.scenario.workspace, self.obstacles,
                                        seed=sw.seed + 1)
        if points is None:   # a crowded target: overlapping points are still targets
            points = sw.target.sample(len(positions), seed=sw.seed + 1)
        cost = np.linalg.norm(positions[:, None, :] - points[None, :, :], axis=2)
        rows, cols = linear_sum_assignment(cost)
        self.targets = np.empty_like(positions)
        self.targets[rows] = points[cols]

    def step(self, p_now, macro_step: int) -> GuidedStep:
        t0 = time.perf_counter()
        dt = self.model.dt
        steps = max(1, int(round(REPLAN_PERIOD / dt)))
        period = dt
        n_points = steps + self.scenario.controller.horizon + 1
        gap = self.targets - p_now
        dist = np.linalg.norm(gap, axis=1)
        direction = np.divide(gap, dist[:, None], out=np.zeros_like(gap),
                              where=dist[:, None] > 0)
        following = self._resolve_deadlocks(p_now, dist, direction)
        arc = SPEED_SHARE * self.model.v_max * dt * np.arange(n_points)[:, None]
        travel = np.minimum(arc, dist[None, :])
        waypoints = p_now[None] + travel[:, :, None] * direction[None]
        for i in np.nonzero(following >= 0)[0]:   # along the circles' union, clockwise
            centres, radii = self._grown(p_now[i])
            k, point = union_boundary_point(centres, radii, p_now[i])
            self._following[i] = k
            waypoints[:, i] = trace_union_boundary(centres, radii, k, point, arc[:, 0])
        return GuidedStep(waypoints, steps, period, None, 0, 0.0, time.perf_counter() - t0)

    def _grown(self, p):
        """The circles through the polygons' corners grown by the offset a follower at ``p``
        keeps from them: its own distance to the nearest one, within ``FOLLOW_OFFSET`` robot
        radii and the touching reach, so that its references start where it is and never
        run into any polygon."""
        centres = np.array([c for c, _ in self.circles])
        # the circles through the polygons' corners (circle_polygons)
        radii = np.array([r for _, r in self.circles]) / np.cos(np.pi / self.sides)
        gap = np.min(np.linalg.norm(p - centres, axis=1) - radii)
        offset = np.clip(gap, FOLLOW_OFFSET * self.model.radius,
                         FOLLOW_REACH * self.model.v_max * REPLAN_PERIOD)
        return centres, radii + offset

    def _resolve_deadlocks(self, p_now, dist, direction):
        """Deadlock resolution by the right-hand rule (Bug2 around the circles' union).

        A robot heading for its goal is blocked when, over the last ``DEADLOCK_WINDOW``
        re-plans, it got closer to its goal by less than ``DEADLOCK_SPEED_SHARE`` of its top
        speed while a circle lies in its way (within the touching reach, its goal's direction
        pointing into the circle): Bug2's hit.  A robot held up by other robots alone (a
        crowd at the goals) is not blocked; it waits for them.  A blocked robot follows the
        boundary of the union of the circles clockwise (:func:`trace_union_boundary`), so
        that where two circles overlap it turns at their corner instead of being led into
        the lens between them.  It leaves (Bug2's rule) once it is closer to its goal than
        where it was blocked and the straight line to its goal crosses no circle (leaving
        while the line only leads away from the circles within reach sent robots along
        one circle's rim into the corner where the next circle, just out of reach, begins:
        scenario1, 25 robots).  Without any of this, a robot whose goal lies straight
        behind a circle pushes into it forever (measured: 36 % of 25 robots on scenario1).
        """
        if not self.circles:
            return np.full(len(p_now), -1)
        if self._history is None:
            self._history = []
            self._following = np.full(len(p_now), -1)
            self._hit = np.full(len(p_now), np.inf)   # distance to the goal when blocked
        self._history = (self._history + [dist.copy()])[-(DEADLOCK_WINDOW + 1):]
        centres = np.array([c for c, _ in self.circles])
        radial = p_now[:, None, :] - centres[None]                  # (N, C, 2)
        gap = np.linalg.norm(radial, axis=2) - np.array([r for _, r in self.circles])
        touching = gap < FOLLOW_REACH * self.model.v_max * REPLAN_PERIOD
        into = np.einsum("ij,icj->ic", direction, radial) < 0.0
        in_way = np.any(touching & into, axis=1)
        if len(self._history) > DEADLOCK_WINDOW:
            slow = DEADLOCK_SPEED_SHARE * self.model.v_max * REPLAN_PERIOD * DEADLOCK_WINDOW
            blocked = ((self._following < 0) & (self._history[0] - dist < slow)
                       & (dist > self.model.radius) & in_way)
            self._following[blocked] = np.argmin(np.where(touching, gap, np.inf)[blocked],
                                                 axis=1)
            self._hit[blocked] = dist[blocked]
        free = (self._following >= 0) & (dist < self._hit) & ~self._line_crosses(p_now)
        self._following[free] = -1
        self._hit[free] = np.inf
        if np.any(free):   # a robot heading for its goal again gets a whole new window
            for d in self._history:
                d[free] = dist[free]
        return self._following.copy()

    def _line_crosses(self, p_now) -> np.ndarray:
        """Robots whose straight line to their goal crosses some circle (Bug2's m-line is
        not free yet)."""
        centres = np.array([c for c, _ in self.circles])
        radii = np.array([r for _, r in self.circles])
        seg = self.targets - p_now                                   # (N, 2)
        length_sq = np.maximum(np.sum(seg * seg, axis=1), 1e-300)
        rel = centres[None] - p_now[:, None]                          # (N, C, 2)
        s = np.clip(np.einsum("icj,ij->ic", rel, seg) / length_sq[:, None], 0.0, 1.0)
        nearest = p_now[:, None] + s[..., None] * seg[:, None]
        return np.any(np.linalg.norm(nearest - centres[None], axis=2) < radii[None], axis=1)

    def observe(self, positions) -> int:
        return 0


def make_guidance(scenario, model, config=None) -> TargetPointGuidance:
    """PC's guidance (``--method pc``)."""
    return TargetPointGuidance(scenario, model)

"""PC (crover_opt.baselines.pc) against independent references: the circle cover, the goal
matching, the straight references, and Bug2 around the union of the circles (brute-force
boundaries of the union, the lens of two overlapping circles)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import shapely
from shapely.geometry import Point

from crover_opt.baselines import pc
from crover_opt.baselines.pc import (
    TargetPointGuidance,
    circle_cover,
    circle_polygons,
    trace_union_boundary,
    union_boundary_point,
)
from crover_opt.micro.models import model_for_robot
from crover_opt.scenario import load_scenario


@pytest.fixture(scope="module")
def scenario1():
    return load_scenario("scenario1", robots=25)


def _random_discs(rng, n):
    """``n`` discs whose union is connected (each one overlaps an earlier one)."""
    centres, radii = [rng.uniform(-5, 5, 2)], [rng.uniform(2, 6)]
    while len(radii) < n:
        k = rng.integers(len(radii))
        r = rng.uniform(2, 6)
        direction = rng.normal(size=2)
        d = rng.uniform(0.5, 0.95) * (radii[k] + r)
        centres.append(centres[k] + d * direction / np.linalg.norm(direction))
        radii.append(r)
    return np.array(centres), np.array(radii)


def _union(centres, radii):
    return shapely.union_all([Point(c).buffer(r, quad_segs=512)
                              for c, r in zip(centres, radii, strict=True)])


def _outer_boundary_distance(points, union):
    ring = shapely.LinearRing(union.exterior.coords)
    return np.array([ring.distance(Point(p)) for p in points])


def test_union_boundary_follower_stays_on_the_union_boundary_and_goes_round_it():
    """Reference: shapely's union of finely drawn discs.  Traced points are on the union's
    outer boundary (never inside any disc), a whole perimeter brings the tracer back to its
    start, and it runs clockwise (the union on its right)."""
    rng = np.random.default_rng(1)
    for _ in range(20):
        centres, radii = _random_discs(rng, int(rng.integers(2, 6)))
        union = _union(centres, radii)
        if union.geom_type != "Polygon" or len(union.interiors):
            continue                      # a hole: the tracer may follow either rim
        start = rng.uniform(-20, 20, 2)
        k, point = union_boundary_point(centres, radii, start)
        perimeter = union.exterior.length
        lengths = np.linspace(0.0, perimeter, 400)
        path = trace_union_boundary(centres, radii, k, point, lengths)
        inside = np.linalg.norm(path[:, None] - centres[None], axis=2) - radii[None]
        assert np.all(inside.min(axis=1) > -1e-6)                    # in no disc
        assert np.all(_outer_boundary_distance(path, union) < 1e-3)  # on the boundary
        step = np.linalg.norm(np.diff(path, axis=0), axis=1)
        assert np.all(step <= np.diff(lengths) + 1e-9)                # a continuous path
        assert np.linalg.norm(path[-1] - path[0]) < 1e-2               # round once
        x, y = path[:, 0], path[:, 1]
        assert np.sum(x[:-1] * y[1:] - x[1:] * y[:-1]) < 0             # clockwise


def test_union_boundary_point_is_the_nearest_point_of_the_boundary():
    rng = np.random.default_rng(2)
    for _ in range(20):
        centres, radii = _random_discs(rng, int(rng.integers(2, 5)))
        union = _union(centres, radii)
        boundary = union.boundary
        for p in rng.uniform(-15, 15, (5, 2)):
            k, q = union_boundary_point(centres, radii, p)
            assert abs(np.linalg.norm(q - centres[k]) - radii[k]) < 1e-9   # on disc k's rim
            assert boundary.distance(Point(q)) < 1e-3
            assert np.linalg.norm(q - p) == pytest.approx(boundary.distance(Point(p)),
                                                          abs=1e-3)


def _guidance(scenario1, circles, here, goal):
    model = model_for_robot(scenario1.swarm.robot, dt=scenario1.controller.dt)
    guidance = TargetPointGuidance(scenario1, model)
    guidance.circles = circles
    guidance.targets = np.atleast_2d(goal)
    return guidance


def test_pc_robot_in_the_lens_of_two_circles_is_led_out_round_their_union(scenario1):
    """Two overlapping circles (as scenario1's pairs of obstacles), a robot stalled in the
    lens between them with its goal beyond: its references leave the lens by the nearer
    corner and then run outside both circles; it keeps following until the straight line
    to its goal is clear of both."""
    west, east = (np.array([100.0, 80.0]), 6.0), (np.array([110.0, 80.0]), 6.0)
    here = np.array([105.0, 1.0 + 80.0])              # in both discs, nearer the top corner
    goal = np.array([105.0, 80.0 - 20.0])             # straight through the lens, south
    guidance = _guidance(scenario1, [west, east], here, goal)
    for _ in range(pc.DEADLOCK_WINDOW + 1):
        step = guidance.step(here[None], 0)
    assert guidance._following[0] >= 0
    w = step.waypoints[:, 0]
    centres = np.array([west[0], east[0]])
    gap = np.linalg.norm(w[:, None] - centres[None], axis=2) - 6.0
    assert np.all(gap[1:].min(axis=1) > 0)            # every reference outside both
    assert w[1, 1] > here[1]                          # out by the top corner, the nearer
    # going clockwise round the union from the top corner leads over the east circle
    assert w[-1, 0] > 105.0
    # on the east circle's far side, line to the goal still through it: keep following
    side = east[0] + np.array([6.5, 0.0])
    guidance.step(side[None], 1)
    assert guidance._following[0] >= 0
    # below the union, the line to the goal clear: head for the goal again
    below = np.array([112.0, 80.0 - 7.0])
    guidance.step(below[None], 2)
    assert guidance._following[0] == -1


def test_pc_robot_held_up_by_robots_alone_does_not_follow_a_circle(scenario1):
    """A robot that makes no progress with no circle in its way (a crowd at the goals)
    keeps heading for its goal instead of following some distant circle (scenario1: one
    such robot left its goal and went round the whole map)."""
    far = (np.array([100.0, 80.0]), 6.0)
    here = np.array([150.0, 80.0])
    guidance = _guidance(scenario1, [far], here, here + np.array([1.0, 0.0]))
    for _ in range(pc.DEADLOCK_WINDOW + 3):
        guidance.step(here[None], 0)
    assert guidance._following[0] == -1
    # the same stall with the circle in the way: blocked
    guidance = _guidance(scenario1, [far], np.array([93.5, 80.0]), np.array([120.0, 80.0]))
    for _ in range(pc.DEADLOCK_WINDOW + 1):
        guidance.step(np.array([[93.5, 80.0]]), 0)
    assert guidance._following[0] == 0


def test_pc_follower_references_clear_the_polygons(scenario1):
    """A follower's references keep off the 32-gon standing for the circle (its corners
    stick out of the circle) by more than the controller's inflated robot radius."""
    model = model_for_robot(scenario1.swarm.robot, dt=scenario1.controller.dt)
    centre, radius = np.array([100.0, 80.0]), 30.0
    polygon = circle_polygons([(centre, radius)])[0].to_shapely()
    here = centre + np.array([-(radius + 0.01), 0.0])   # against a face of the polygon
    guidance = _guidance(scenario1, [(centre, radius)], here, centre + [radius + 20.0, 0])
    for _ in range(pc.DEADLOCK_WINDOW + 1):
        step = guidance.step(here[None], 0)
    clearance = [polygon.exterior.distance(Point(p)) for p in step.waypoints[1:, 0]]
    assert min(clearance) > 1.1 * model.radius
    assert not any(polygon.contains(Point(p)) for p in step.waypoints[1:, 0])


def test_circle_cover_contains_every_obstacle(scenario1):
    rng = np.random.default_rng(0)
    for cell in (None, 5.0):
        circles = circle_cover(scenario1.convex_obstacles, cell)
        centres = np.array([c for c, _ in circles])
        radii = np.array([r for _, r in circles])
        for poly in scenario1.convex_obstacles:
            x0, y0, x1, y1 = poly.to_shapely().bounds
            pts = rng.uniform([x0, y0], [x1, y1], size=(2000, 2))
            pts = pts[poly.contains(pts)]
            d = np.linalg.norm(pts[:, None, :] - centres[None], axis=2)
            assert np.all((d <= radii[None] + 1e-9).any(axis=1))
        # each polygon stands for its circle from outside: the circle's points are inside
        for (c, r), poly in zip(circles, circle_polygons(circles), strict=True):
            ang = np.linspace(0, 2 * np.pi, 97)
            ring = c + 0.999 * r * np.c_[np.cos(ang), np.sin(ang)]
            assert np.all(poly.contains(ring))


def test_pc_assignment_is_a_minimum_matching():
    sc = load_scenario("uav_lab", robots=6)
    model = model_for_robot(sc.swarm.robot, dt=sc.controller.dt)
    g = TargetPointGuidance(sc, model)
    start = sc.start_positions
    g.start(start)
    targets = g.targets
    ours = np.linalg.norm(start - targets, axis=1).sum()
    brute = min(np.linalg.norm(start - targets[list(perm)], axis=1).sum()
                for perm in itertools.permutations(range(len(start))))
    assert ours == pytest.approx(brute, abs=1e-12)


def test_pc_waypoints_head_straight_for_the_target():
    sc = load_scenario("uav_lab", robots=4)
    model = model_for_robot(sc.swarm.robot, dt=sc.controller.dt)
    g = TargetPointGuidance(sc, model)
    g.start(sc.start_positions)
    step = g.step(sc.start_positions, 0)
    w = step.waypoints
    assert np.allclose(w[0], sc.start_positions)
    moves = np.linalg.norm(np.diff(w, axis=0), axis=2)
    assert np.all(moves <= 0.9 * model.v_max * step.period + 1e-12)
    gap = g.targets - sc.start_positions
    for i in range(4):   # collinear with start and target, never past the target
        rel = w[:, i] - sc.start_positions[i]
        cross = rel[:, 0] * gap[i, 1] - rel[:, 1] * gap[i, 0]
        assert np.allclose(cross, 0.0, atol=1e-9)
        assert np.all(np.linalg.norm(rel, axis=1) <= np.linalg.norm(gap[i]) + 1e-12)


def test_cli_pc_run_writes_the_contract(tmp_path):
    import json

    from crover_opt.cli import main

    out = tmp_path / "pc"
    status = main(["run", "uav_lab", "--robots", "4", "--method", "pc", "--out", str(out),
                   "--quiet", "--max-time", "3"])
    assert status == 3                      # the time bound: a partial run
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["method"] == "pc" and metrics["stopped"] == "max_time"
    # no macroscopic layer: the whole t_p is the guidance's bookkeeping, no planning (a
    # structural check: a wall-clock bound failed on a loaded machine)
    assert metrics["t_p_s"] == metrics["t_p_estimation_s"]


def test_pc_blocked_robot_follows_the_circle_clockwise_and_leaves_by_bug2(scenario1):
    """A robot that makes no progress in front of a circle gets references along the
    circle's rim, clockwise; once closer to its goal than where it was blocked, with the
    goal's direction leading away from the circles, it heads for the goal again."""
    from crover_opt.baselines import pc

    model = model_for_robot(scenario1.swarm.robot, dt=scenario1.controller.dt)
    guidance = TargetPointGuidance(scenario1, model)
    centre, radius = np.array([100.0, 80.0]), 5.0
    guidance.circles = [(np.array([100.0, 20.0]), 3.0), (centre, radius)]
    east = 1
    here = centre + np.array([-(radius + 0.3), 0.0])    # on the circle's west side
    goal = centre + np.array([radius + 20.0, 0.0])      # straight behind it
    guidance.targets = goal[None]
    for _ in range(pc.DEADLOCK_WINDOW + 1):             # no progress for a whole window
        step = guidance.step(here[None], 0)
    assert guidance._following[0] == east
    rel = step.waypoints[:, 0] - centre
    angle = np.unwrap(np.arctan2(rel[:, 1], rel[:, 0]))
    assert np.all(np.diff(angle) < 0)                   # clockwise
    np.testing.assert_allclose(np.linalg.norm(rel[1:], axis=1),
                               np.linalg.norm(here - centre), rtol=1e-9)
    # past the circle's far side, closer to the goal: the straight line again
    beyond = centre + np.array([radius + 1.0, -1.0])
    step = guidance.step(beyond[None], 1)
    assert guidance._following[0] == -1
    direction = step.waypoints[-1, 0] - beyond
    cos = direction @ (goal - beyond) / np.linalg.norm(direction) / np.linalg.norm(goal - beyond)
    assert cos == pytest.approx(1.0)


def test_pc_controller_keeps_soft_rows_and_no_filter(scenario1):
    model = model_for_robot(scenario1.swarm.robot, dt=scenario1.controller.dt)
    control = TargetPointGuidance(scenario1, model).control
    assert control.hard_safety is False and control.soft_collision_weight > 0

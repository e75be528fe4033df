"""The shared sampling planner of the FC and Tube baselines against independent references."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import shapely
from scipy.sparse.csgraph import dijkstra

from crover_opt.baselines.sampling import (
    FreeSpace,
    Tree,
    assign,
    grow_rrt_star,
    rrt_star_path,
    sample_targets,
    swarm_goal,
)
from crover_opt.geometry import union_signed_distance
from crover_opt.scenario import load_scenario


@pytest.fixture(scope="module", params=["scenario1", "scenario2"])
def space_of(request):
    sc = load_scenario(request.param, robots=25)
    return sc, FreeSpace(sc.workspace.bounds, sc.obstacles)


def _brute_clearance_along(space, points, step=0.05):
    """The smallest obstacle clearance of points every ``step`` metres along a polyline."""
    samples = []
    for a, b in zip(points[:-1], points[1:], strict=True):
        k = max(2, int(np.ceil(np.linalg.norm(b - a) / step)) + 1)
        samples.append(a + np.linspace(0.0, 1.0, k)[:, None] * (b - a))
    pts = np.concatenate(samples)
    return union_signed_distance(pts, space.obstacles), pts


def test_clearance_is_the_exact_signed_distance(space_of):
    sc, space = space_of
    pts = np.random.default_rng(1).uniform([0, 0], [200, 160], size=(3000, 2))
    # GEOS's distance and the package's own polygon distance agree to rounding
    assert np.allclose(space.clearance(pts), union_signed_distance(pts, sc.obstacles),
                       atol=1e-9)


def test_segments_free_against_dense_sampling(space_of):
    _, space = space_of
    rng = np.random.default_rng(2)
    a = rng.uniform([0, 0], [200, 160], size=(400, 2))
    b = a + rng.normal(scale=25.0, size=a.shape)
    clearance = 2.0
    ok = space.segments_free(a, b, clearance, margin=0.0)
    inside = space.inside(a) & space.inside(b)
    for i in range(len(a)):
        if not inside[i]:
            assert not ok[i]
            continue
        sd, _ = _brute_clearance_along(space, np.array([a[i], b[i]]), step=0.01)
        if ok[i]:            # every sampled point keeps the clearance
            assert sd.min() >= clearance - 1e-9
        else:                # a sample within 1 cm of the segment's closest point dips below
            assert sd.min() < clearance + 0.01


def test_rrt_star_path_is_clear_and_seeded(space_of):
    sc, space = space_of
    start = sc.start_positions.mean(axis=0)
    clearance = 2.5
    goal = swarm_goal(sc, space, clearance)
    path = rrt_star_path(space, start, goal, clearance=clearance, rng=np.random.default_rng(0))
    assert path.found
    assert np.allclose(path.points[0], start) and np.allclose(path.points[-1], goal)
    sd, pts = _brute_clearance_along(space, path.points)
    assert sd.min() >= clearance - 1e-9
    assert np.all(space.inside(pts, clearance - 1e-9))
    assert path.length == pytest.approx(np.linalg.norm(np.diff(path.points, axis=0),
                                                       axis=1).sum(), rel=1e-12)
    again = rrt_star_path(space, start, goal, clearance=clearance,
                          rng=np.random.default_rng(0))
    other = rrt_star_path(space, start, goal, clearance=clearance,
                          rng=np.random.default_rng(1))
    assert np.array_equal(again.points, path.points)        # a seed fixes the run
    assert not np.array_equal(other.points, path.points)    # another seed is another run


def _visibility_shortest(space, start, goal, eps=1e-4):
    """Exact shortest path length among the polygons (clearance 0): Dijkstra on the
    visibility graph of start, goal and the obstacle corners pushed ``eps`` outward."""
    nodes = [start, goal]
    for o in space.obstacles:
        v, n = o.vertices, len(o.vertices)
        for k in range(n):
            a = (v[k - 1] - v[k]) / np.linalg.norm(v[k - 1] - v[k])
            b = (v[(k + 1) % n] - v[k]) / np.linalg.norm(v[(k + 1) % n] - v[k])
            out = -(a + b)
            if np.linalg.norm(out) > 1e-12:
                p = v[k] + eps * out / np.linalg.norm(out)
                if space.is_free(p, 0.0, margin=0.0)[0]:
                    nodes.append(p)
    pts = np.array(nodes)
    i, j = np.triu_indices(len(pts), 1)
    ok = space.segments_free(pts[i], pts[j], 0.0, margin=0.0)
    w = np.zeros((len(pts), len(pts)))
    w[i[ok], j[ok]] = w[j[ok], i[ok]] = np.linalg.norm(pts[i[ok]] - pts[j[ok]], axis=1)
    return dijkstra(w, indices=0)[1]


def test_rrt_star_length_against_the_visibility_graph(space_of):
    sc, space = space_of
    start = sc.start_positions.mean(axis=0)
    goal = swarm_goal(sc, space, 0.0)
    best = _visibility_shortest(space, start, goal)
    for seed in range(3):
        path = rrt_star_path(space, start, goal, clearance=0.0,
                             rng=np.random.default_rng(seed))
        # never shorter than the true shortest path (up to the corners' 1e-4 m push);
        # 2000 samples of RRT* plus shortcutting land within 15 % of it (measured: 0.5-10 %,
        # the worst when the tree's best branch passes the central block on the other side)
        assert path.length >= best - 1e-3
        assert path.length <= 1.15 * best


def test_tree_costs_are_path_costs_after_rewiring():
    # a plain RRT* in an empty square: every node's cost is its branch's length
    space = FreeSpace((0, 10, 0, 10), ())
    rng = np.random.default_rng(4)
    tree = Tree(np.array([1.0, 1.0]))
    grow_rrt_star(
        tree, iterations=600, sample=lambda: rng.uniform(0, 10, 2),
        steer=lambda k, x: (tree.points[k] + (x - tree.points[k]) * min(
            1.0, 1.0 / max(np.linalg.norm(x - tree.points[k]), 1e-12)), 0.0),
        near=lambda x, data, k: tree.within(x, 1.5),
        edge_cost=lambda nodes, x, data: np.linalg.norm(tree.points[nodes] - x, axis=1),
        edge_free=lambda a, b: space.segments_free(a, b, 0.0, margin=0.0))
    assert tree.size > 500
    for k in range(tree.size):
        branch = tree.path_to(k)
        assert branch[0] == 0                                 # no cycles, rooted
        length = np.linalg.norm(np.diff(tree.points[branch], axis=0), axis=1).sum()
        assert tree.cost[k] == pytest.approx(length, abs=1e-9)
        # in free space RRT* is never longer than twice the straight line here
        assert tree.cost[k] <= 2 * np.linalg.norm(tree.points[k] - tree.points[0]) + 1.5


def test_assign_is_a_minimum_squared_matching():
    rng = np.random.default_rng(5)
    a, b = rng.uniform(size=(6, 2)), rng.uniform(size=(6, 2))
    perm = assign(a, b)
    ours = np.sum((a - b[perm]) ** 2)
    brute = min(np.sum((a - b[list(p)]) ** 2) for p in itertools.permutations(range(6)))
    assert sorted(perm) == list(range(6))
    assert ours == pytest.approx(brute, abs=1e-12)


def test_sample_targets_are_in_the_target_area_apart_and_visible(space_of):
    sc, space = space_of
    radius = sc.swarm.robot.radius
    origin = swarm_goal(sc, space, 1.0)
    pts = sample_targets(sc, 60, radius=radius, rng=np.random.default_rng(6),
                         visible_from=origin)
    target = sc.swarm.target
    assert len(pts) == 60
    assert np.all(target.mahalanobis(pts).min(axis=1) <= sc.swarm.reach_mahalanobis - 0.5)
    assert np.all(union_signed_distance(pts, sc.obstacles) >= 2 * radius)
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    d[np.diag_indices(60)] = np.inf
    assert d.min() >= 3 * radius
    lines = shapely.linestrings(np.stack([np.broadcast_to(origin, pts.shape), pts], axis=1))
    union = shapely.union_all([o.to_shapely() for o in sc.obstacles])
    assert np.all(shapely.distance(lines, union) >= radius - 1e-9)


def test_locate_on_polyline_against_walking_the_corners():
    """Segment and fraction against a brute-force walk along the corners, with a
    zero-length segment and arcs beyond both ends."""
    from crover_opt.baselines.sampling import locate_on_polyline

    pts = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 0.0], [3.0, 4.0], [0.0, 8.0]])
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    arcs = np.linspace(-1.0, cum[-1] + 1.0, 97)
    k, lam = locate_on_polyline(cum, seg, arcs)
    got = pts[k] + lam[:, None] * (pts[k + 1] - pts[k])
    for a, g in zip(arcs, got, strict=True):
        left, p = float(np.clip(a, 0.0, cum[-1])), pts[0]
        for i in range(len(seg)):
            if seg[i] == 0:
                continue
            step = min(left, seg[i])
            p = pts[i] + step / seg[i] * (pts[i + 1] - pts[i])
            left -= step
            if left <= 0:
                break
        np.testing.assert_allclose(g, p, atol=1e-12)
    assert np.all((lam >= 0) & (lam <= 1))

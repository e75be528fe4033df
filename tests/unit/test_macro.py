"""Macroscopic planner: GC set (eq. 21), transport graph, flow paths, OptiGMM, EstGMM."""

from __future__ import annotations

import heapq

import numpy as np
import pytest
import shapely
from scipy.optimize import minimize

from crover_opt.geometry import Polygon, union_signed_distance
from crover_opt.gmm import GaussianMixture, w2_squared_pairwise
from crover_opt.macro import discretization as disc
from crover_opt.macro.discretization import GCSet, build_gc_set, grid_means
from crover_opt.macro.estimation import est_gmm, initial_gmm, outlier_threshold
from crover_opt.macro.flow import flow_paths
from crover_opt.macro.optigmm import kkt_residual, solve_optigmm
from crover_opt.macro.problem import build_macro_problem, stay_flows
from crover_opt.macro.transport import (
    build_transport_graph,
    congested_cost_to_go,
    cost_to_go,
    gc_packing,
    segments_clear,
    straggler_paths,
)
from crover_opt.scenario import load_scenario


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("CROVER_CACHE_DIR", str(tmp_path / "cache"))
    disc._MEMORY_CACHE.clear()


def eq21_objective(sigma, a):
    """tr(A S) - log det S in the three free entries (s11, s22, s12)."""
    s11, s22, s12 = sigma
    det = s11 * s22 - s12**2
    if det <= 0:
        return 1e30  # outside the PSD cone (finite, so finite differences stay finite)
    return a[0, 0] * s11 + a[1, 1] * s22 + 2 * a[0, 1] * s12 - np.log(det)


# ------------------------------------------------------------------------- discretisation

def test_grid_is_the_papers_320_means():
    means = grid_means((0, 200, 0, 160), 10.0)
    assert len(means) == 320
    assert set(np.unique(means[:, 0])) == set(np.arange(5, 200, 10.0))
    assert set(np.unique(means[:, 1])) == set(np.arange(5, 160, 10.0))


def test_gcs_near_obstacles_are_removed():
    s = load_scenario("scenario1")
    gcs = build_gc_set(s.workspace.bounds, s.convex_obstacles, spacing=10.0, kappa=5.0)
    assert gcs.size + len(gcs.removed) == 320
    assert np.all(union_signed_distance(gcs.means, s.obstacles) >= 2.5)
    assert np.all(union_signed_distance(gcs.removed, s.obstacles) < 2.5)


def test_eq21_without_active_bounds_is_a_inverse():
    rng = np.random.default_rng(0)
    a = []
    for _ in range(20):
        m = rng.normal(size=(2, 2))
        a.append(m @ m.T + 0.5 * np.eye(2))  # A^-1 well inside the bounds below
    a = np.array(a)
    cov = disc.risk_aware_covariances(a, lb=1e-3, ub=1e3)
    np.testing.assert_allclose(cov, np.linalg.inv(a), rtol=1e-5, atol=1e-7)


def test_eq21_with_active_bounds_is_a_kkt_point():
    """One obstacle: A has rank one, so the upper bound is active along the wall."""
    lb, ub = 0.01, 4.0
    n = np.array([0.6, 0.8])
    a = np.array([5.0 * np.outer(n, n), 50.0 * np.eye(2), np.zeros((2, 2))])
    cov = disc.risk_aware_covariances(a, lb, ub)
    for k in range(3):
        s11, s22, s12 = cov[k, 0, 0], cov[k, 1, 1], cov[k, 0, 1]
        det = s11 * s22 - s12**2
        grad = np.array([a[k, 0, 0] - s22 / det, a[k, 1, 1] - s11 / det,
                         2 * a[k, 0, 1] + 2 * s12 / det])
        # Relative stationarity: each partial derivative is a difference of two terms.
        term_size = np.array([abs(a[k, 0, 0]) + s22 / det, abs(a[k, 1, 1]) + s11 / det,
                              2 * abs(a[k, 0, 1]) + 2 * abs(s12) / det])
        x = np.array([s11, s22, s12])
        lo, hi = np.array([lb, lb, -ub]), np.array([ub, ub, ub])
        for g, xi, l, h, size in zip(grad, x, lo, hi, term_size, strict=True):
            scale = max(1.0, size)
            if xi <= l + 1e-6 * max(1, abs(l)):
                assert g >= -1e-5 * scale          # at the lower bound: may only push down
            elif xi >= h - 1e-6 * max(1, abs(h)):
                assert g <= 1e-5 * scale           # at the upper bound: may only push up
            else:
                assert abs(g) <= 1e-5 * scale      # interior: stationary
        # An independent local solver on the same three-variable problem agrees.
        ref = minimize(eq21_objective, x0=[1.0, 1.0, 0.0], args=(a[k],), method="L-BFGS-B",
                       bounds=list(zip(lo, hi, strict=True)), options={"ftol": 1e-14,
                                                                       "gtol": 1e-12})
        assert eq21_objective(x, a[k]) <= ref.fun + 1e-7
    np.testing.assert_allclose(cov[1], np.eye(2) / 50.0, rtol=1e-5)  # interior: A^-1
    np.testing.assert_allclose(cov[2], ub * np.eye(2), rtol=1e-6, atol=1e-6)  # kappa = 0


def test_kappa_zero_gives_circles_and_kappa_shrinks_near_walls():
    s = load_scenario("narrow_passages")
    flat = build_gc_set(s.workspace.bounds, s.convex_obstacles, spacing=1.0, kappa=0.0)
    np.testing.assert_allclose(flat.covariances, np.broadcast_to(np.eye(2), flat.covariances.shape),
                               rtol=1e-6, atol=1e-6)
    aware = build_gc_set(s.workspace.bounds, s.convex_obstacles, spacing=1.0, kappa=5.0)
    in_passage = np.nonzero(np.all(np.isclose(aware.means, [15.5, 4.5]), axis=1))[0]
    assert len(in_passage) == 1
    c = aware.covariances[in_passage[0]]
    assert c[1, 1] < 0.05 and c[0, 0] > 5 * c[1, 1]  # thin across the passage, long along it


def test_gc_set_is_cached_in_memory_and_on_disk(tmp_path):
    s = load_scenario("scenario1")
    first = build_gc_set(s.workspace.bounds, s.convex_obstacles, spacing=10.0, kappa=5.0)
    assert build_gc_set(s.workspace.bounds, s.convex_obstacles, spacing=10.0,
                        kappa=5.0) is first
    disc._MEMORY_CACHE.clear()
    again = build_gc_set(s.workspace.bounds, s.convex_obstacles, spacing=10.0, kappa=5.0)
    assert again is not first
    np.testing.assert_array_equal(again.covariances, first.covariances)
    assert list((tmp_path / "cache").glob("gcset-*.npz"))


# ------------------------------------------------------------------------------ transport

@pytest.fixture(scope="module")
def scenario2_graph():
    s = load_scenario("scenario2")
    gcs = build_gc_set(s.workspace.bounds, s.convex_obstacles, spacing=10.0, kappa=5.0,
                       cache=False)
    return s, build_transport_graph(gcs, s.swarm.target, 15.0, s.convex_obstacles)


def dijkstra_reference(n_nodes, edges, source, *, directed=False):
    adj = [[] for _ in range(n_nodes)]
    for a, b, w in edges:
        adj[a].append((b, w))
        if not directed:
            adj[b].append((a, w))
    dist = [np.inf] * n_nodes
    dist[source] = 0.0
    heap = [(0.0, source)]
    while heap:
        d, u = heapq.heappop(heap)
        if d > dist[u]:
            continue
        for v, w in adj[u]:
            if d + w < dist[v]:
                dist[v] = d + w
                heapq.heappush(heap, (dist[v], v))
    return np.array(dist)


def test_graph_edges(scenario2_graph):
    s, graph = scenario2_graph
    gcs = graph.gcs
    rows = np.repeat(np.arange(gcs.size), graph.degree(np.arange(gcs.size)))
    cols = graph.indices
    assert np.all(np.linalg.norm(gcs.means[rows] - gcs.means[cols], axis=1) <= 15.0 + 1e-9)
    assert set(zip(rows, cols, strict=True)) == set(zip(cols, rows, strict=True))  # symmetric
    assert np.all(graph.degree(np.arange(gcs.size)) >= 1)
    moving = rows != cols
    union = shapely.union_all([o.to_shapely() for o in s.obstacles])
    lines = shapely.linestrings(np.stack([gcs.means[rows[moving]], gcs.means[cols[moving]]], 1))
    assert not np.any(shapely.intersects(lines, union))
    expected = w2_squared_pairwise(gcs.means, gcs.covariances, gcs.means, gcs.covariances)
    np.testing.assert_allclose(graph.edge_cost, expected[rows, cols], rtol=1e-10, atol=1e-9)


def test_terminal_cost_against_a_python_dijkstra(scenario2_graph):
    _, graph = scenario2_graph
    gcs, target = graph.gcs, graph.target
    g = gcs.size
    rows = np.repeat(np.arange(g), graph.degree(np.arange(g)))
    edges = [(a, b, max(w, 1e-12)) for a, b, w in zip(rows, graph.indices, graph.edge_cost,
                                                       strict=True) if a != b]
    t_cost = w2_squared_pairwise(target.means, target.covariances, gcs.means, gcs.covariances)
    near = np.linalg.norm(target.means[:, None] - gcs.means[None], axis=2) <= 15.0
    for n in range(target.n_components):
        links = [(g + n, m, t_cost[n, m]) for m in np.nonzero(near[n])[0]
                 if segments_clear(target.means[n:n + 1], gcs.means[m:m + 1], graph.obstacles)[0]]
        dist = dijkstra_reference(g + target.n_components, edges + links, g + n)
        np.testing.assert_allclose(graph.terminal_cost[:, n], dist[:g], rtol=1e-10)


def test_congested_cost_to_go_against_a_python_dijkstra(scenario2_graph):
    """Moves into GC b priced W2^2 (1 + (packing_b / peak)^2), packing from the robots'
    nearest GC means: the same Dijkstra as above on the re-priced edges."""
    _, graph = scenario2_graph
    gcs, target = graph.gcs, graph.target
    g = gcs.size
    rng = np.random.default_rng(4)
    crowd = gcs.means[rng.integers(0, g, size=5)]
    points = np.concatenate([c + rng.normal(scale=2.0, size=(300, 2)) for c in crowd])
    radius, spacing, peak = 0.5, 10.0, 0.13
    packing = gc_packing(points, graph, radius, spacing)
    nearest = np.argmin(np.linalg.norm(points[:, None] - gcs.means[None], axis=2), axis=1)
    np.testing.assert_allclose(packing, np.bincount(nearest, minlength=g) * np.pi * 0.25 / 100)
    assert packing.max() > peak          # a crowd the price notices
    factor = 1 + (packing / peak) ** 2
    rows = np.repeat(np.arange(g), graph.degree(np.arange(g)))
    # Reversed edges (b -> a for the move a -> b): the search runs from each target.
    edges = [(b, a, max(w * factor[b], 1e-12)) for a, b, w in
             zip(rows, graph.indices, graph.edge_cost, strict=True) if a != b]
    t_cost = w2_squared_pairwise(target.means, target.covariances, gcs.means, gcs.covariances)
    near = np.linalg.norm(target.means[:, None] - gcs.means[None], axis=2) <= 15.0
    reference = []
    for n in range(target.n_components):
        links = [(g + n, m, t_cost[n, m]) for m in np.nonzero(near[n])[0]
                 if segments_clear(target.means[n:n + 1], gcs.means[m:m + 1], graph.obstacles)[0]]
        reference.append(dijkstra_reference(g + target.n_components, edges + links, g + n,
                                            directed=True)[:g])
    reference = np.min(reference, axis=0)
    got = congested_cost_to_go(points, graph, radius, spacing, peak)
    finite = np.isfinite(graph.terminal_cost).all(axis=1)
    np.testing.assert_allclose(got[finite], reference[finite], rtol=1e-10)
    # No crowd: the transport graph's own terminal cost.
    np.testing.assert_allclose(cost_to_go(graph), graph.terminal_cost, rtol=1e-12)
    assert np.all(got[finite] >= graph.terminal_cost.min(axis=1)[finite] - 1e-9)


def test_stragglers_go_round_a_crowd(scenario2_graph):
    """A straggler whose shortest path crosses a packed GC takes another when it costs
    less than the crowd's price, and keeps its path when there is no crowd."""
    _, graph = scenario2_graph
    start = graph.gcs.means[np.argmax(graph.terminal_cost.min(axis=1) *
                                      np.isfinite(graph.terminal_cost).all(axis=1))]
    plain = straggler_paths(start[None], graph, 60.0, 12)[:, 0]
    # Pack the GCs the plain path visits (but its first): 640 robots of radius 0.5 m in a
    # 10 m cell, a packing of 5 (a price of 1500 W2^2 per move).
    visited = np.unique(_nearest_gc(graph.gcs.means, plain[3:]))
    crowd = np.repeat(graph.gcs.means[visited], 640, axis=0)
    to_go = congested_cost_to_go(crowd, graph, 0.5, 10.0, 0.13)
    detour = straggler_paths(start[None], graph, 60.0, 12, to_go=to_go)[:, 0]
    in_crowd = [np.isin(_nearest_gc(graph.gcs.means, path[3:]), visited).sum()
                for path in (plain, detour)]
    assert in_crowd[1] < in_crowd[0]
    idle = congested_cost_to_go(np.empty((0, 2)), graph, 0.5, 10.0, 0.13)
    np.testing.assert_allclose(straggler_paths(start[None], graph, 60.0, 12, to_go=idle)[:, 0],
                               plain)


def _clearance_along(starts, ends, obstacles, samples: int = 4001) -> np.ndarray:
    """The smallest distance to the obstacles over each segment, by dense sampling (an
    upper bound of the exact one, within half a sample spacing)."""
    t = np.linspace(0.0, 1.0, samples)[:, None, None]
    points = starts[None] + t * (ends - starts)[None]
    return union_signed_distance(points.reshape(-1, 2), obstacles).reshape(
        samples, len(starts)).min(axis=0)


def test_segments_keeping_a_clearance_against_sampling():
    """segments_clear(clearance=c) against the distance along each segment sampled densely:
    clear when the segment keeps min(c, its start's own clearance) and crosses nothing;
    with c = 0 only a crossing counts."""
    box = Polygon.from_vertices([[4, 4], [6, 4], [6, 6], [4, 6]])
    notch = Polygon.from_vertices([[7, 1], [9, 1], [9, 2], [7, 2]])
    obstacles = (box, notch)
    rng = np.random.default_rng(7)
    starts = rng.uniform(0.0, 10.0, size=(1000, 2))
    ends = starts + rng.normal(0.0, 2.5, size=(1000, 2))
    for c in (0.0, 0.1, 0.5):
        got = segments_clear(starts, ends, obstacles, clearance=c)
        along = _clearance_along(starts, ends, obstacles, samples=2001)
        own = union_signed_distance(starts, obstacles)
        need = np.minimum(c, own) if c > 0 else np.zeros(len(own))
        margin = along - np.maximum(need, 0.0)
        # the sampled distance overstates the exact one by at most ~ (length / samples)^2
        # (undecided too: a segment whose nearest point is its start, margin 0)
        decided = np.abs(margin) > 2e-3
        want = (along > 0) & (margin >= 0) if c > 0 else along > 0
        assert np.array_equal(got[decided], want[decided]), c
        assert want[decided].sum() > 100 and (~want[decided]).sum() > 100
    # a segment leading away from a wall it starts near is clear; one ending nearer is not
    away = segments_clear(np.array([[3.95, 5.0]]), np.array([[2.0, 5.0]]), obstacles,
                          clearance=0.5)
    closer = segments_clear(np.array([[2.0, 5.0]]), np.array([[3.95, 5.0]]), obstacles,
                            clearance=0.5)
    assert away[0] and not closer[0]


def test_graph_edges_keep_the_clearance_of_the_gc_means():
    """With clearance c no edge of the transport graph comes nearer an obstacle than c (or
    than its own ends), and some edge that crossed nothing but cut a corner is gone."""
    wall = Polygon.from_vertices([[14, 0], [16, 0], [16, 3.9], [14, 3.9]])
    gcs = build_gc_set((0.0, 30.0, 0.0, 10.0), (wall,), spacing=1.0, kappa=5.0,
                       margin=0.12, cache=False)
    target = GaussianMixture([1.0], [[25.0, 5.0]], [np.eye(2)])
    bare = build_transport_graph(gcs, target, 1.5, (wall,))
    kept = build_transport_graph(gcs, target, 1.5, (wall,), clearance=0.24)

    def edges(graph):
        rows = np.repeat(np.arange(graph.gcs.size), np.diff(graph.indptr))
        moving = rows != graph.indices
        return rows[moving], graph.indices[moving]

    rows, cols = edges(kept)
    along = _clearance_along(gcs.means[rows], gcs.means[cols], (wall,))
    own = union_signed_distance(gcs.means[rows], (wall,))
    assert np.all(along >= np.minimum(0.24, own) - 1e-3)
    b_rows, b_cols = edges(bare)
    assert len(rows) < len(b_rows)
    cut = _clearance_along(gcs.means[b_rows], gcs.means[b_cols], (wall,)) < 0.24 - 1e-3
    assert cut.any() and np.isfinite(kept.terminal_cost).all()


def test_a_straggler_beside_a_wall_is_led_through_the_gc_means():
    """A robot offset toward a passage's wall keeps half its offset along its graph path
    (clearance 0), and runs through the GC means from the leg that would not keep the
    clearance on; its path then keeps the clearance it started with."""
    walls = (Polygon.from_vertices([[14, 0], [16, 0], [16, 3.9], [14, 3.9]]),
             Polygon.from_vertices([[14, 5.1], [16, 5.1], [16, 10], [14, 10]]))
    gcs = build_gc_set((0.0, 30.0, 0.0, 10.0), walls, spacing=1.0, kappa=5.0, margin=0.12,
                       cache=False)
    target = GaussianMixture([1.0], [[25.0, 4.5]], [np.eye(2)])
    graph = build_transport_graph(gcs, target, 1.5, walls, clearance=0.24)
    robot = np.array([[13.5, 3.6]])       # before the wall, below the passage's mouth
    plain = straggler_paths(robot, graph, 6.0, 60)[:, 0]
    kept = straggler_paths(robot, graph, 6.0, 60, clearance=0.24)[:, 0]
    inside = (plain[:, 0] > 14.0) & (plain[:, 0] < 16.0)
    assert inside.any()
    assert union_signed_distance(plain[inside], walls).min() < 0.24
    assert union_signed_distance(kept[(kept[:, 0] > 14) & (kept[:, 0] < 16)],
                                 walls).min() >= 0.24 - 1e-9


def _nearest_gc(means, points):
    """The GC of nearest mean of each point."""
    return np.argmin(np.linalg.norm(points[:, None] - means[None], axis=2), axis=1)


# ------------------------------------------------------------------------------ flow paths

def test_flow_paths_against_enumeration(scenario2_graph):
    s, graph = scenario2_graph
    source = s.swarm.initial
    flows = flow_paths(source, graph, horizon=2, lambda_stage=1.0, lambda_terminal=3.0)
    gcs = graph.gcs
    nbrs = {g: list(graph.indices[graph.indptr[g]:graph.indptr[g + 1]]) for g in range(gcs.size)}
    reach = np.all(np.isfinite(graph.terminal_cost), axis=1)
    d_src = np.linalg.norm(source.means[:, None] - gcs.means[None], axis=2)
    expected = {}
    for i in range(source.n_components):
        for a in np.nonzero((d_src[i] <= graph.radius) & reach)[0]:
            first = w2_squared_pairwise(source.means[i:i + 1], source.covariances[i:i + 1],
                                        gcs.means[a:a + 1], gcs.covariances[a:a + 1])[0, 0]
            for b in nbrs[a]:
                second = w2_squared_pairwise(gcs.means[a:a + 1], gcs.covariances[a:a + 1],
                                             gcs.means[b:b + 1], gcs.covariances[b:b + 1])[0, 0]
                for n in range(source.n_components and graph.target.n_components):
                    expected[(i, a, b, n)] = first + second + 3.0 * graph.terminal_cost[b, n]
    got = {tuple(p): c for p, c in zip(flows.paths.tolist(), flows.cost, strict=True)}
    assert got.keys() == expected.keys()
    for key, value in expected.items():
        assert got[key] == pytest.approx(value, rel=1e-9)
    # M_p F and P_p F against explicit sums.
    f = np.random.default_rng(0).random(flows.n_flows)
    for p in range(2):
        omega = flows.weight_maps[p] @ f
        for j, gc in enumerate(flows.layer_gcs[p]):
            assert omega[j] == pytest.approx(f[flows.paths[:, p + 1] == gc].sum())
    pairs = flows.pair_index[1]
    pi = flows.transition_maps[1] @ f
    for (a, b), value in zip(pairs[:5], pi[:5], strict=True):
        mask = (flows.paths[:, 1] == a) & (flows.paths[:, 2] == b)
        assert value == pytest.approx(f[mask].sum())
    stay = stay_flows(flows, gcs)
    a_marg, b_marg = flows.marginal_constraints()
    np.testing.assert_allclose(a_marg @ stay, b_marg, atol=1e-14)


# ------------------------------------------------------------------------------- OptiGMM

def wall_problem(alpha, *, kappa=0.0, offset=8.0, epsilon=0.0):
    """A swarm above a long wall, the target below its far end: the cheap route hugs it."""
    wall = Polygon.from_vertices([[20, 20], [70, 20], [70, 26], [20, 26]])
    bounds = (0, 100, 0, 60)
    gcs = build_gc_set(bounds, (wall,), spacing=5.0, kappa=kappa, cache=False)
    target = GaussianMixture([1.0], [[85, 10]], [np.eye(2) * 9])
    graph = build_transport_graph(gcs, target, 7.5, (wall,))
    source = GaussianMixture([1.0], [[45, 26 + offset]], [np.eye(2) * 4])
    return build_macro_problem(source, graph, (wall,), alpha=alpha, epsilon=epsilon,
                               horizon=2, lambda_stage=1.0, lambda_terminal=3.0)


@pytest.mark.parametrize("alpha", [0.05, 0.2])
def test_optigmm_iterates_are_feasible_and_monotone(alpha):
    problem = wall_problem(alpha)
    result = solve_optigmm(problem)
    assert result.status == "converged", result.status
    assert result.max_cvar_violation == 0.0
    history = result.objective_history[result.phase_one_iterations:]
    assert all(b <= a + 1e-9 * abs(a) for a, b in zip(history, history[1:], strict=False))
    # Exactly feasible, no tolerance: QP error is absorbed by row margins and step halving.
    assert max(result.max_cvar_history[result.phase_one_iterations:]) <= problem.epsilon
    for omega in result.planned_weights:
        assert omega.sum() == pytest.approx(1.0, abs=1e-9)
        assert omega.min() >= 0.0
    # At least one CVaR constraint binds, so the test exercises the linearisation.
    assert np.max(problem.cvar(result.flows)) > -1e-4


def test_optigmm_answer_is_a_kkt_point():
    problem = wall_problem(0.05)
    result = solve_optigmm(problem, eta=1e-8, objective_tol=0.0, max_iterations=400)
    kkt = kkt_residual(problem, result.flows, active_tol=1e-6, zero_tol=1e-8)
    assert kkt["stationarity"] < 1e-5, kkt
    assert kkt["marginal_error"] < 1e-9
    assert kkt["max_cvar_violation"] == 0.0


@pytest.mark.parametrize("alpha", [0.05, 0.3])
def test_objective_stop_costs_less_than_its_stated_accuracy(alpha):
    """The default objective stop (OBJECTIVE_TOL) against no objective stop and 400
    iterations: at most 1e-4 relative above, the bound its choice states."""
    problem = wall_problem(alpha)
    default = solve_optigmm(problem)
    reference = solve_optigmm(problem, objective_tol=0.0, max_iterations=400)
    assert default.max_cvar_violation == 0.0
    assert default.objective - reference.objective <= 1e-4 * abs(reference.objective)
    assert default.iterations <= reference.iterations


def test_smaller_alpha_keeps_the_swarm_farther_from_the_wall():
    distances = []
    for alpha in (0.3, 0.1, 0.03):
        problem = wall_problem(alpha)
        result = solve_optigmm(problem)
        assert result.max_cvar_violation == 0.0
        nxt = [problem.step_mixture(result.flows, p) for p in (1, 2)]
        sd = [float(g.weights @ union_signed_distance(g.means, problem.obstacles)) for g in nxt]
        distances.append(min(sd))
    assert distances[0] < distances[1] < distances[2]


def test_an_infeasible_start_goes_through_phase_one():
    problem = wall_problem(0.05, offset=6.0)  # the swarm starts too close to the wall
    start = stay_flows(problem.flows, problem.gcs)
    assert problem.max_cvar_violation(start) > 0
    result = solve_optigmm(problem)
    assert result.phase_one_iterations >= 1
    assert result.max_cvar_violation == 0.0
    assert result.status == "converged"


def test_no_feasible_point_is_relaxed_and_counted_not_raised():
    # epsilon far below zero: every GC would have to be metres away from the wall's tail
    problem = wall_problem(0.05, epsilon=-30.0)
    result = solve_optigmm(problem)
    assert result.status == "relaxed"
    assert result.failures >= 1
    assert result.max_cvar_violation > 0
    np.testing.assert_allclose(result.planned_weights[0].sum(), 1.0)


# ------------------------------------------------------------------------------ EstGMM

def test_est_gmm_with_synthetic_outliers():
    gcs = GCSet(grid_means((0, 40, 0, 40), 10.0), np.broadcast_to(np.eye(2) * 16, (16, 2, 2)),
                10.0, 0.0, np.zeros((0, 2)))
    planned = GaussianMixture([0.5, 0.5], [[15, 15], [25, 25]], np.eye(2) * 4)
    rng = np.random.default_rng(0)
    inliers = planned.sample(90, seed=rng)
    outliers = np.array([[2.0, 38.0]] * 6 + [[38.0, 3.0]] * 4)
    positions = np.vstack([inliers, outliers])
    eta = outlier_threshold(planned, 1e-3)
    out = est_gmm(gcs, positions, planned, eta, inlier_weights="plan")   # Alg. 1 as written
    flagged = out.outliers
    assert flagged[90:].all()
    np.testing.assert_array_equal(flagged, planned.pdf(positions) < eta)
    # Each outlier goes to the GC of highest density at its position (brute force).
    best = [int(np.argmax([np.exp(-0.5 * np.sum((p - m) ** 2) / 16) for m in gcs.means]))
            for p in positions[flagged]]
    assert set(out.outlier_gcs) == set(best)
    n_out = flagged.sum()
    for gc in set(best):
        idx = np.nonzero(np.all(out.gmm.means == gcs.means[gc], axis=1))[0]
        assert out.gmm.weights[idx].sum() == pytest.approx(best.count(gc) / 100)
    inlier_part = [np.nonzero(np.all(out.gmm.means == m, axis=1))[0][0] for m in planned.means]
    np.testing.assert_allclose(out.gmm.weights[inlier_part], 0.5 * (100 - n_out) / 100)


def test_est_gmm_weighs_planned_components_by_the_robots_that_come_from_them():
    """inlier_weights="counts" (the planner's): 80 robots from one planned component, 20
    from the second, none from a third, 10 outliers; each robot adds 1/110 to the
    component it most likely comes from (brute force over the explicit densities), the
    empty planned component drops out, and with "plan" it would keep its planned 0.2."""
    gcs = GCSet(grid_means((0, 40, 0, 40), 10.0), np.broadcast_to(np.eye(2) * 16, (16, 2, 2)),
                10.0, 0.0, np.zeros((0, 2)))
    planned = GaussianMixture([0.4, 0.4, 0.2], [[15, 15], [22, 15], [30, 32]], np.eye(2) * 4)
    rng = np.random.default_rng(1)
    inliers = np.vstack([rng.multivariate_normal([15, 15], np.eye(2) * 4, 80),
                         rng.multivariate_normal([22, 15], np.eye(2) * 4, 20)])
    outliers = np.array([[2.0, 38.0]] * 6 + [[38.0, 3.0]] * 4)
    positions = np.vstack([inliers, outliers])
    eta = outlier_threshold(planned, 1e-3)
    out = est_gmm(gcs, positions, planned, eta)
    flagged = out.outliers
    assert flagged[100:].all() and not flagged[:100].any()

    def density(x, w, m):     # w N(x; m, 4 I), written out
        return w * np.exp(-0.5 * np.sum((x - m) ** 2) / 4) / (2 * np.pi * 4)

    owner = [int(np.argmax([density(x, w, m) for w, m in zip(planned.weights, planned.means,
                                                               strict=True)]))
             for x in positions[:100]]
    for j, mean in enumerate(planned.means):
        idx = np.nonzero(np.all(out.gmm.means == mean, axis=1))[0]
        if owner.count(j) == 0:
            assert len(idx) == 0                      # no robot comes from it: dropped
        else:
            assert out.gmm.weights[idx].sum() == pytest.approx(owner.count(j) / 110)
    assert owner.count(2) == 0 and 15 <= owner.count(1) <= 25
    assert out.gmm.weights.sum() == pytest.approx(1.0)
    as_written = est_gmm(gcs, positions, planned, eta, inlier_weights="plan")
    third = np.all(as_written.gmm.means == planned.means[2], axis=1)
    assert as_written.gmm.weights[third].sum() == pytest.approx(0.2 * 100 / 110)
    with pytest.raises(ValueError, match="inlier_weights"):
        est_gmm(gcs, positions, planned, eta, inlier_weights="robots")


def test_em_initial_gmm_of_the_start_positions():
    s = load_scenario("scenario1", robots=400)
    gmm = initial_gmm(s.start_positions, seed=0)
    assert 2 <= gmm.n_components <= 8
    assert gmm.pdf(s.start_positions).min() > 0


@pytest.mark.parametrize("name", ["scenario1", "scenario2"])
def test_em_component_count_follows_the_swarm_not_its_size(name):
    """With the footprint floor r^2 on the covariances, 25 and 250 robots drawn from the same
    initial GMM get the same number of components (without it: 8 and 2), and every
    covariance keeps the floor (scikit-learn adds it to the diagonal)."""
    counts = []
    for n in (25, 250):
        s = load_scenario(name, robots=n)
        r2 = s.swarm.robot.radius ** 2
        gmm = initial_gmm(s.start_positions, seed=0, min_variance=r2)
        assert np.linalg.eigvalsh(gmm.covariances).min() >= r2 * (1 - 1e-9)
        counts.append(gmm.n_components)
    assert counts[0] == counts[1]


def test_cvar_many_matches_single_evaluations():
    problem = wall_problem(0.05)
    rng = np.random.default_rng(1)
    points = rng.dirichlet(np.ones(problem.flows.n_flows), size=7)
    many = problem.cvar_many(points)
    for i, f in enumerate(points):
        np.testing.assert_allclose(many[i], problem.cvar(f).ravel(), rtol=1e-13, atol=1e-13)


def test_warm_start_continues_the_previous_plan():
    from crover_opt.macro.planner import MacroPlanner
    from crover_opt.macro.problem import shifted_flows

    s = load_scenario("scenario2")
    planner = MacroPlanner(s)
    state = s.swarm.initial
    problem, result = planner.plan(state)
    nxt = planner.next_state(result)
    new_problem, new_result = planner.plan(nxt)
    warm, continued = shifted_flows(new_problem.flows, planner.gcs, problem.flows, result.flows)
    a_marg, b_marg = new_problem.flows.marginal_constraints()
    np.testing.assert_allclose(a_marg @ warm, b_marg, atol=1e-12)
    assert warm.min() >= 0
    assert continued == nxt.n_components  # every component is a GC of the previous plan
    assert new_result.extra["start"] == "warm"
    # Every planned GC is a GC of C, and none is a removed grid point.
    for p in (1, 2):
        planned = new_problem.step_mixture(new_result.flows, p)
        in_c = (planned.means[:, None, :] == planner.gcs.means[None]).all(axis=2).any(axis=1)
        assert in_c.all()
        if len(planner.gcs.removed):
            removed = (planned.means[:, None, :] == planner.gcs.removed[None]).all(axis=2)
            assert not removed.any()


def test_initial_gmm_of_one_robot_is_its_floor_disc():
    """EM needs two points; a swarm of one is the floor's disc around its robot."""
    g = initial_gmm(np.array([[3.0, 4.0]]), min_variance=0.0144)
    np.testing.assert_array_equal(g.weights, [1.0])
    np.testing.assert_array_equal(g.means, [[3.0, 4.0]])
    np.testing.assert_allclose(g.covariances, [0.0144 * np.eye(2)])

"""CC-ADOC (crover_opt.baselines.cc_adoc) against independent references."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import linprog
from scipy.stats import norm

from crover_opt.baselines.cc_adoc import ELASTIC_PENALTY, CCADOCPlanner, value_functional
from crover_opt.macro.estimation import initial_gmm
from crover_opt.macro.planner import macro_rollout
from crover_opt.macro.transport import segments_clear
from crover_opt.scenario import load_scenario


@pytest.fixture(scope="module")
def scenario1():
    return load_scenario("scenario1", robots=25)


@pytest.fixture(scope="module")
def cc_planner(scenario1):
    return CCADOCPlanner(scenario1)


def _reference_lp(problem, planner):
    """CC-ADOC's LP written again from the problem's data, for HiGHS (scipy.linprog)."""
    flows = problem.flows
    m = sp.vstack(flows.weight_maps).toarray()
    n_o = problem.n_obstacles
    sizes = problem.layer_sizes
    occupancy, chance = [], np.zeros((problem.n_rows, m.shape[0]))
    col = 0
    for p, size in enumerate(sizes):
        mu = problem.risk_means[p * n_o:(p + 1) * n_o, :size]
        s = problem.risk_stds[p * n_o:(p + 1) * n_o, :size]
        occupancy.append(norm.sf(0.0, loc=mu, scale=s).sum(axis=0))     # P(-sd > 0)
        chance[p * n_o:(p + 1) * n_o, col:col + size] = norm.sf(problem.epsilon, loc=mu,
                                                                scale=s)
        col += size
    settings = planner.settings
    rho = planner.occupancy_penalty * settings.grid_spacing ** 2
    cost = flows.cost + settings.lambda_stage * rho * (np.concatenate(occupancy) @ m)
    cost = (cost - cost.min()) / (cost.max() - cost.min())
    c = np.concatenate([cost, np.full(problem.n_rows, ELASTIC_PENALTY)])
    a_eq, b_eq = flows.marginal_constraints()
    n_f, n_r = flows.n_flows, problem.n_rows
    a_eq = np.hstack([a_eq.toarray(), np.zeros((a_eq.shape[0], n_r))])
    a_ub = np.vstack([np.hstack([chance @ m, -np.eye(n_r)]),
                      np.hstack([m, np.zeros((m.shape[0], n_r))])])
    b_ub = np.concatenate([np.full(n_r, problem.alpha),
                           np.full(m.shape[0], problem.density_bound)])
    res = linprog(c, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=b_eq, bounds=(0, None),
                  method="highs")
    assert res.status == 0
    return res.fun, c[:n_f], chance @ m


def test_cc_adoc_lp_agrees_with_highs(scenario1, cc_planner):
    state = initial_gmm(scenario1.start_positions, seed=0)
    for _ in range(3):   # a few states along the plan
        problem, result = cc_planner.plan(state)
        best, cost, chance_rows = _reference_lp(problem, cc_planner)
        ours = float(cost @ result.flows)
        assert ours == pytest.approx(best, rel=1e-6, abs=1e-8)
        # The chance constraints hold at the answer (no relaxation was needed here).
        assert result.status == "converged"
        assert np.all(chance_rows @ result.flows <= problem.alpha + 1e-7)
        assert problem.horizon == 1
        state = cc_planner.next_state(result)


def test_cc_adoc_uses_round_gcs(cc_planner, scenario1):
    cov = cc_planner.gcs.covariances
    assert cc_planner.gcs.kappa == 0.0
    # kappa = 0: the GCs minimise CVaR only, no dispersion bonus -- compare with kappa 5
    from crover_opt.macro.planner import MacroPlanner

    risk_aware = MacroPlanner(scenario1).gcs.covariances
    assert not np.allclose(cov, risk_aware)


def _floyd_warshall_value(graph, node_cost, obstacles):
    """The cost-to-go by brute force: all-pairs shortest paths (Floyd-Warshall, dense) over
    the GCs and the target components, the last hop priced from the geometry itself.

    Every GC and target component of scenario1 with kappa = 0 has covariance 100 I, so the
    W2^2 of a move is the squared distance of the means; a target links to the GCs within
    the transport radius with a clear segment (each of scenario1's targets has some)."""
    gcs, target = graph.gcs, graph.target
    g, t = gcs.size, target.n_components
    assert np.allclose(gcs.covariances, 100.0 * np.eye(2))
    assert np.allclose(target.covariances, 100.0 * np.eye(2))
    d = np.full((g + t, g + t), np.inf)
    np.fill_diagonal(d, 0.0)
    for a in range(g):
        for b in graph.indices[graph.indptr[a]:graph.indptr[a + 1]]:
            if a != b:
                d[a, b] = np.sum((gcs.means[a] - gcs.means[b]) ** 2) + node_cost[b]
    for n in range(t):
        dist = np.linalg.norm(gcs.means - target.means[n], axis=1)
        near = np.nonzero(dist <= graph.radius)[0]
        clear = segments_clear(np.repeat(target.means[n:n + 1], len(near), axis=0),
                               gcs.means[near], obstacles)
        assert np.any(clear)
        d[near[clear], g + n] = dist[near[clear]] ** 2
    for k in range(g + t):
        d = np.minimum(d, d[:, [k]] + d[[k], :])
    return d[:g, g:]


def test_value_functional_is_the_shortest_path_cost_to_go(cc_planner):
    graph = cc_planner.graph
    obstacles = cc_planner.obstacles
    # With no obstacle term it is the transport graph's own terminal cost Q.
    assert np.allclose(value_functional(graph, np.zeros(graph.gcs.size)),
                       _floyd_warshall_value(graph, np.zeros(graph.gcs.size), obstacles))
    # With the obstacle term: the planner's terminal cost is V of rho * occ.
    node_cost = cc_planner.rho * cc_planner.occupancy
    reference = _floyd_warshall_value(graph, node_cost, obstacles)
    finite = np.isfinite(graph.terminal_cost)
    assert np.array_equal(np.isfinite(reference), finite)
    assert np.allclose(graph.terminal_cost[finite], reference[finite], rtol=1e-9)
    assert np.allclose(value_functional(graph, node_cost)[finite], reference[finite])
    # The obstacle term is non-negative and somewhere it matters.
    q = value_functional(graph, np.zeros(graph.gcs.size))
    assert np.all(reference[finite] >= q[finite] - 1e-9)
    assert np.max(reference[finite] - q[finite]) > cc_planner.rho * 0.1


def test_greedy_plan_reaches_the_target_on_scenario1(scenario1):
    """Perfect tracking (each plan the next state) from the file seed: the plan with the
    value functional reaches scenario1's target (with Q alone it stalled at 25 % of the
    mass, the first obstacle's chance row used up by components parked beside it)."""
    planner = CCADOCPlanner(scenario1)
    steps = macro_rollout(scenario1, planner=planner, max_steps=30)
    assert planner.at_target(planner.next_state(steps[-1].result))
    assert all(s.result.status == "converged" for s in steps)


def test_estimate_keeps_the_plans_weights(cc_planner):
    """CC-ADOC's EstGMM is Alg. 1 as written: robots that crowd one component of a plan
    that moved a share of it one cell on leave the plan's weights as they are; C-ROVER's
    robot counts give the whole mass back to the crowded one and undo the move."""
    from crover_opt.gmm import GaussianMixture
    from crover_opt.macro.estimation import est_gmm, outlier_threshold

    gcs = cc_planner.gcs
    a = 100
    b = int(np.argmin(np.linalg.norm(gcs.means - (gcs.means[a] + [10.0, 0.0]), axis=1)))
    assert np.allclose(gcs.means[b] - gcs.means[a], [10.0, 0.0])
    planned = GaussianMixture([0.75, 0.25], gcs.means[[a, b]], gcs.covariances[[a, b]])
    positions = np.random.default_rng(0).multivariate_normal(
        gcs.means[a], gcs.covariances[a] * 0.25, 25)
    est = cc_planner.estimate(positions, planned)
    assert not est.outliers.any()
    moved = np.all(est.gmm.means == gcs.means[b], axis=1)
    assert est.gmm.weights[moved].sum() == pytest.approx(0.25)
    eta = outlier_threshold(planned, cc_planner.settings.outlier_threshold)
    counts = est_gmm(gcs, positions, planned, eta, inlier_weights="counts").gmm
    assert not np.all(counts.means == gcs.means[b], axis=1).any()

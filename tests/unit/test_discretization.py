"""The risk-aware discretisation (eq. 21 with lambda_i = (s/d_i)^p / s) and the density bound
(9h) against closed forms, Monte Carlo and brute force."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from crover_opt.geometry import Polygon, signed_distances
from crover_opt.gmm import GaussianMixture
from crover_opt.macro import discretization as disc
from crover_opt.macro.discretization import (
    GCSet,
    build_gc_set,
    footprint_capacity,
    obstacle_weight_matrices,
)
from crover_opt.macro.optigmm import solve_optigmm
from crover_opt.macro.problem import build_macro_problem
from crover_opt.macro.transport import build_transport_graph
from crover_opt.risk import gaussian_cvar, risk_components

# A wall much longer than the GCs near it: sd is exactly linear over the samples below.
WALL = Polygon.from_vertices([[-200.0, 10.0], [200.0, 10.0], [200.0, 30.0], [-200.0, 30.0]])
A_005 = 2.0627128075  # phi(Phi^-1(0.95)) / 0.05, eq. (18)


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("CROVER_CACHE_DIR", str(tmp_path / "cache"))
    disc._MEMORY_CACHE.clear()


def lone_wall_gc(d, *, spacing=10.0, kappa=5.0, power=0.125, lb=1e-4, ub=100.0):
    """The GC of eq. (21) at distance d below WALL (the only obstacle)."""
    mean = np.array([[0.0, 10.0 - d]])
    a = obstacle_weight_matrices(mean, [WALL], kappa, 3 * spacing, spacing, power)
    return mean[0], disc.risk_aware_covariances(a, lb, ub)[0]


@pytest.mark.parametrize("power", [1.0, 0.5, 0.125])
@pytest.mark.parametrize("d", [1.0, 4.0, 9.0, 15.0, 20.0])
def test_lone_wall_std_is_the_closed_form(power, d):
    """One obstacle: A = kappa lambda^2 n n^T, so S = diag(ub, 1 / (kappa lambda^2)) unless
    the lower bound is active, with lambda = min((s/d)^p, s/d) / s: sigma_n =
    s (d/s)^p / sqrt(kappa) within one spacing, d / sqrt(kappa) beyond it."""
    s, kappa = 10.0, 5.0
    _, cov = lone_wall_gc(d, spacing=s, kappa=kappa, power=power)
    sigma_n = (s * (d / s) ** power if d < s else d) / np.sqrt(kappa)
    np.testing.assert_allclose(np.sqrt(cov[1, 1]), sigma_n, rtol=1e-4)
    np.testing.assert_allclose(cov[0, 0], 100.0, rtol=1e-5)   # along the wall: the bound
    assert abs(cov[0, 1]) < 1e-6


@pytest.mark.parametrize("kappa", [5.0, 10.0])
def test_own_cvar_is_positive_exactly_inside_the_closed_form_distance(kappa):
    """CVaR_0.05 = -d + A sigma_n > 0 iff d / s < (A^2 / kappa)^(1 / (2 - 2p))."""
    s, p = 10.0, 0.125
    d_star = s * (A_005**2 / kappa) ** (1.0 / (2.0 - 2.0 * p))
    for d in (0.9 * d_star, 1.1 * d_star):
        mean, cov = lone_wall_gc(d, spacing=s, kappa=kappa, power=p)
        mu, sd = risk_components(mean[None], cov[None], [WALL])
        assert (gaussian_cvar(mu[0, 0], sd[0, 0], 0.05) > 0) == (d < d_star)


def test_gc_cvar_against_monte_carlo():
    """The Lemma-1 CVaR of a risky GC against the empirical CVaR of sampled signed distances.

    Beside a long straight wall sd is linear in x, so Lemma 1 is exact and the only error is
    Monte Carlo's: with n = 400000 samples the 5 % tail holds 20000 of them; the estimator's
    standard error is about sigma sqrt((1 - alpha) / (alpha n)) (1 + ...), < 0.01 sigma here;
    we allow 4e-2 sigma (four of them).
    """
    mean, cov = lone_wall_gc(2.0)
    mu, sd = risk_components(mean[None], cov[None], [WALL])
    exact = float(gaussian_cvar(mu[0, 0], sd[0, 0], 0.05))
    assert exact > 0  # a GC with a risk left for (9i) to manage
    rng = np.random.default_rng(1)
    x = rng.multivariate_normal(mean, cov, size=400_000)
    y = -signed_distances(x, [WALL])[0][0]
    tail = np.sort(y)[-int(0.05 * len(y)):]
    assert tail.mean() == pytest.approx(exact, abs=4e-2 * sd[0, 0])


def test_footprint_capacity_counts_hexagonal_footprints():
    """Discs of radius r on a hexagonal lattice (the densest packing) whose centres fall in the
    ellipse x^T S^-1 x <= 2 (area 2 pi sqrt(det S)): averaged over random lattice offsets,
    the count's expectation is area / cell area = footprint_capacity exactly; 400 offsets
    leave a standard error under 0.5 % of the count here; we allow 2 %."""
    r = 0.12
    cov = np.array([[1.0, 0.3], [0.3, 0.25]])
    inv = np.linalg.inv(cov)
    spacing = 2 * r
    i, j = np.meshgrid(np.arange(-40, 41), np.arange(-40, 41), indexing="ij")
    lattice = np.c_[(i + 0.5 * j).ravel() * spacing, (j * np.sqrt(3) / 2).ravel() * spacing]
    rng = np.random.default_rng(2)
    counts = []
    for _ in range(400):
        pts = lattice + rng.uniform(0, 1, 2) @ np.array([[spacing, 0],
                                                         [spacing / 2, spacing * np.sqrt(3) / 2]])
        counts.append(np.sum(np.einsum("ni,ij,nj->n", pts, inv, pts) <= 2.0))
    expected = footprint_capacity(cov[None], r)[0]
    assert expected > 50
    assert np.mean(counts) == pytest.approx(expected, rel=2e-2)


def test_density_caps_are_capacity_over_swarm_size():
    means = np.array([[3.0, 0.0], [3.0, 3.0], [6.0, 0.0]])
    covs = np.array([np.eye(2), 0.04 * np.eye(2), np.diag([1.0, 0.09])])
    gcs = GCSet(means, covs, 1.0, 5.0, np.zeros((0, 2)))
    target = GaussianMixture([1.0], [[9.0, 0.0]], [np.eye(2)])
    graph = build_transport_graph(gcs, target, 10.0, ())
    source = GaussianMixture([1.0], [[0.0, 0.0]], [np.eye(2)])
    capacity = gcs.footprint_capacity(0.12)
    problem = build_macro_problem(source, graph, (), alpha=0.05, epsilon=0.0, horizon=1,
                                  lambda_stage=1.0, lambda_terminal=3.0, capacity=capacity,
                                  n_robots=40, density_bound=0.9)
    ids = problem.flows.layer_gcs[0]
    np.testing.assert_allclose(problem.density_caps, np.minimum(0.9, capacity[ids] / 40))


def brute_force_simplex(problem, step=2e-3):
    """Min of (9a) over a grid of the 2-simplex of three flows, subject to (9i) and (9h)."""
    grid = np.arange(0.0, 1.0 + step / 2, step)
    pts = np.array([(a, b, 1.0 - a - b) for a, b in itertools.product(grid, grid)
                    if a + b <= 1.0 + 1e-12])
    pts = np.clip(pts, 0.0, None)
    ok = np.all(problem.cvar_many(pts) <= problem.epsilon, axis=1)
    omega = pts @ problem.flows.weight_maps[0].toarray().T
    ok &= np.all(omega <= problem.density_caps + 1e-12, axis=1)
    costs = pts @ problem.flows.cost
    return float(np.min(costs[ok]))


@pytest.mark.parametrize("n_robots", [60, 150, 220])
def test_density_bound_against_brute_force(n_robots):
    """One source, three GCs beside an obstacle, one target, h = 1: the flows are the
    2-simplex.  The cheapest GC is narrow (few footprints fit), the next one risky; OptiGMM's
    answer agrees with a grid search of the simplex under (9i) and (9h) to the grid's
    resolution (objective within cost range x step), and it never exceeds a cap."""
    obstacle = Polygon.from_vertices([[5.0, 1.0], [8.0, 1.0], [8.0, 4.0], [5.0, 4.0]])
    means = np.array([[6.5, -0.2], [6.5, -1.2], [4.0, -4.0]])
    covs = np.array([np.diag([1.0, 0.04]), np.eye(2) * 0.8, np.eye(2)])
    gcs = GCSet(means, covs, 1.0, 5.0, np.zeros((0, 2)))
    target = GaussianMixture([1.0], [[12.0, 0.0]], [np.eye(2)])
    graph = build_transport_graph(gcs, target, 30.0, (obstacle,))
    source = GaussianMixture([1.0], [[0.0, 0.0]], [np.eye(2)])
    problem = build_macro_problem(source, graph, (obstacle,), alpha=0.1, epsilon=0.0,
                                  horizon=1, lambda_stage=1.0, lambda_terminal=3.0,
                                  capacity=gcs.footprint_capacity(0.12), n_robots=n_robots)
    assert problem.flows.n_flows == 3
    result = solve_optigmm(problem, eta=1e-9, objective_tol=0.0, max_iterations=500)
    assert result.max_cvar_violation == 0.0
    assert problem.density_excess(result.flows) <= 1e-9
    reference = brute_force_simplex(problem)
    span = float(np.ptp(problem.flows.cost))
    assert result.objective <= reference + 1e-9
    assert result.objective >= reference - 2 * 2e-3 * span
    if n_robots == 220:  # the narrow GC holds 25 robots: its cap binds
        assert problem.binding_density_rows(result.flows) >= 1


def test_no_feasible_density_is_a_counted_failure():
    """Caps that sum to less than 1 leave (P) without a feasible point: OptiGMM says so."""
    means = np.array([[3.0, 0.0], [3.0, 3.0]])
    gcs = GCSet(means, np.array([0.04 * np.eye(2)] * 2), 1.0, 5.0, np.zeros((0, 2)))
    target = GaussianMixture([1.0], [[6.0, 0.0]], [np.eye(2)])
    graph = build_transport_graph(gcs, target, 10.0, ())
    source = GaussianMixture([1.0], [[0.0, 0.0]], [np.eye(2)])
    problem = build_macro_problem(source, graph, (), alpha=0.05, epsilon=0.0, horizon=1,
                                  lambda_stage=1.0, lambda_terminal=3.0,
                                  capacity=gcs.footprint_capacity(0.12), n_robots=100)
    assert problem.density_caps.sum() < 1.0
    result = solve_optigmm(problem)
    assert not result.success and result.failures >= 1


def test_cache_key_covers_every_setting():
    """Each setting of the GC set changes the cache file, so a stale set is never reused."""
    bounds = (0.0, 30.0, 0.0, 20.0)
    obstacles = (Polygon.from_vertices([[14, 0], [16, 0], [16, 9], [14, 9]]),)
    base = dict(spacing=2.0, kappa=5.0, margin=0.12, power=0.125, lb=0.0144, ub=4.0)
    reference = build_gc_set(bounds, obstacles, **base)
    variants = [dict(kappa=10.0), dict(margin=1.5), dict(power=0.5), dict(lb=0.04),
                dict(ub=2.0), dict(influence=3.0), dict(normalise=True), dict(spacing=2.5)]
    files = {p.name for p in (disc._cache_dir()).glob("gcset-*.npz")}
    assert len(files) == 1
    for change in variants:
        other = build_gc_set(bounds, obstacles, **{**base, **change})
        assert other is not reference, change
    # A setting that changes the answer: the lambda power (a stale file would hide it).
    assert not np.allclose(build_gc_set(bounds, obstacles, **{**base, "power": 1.0}).covariances,
                           reference.covariances)
    files = {p.name for p in (disc._cache_dir()).glob("gcset-*.npz")}
    assert len(files) == 2 + len(variants)


def test_an_interrupted_cache_write_leaves_no_file_behind(monkeypatch):
    """Ctrl-C while the GC set's cache file is renamed into place: neither the cache file
    nor its temporary file is left (the next run builds the set again)."""
    import crover_opt.atomic as atomic

    def interrupted(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr(atomic.os, "replace", interrupted)
    bounds = (0.0, 30.0, 0.0, 20.0)
    obstacles = (Polygon.from_vertices([[14, 0], [16, 0], [16, 9], [14, 9]]),)
    with pytest.raises(KeyboardInterrupt):
        build_gc_set(bounds, obstacles, spacing=2.0, kappa=5.0, margin=0.12, power=0.125,
                     lb=0.0144, ub=4.0)
    assert list(disc._cache_dir().iterdir()) == []

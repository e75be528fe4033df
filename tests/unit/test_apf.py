"""APF of eq. (11): closed-form ISE against quadrature, gradients against finite differences."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from crover_opt.geometry import Polygon
from crover_opt.gmm import GaussianMixture
from crover_opt.micro.apf import (
    APFConfig,
    apf_waypoints,
    attractive_gradient,
    attractive_potential,
    quota_assignment,
    repulsive_gradient,
    repulsive_potential,
)


def position_gradient_fd(potential, x, eps):
    """Central differences of ``potential(positions)`` in every coordinate, ``(N, 2)``."""
    fd = np.zeros_like(x)
    for i in range(len(x)):
        for d in range(2):
            up, down = x.copy(), x.copy()
            up[i, d] += eps
            down[i, d] -= eps
            fd[i, d] = (potential(up) - potential(down)) / (2 * eps)
    return fd


GMM = GaussianMixture([0.4, 0.6], [[0.0, 0.0], [4.0, 1.0]],
                      [np.diag([1.0, 0.5]), [[1.0, 0.3], [0.3, 2.0]]])


def test_ise_closed_form_against_a_grid():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(12, 2)) * 1.5 + [1, 0]
    h = 0.7
    xs = np.linspace(-12, 16, 561)
    xx, yy = np.meshgrid(xs, xs)
    pts = np.c_[xx.ravel(), yy.ravel()]
    kde = np.mean([np.exp(-0.5 * np.sum((pts - xi) ** 2, axis=1) / h**2) / (2 * np.pi * h**2)
                   for xi in x], axis=0)
    ise = np.sum((kde - GMM.pdf(pts)) ** 2) * (xs[1] - xs[0]) ** 2
    assert attractive_potential(x, GMM, h) == pytest.approx(len(x) * ise, rel=1e-6)


@pytest.mark.parametrize("cutoff", [np.inf, 5.0])
def test_attractive_gradient_against_finite_differences(cutoff):
    rng = np.random.default_rng(1)
    x = rng.normal(size=(15, 2)) * 2
    h = 0.8
    grad = attractive_gradient(x, GMM, h, cutoff=np.inf)
    fd = position_gradient_fd(lambda p: attractive_potential(p, GMM, h), x, 1e-6)
    np.testing.assert_allclose(grad, fd, atol=1e-7)
    # The k-d tree cut-off at 5 sqrt(2) h drops kernel terms below exp(-12.5) ~ 4e-6.
    np.testing.assert_allclose(attractive_gradient(x, GMM, h, cutoff=cutoff), grad, atol=1e-6)


def test_repulsive_gradient_against_finite_differences():
    rng = np.random.default_rng(2)
    x = rng.uniform(0, 3, (10, 2))
    obstacle = Polygon.from_vertices([[1.0, 1.0], [2.0, 1.0], [2.0, 1.6], [1.0, 1.6]])
    x = x[obstacle.signed_distance(x)[0] > 0.3]
    cfg = APFConfig()
    grad = repulsive_gradient(x, 0.1, [obstacle], cfg)
    fd = position_gradient_fd(lambda p: repulsive_potential(p, 0.1, [obstacle], cfg), x, 1e-7)
    np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-6)


def test_waypoints_descend_the_potential_toward_a_nearby_mixture():
    rng = np.random.default_rng(3)
    start = GaussianMixture([1.0], [[-1.5, 0.5]], [np.eye(2) * 0.64])
    target = GaussianMixture([1.0], [[0.0, 0.0]], [np.eye(2) * 2])
    x = start.sample(40, seed=rng)
    cfg = APFConfig(bandwidth=0.8, step=0.5, max_step=0.3)
    path = apf_waypoints(x, [target] * 40, 0.1, [], cfg)
    ise = [attractive_potential(p, target, cfg.bandwidth) for p in path[::5]]
    assert all(b < a for a, b in zip(ise, ise[1:], strict=False))
    # The mean closes more than half its 1.6 m gap (descent on the ISE, not yet a tracker).
    assert np.linalg.norm(path[-1].mean(axis=0)) < 0.5 * np.linalg.norm(path[0].mean(axis=0))
    assert np.all(np.linalg.norm(np.diff(path, axis=0), axis=2) <= 0.3 + 1e-12)


def _numpy_pair_gradient(x, pairs, var, n):
    """The pair part of attractive_gradient as numpy wrote it (before the kernels)."""
    grad = np.zeros_like(x)
    diff = x[pairs[:, 0]] - x[pairs[:, 1]]
    gauss = np.exp(-0.5 * np.sum(diff * diff, axis=-1) / var) / (2 * np.pi * var)
    g = (gauss / var)[:, None] * diff
    np.add.at(grad, pairs[:, 0], -2 * g / n)
    np.add.at(grad, pairs[:, 1], 2 * g / n)
    return grad


def test_compiled_kde_pairs_give_numpys_gradient_to_the_bit():
    """The compiled pair terms repeat numpy's operations in numpy's order."""
    from crover_opt.micro.apf import _add_pair_gradient, _pair_offsets

    rng = np.random.default_rng(4)
    x = rng.uniform(0, 12, (400, 2))
    pairs = cKDTree(x).query_pairs(5 * np.sqrt(2), output_type="ndarray").astype(np.int64)
    var, n = 2.0, len(x)
    grad = np.zeros_like(x)
    diff, arg = _pair_offsets(x, pairs, var)
    _add_pair_gradient(grad, pairs, diff, np.exp(arg), var, 2 * np.pi * var, n)
    assert np.array_equal(grad, _numpy_pair_gradient(x, pairs, var, n))


def _slot_assignment_cost(cost, quota):
    """The reference: the n x n assignment to slots, quota[a] of them per group (scipy)."""
    slot_group = np.repeat(np.arange(len(quota)), quota)
    slots, robots = linear_sum_assignment(cost[:, slot_group].T)
    return cost[robots, slot_group[slots]].sum(), slot_group[slots][np.argsort(robots)]


@pytest.mark.parametrize("ties", [False, True])
def test_quota_assignment_is_the_least_cost_split(ties):
    rng = np.random.default_rng(7)
    for _ in range(150):
        n, k = int(rng.integers(1, 50)), int(rng.integers(1, 9))
        cost = rng.normal(size=(n, k)) ** 2 * rng.uniform(0.1, 10)
        if ties:    # many equal costs: a degenerate transportation problem
            cost = np.round(cost, 1)
        quota = rng.multinomial(n, rng.dirichlet(np.ones(k)))
        group = quota_assignment(cost, quota)
        np.testing.assert_array_equal(np.bincount(group, minlength=k), quota)
        best, _ = _slot_assignment_cost(cost, quota)
        assert cost[np.arange(n), group].sum() == pytest.approx(best, rel=1e-12, abs=1e-12)


def test_quota_assignment_matches_the_slot_assignment_on_travel():
    """Squared travel of robots to the ends of several pairs (transport_targets' cost):
    the optimum is unique, so the split is the slot assignment's robot for robot."""
    rng = np.random.default_rng(3)
    x = rng.normal(size=(400, 2))
    ends = x[None] + rng.normal(size=(6, 1, 2)) * 3 + 0.3 * rng.normal(size=(6, 400, 2))
    cost = np.sum((ends - x[None]) ** 2, axis=2).T
    quota = rng.multinomial(400, [0.3, 0.1, 0.2, 0.05, 0.25, 0.1])
    best, reference = _slot_assignment_cost(cost, quota)
    np.testing.assert_array_equal(quota_assignment(cost, quota), reference)


def test_quota_assignment_fallback_is_counted_and_exact(monkeypatch):
    """A path search that does not close (forced here) falls back to the slot assignment,
    which gives the same optimum, and the fallback is counted."""
    from crover_opt.micro import apf

    rng = np.random.default_rng(11)
    cost = rng.normal(size=(40, 4)) ** 2
    quota = np.array([10, 5, 20, 5])
    exact = quota_assignment(cost, quota)
    monkeypatch.setattr(apf, "_successive_shortest_paths",
                        lambda cost, *args: np.full(len(cost), -1, dtype=np.int64))
    counts = {}
    group = quota_assignment(cost, quota, counts=counts)
    assert counts == {"assignment_fallbacks": 1}
    np.testing.assert_array_equal(np.bincount(group, minlength=4), quota)
    best, _ = _slot_assignment_cost(cost, quota)
    assert cost[np.arange(40), group].sum() == pytest.approx(best, rel=1e-12)
    assert cost[np.arange(40), exact].sum() == pytest.approx(best, rel=1e-12)


def test_quota_assignment_checks_the_quota():
    with pytest.raises(ValueError, match="summing to 3"):
        quota_assignment(np.zeros((3, 2)), [1, 1])
    with pytest.raises(ValueError, match="non-negative"):
        quota_assignment(np.zeros((3, 2)), [4, -1])

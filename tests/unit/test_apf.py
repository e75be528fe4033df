"""APF of eq. (11): closed-form ISE against quadrature, gradients against finite differences."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from crover_opt.geometry import Polygon
from crover_opt.gmm import GaussianMixture
from crover_opt.micro.apf import (
    APFConfig,
    apf_waypoints,
    attractive_gradient,
    attractive_potential,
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

"""Gaussian mixtures: validation, density, sampling, W2 (eqs. 1-2), interpolation, EM."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given
from hypothesis import strategies as st
from scipy import stats
from scipy.optimize import linear_sum_assignment

from crover_opt.gmm import (
    GaussianMixture,
    fit_gmm,
    gaussian_geodesic,
    interpolate_mixtures,
    sqrtm_psd,
    w2_gaussian,
    w2_mixture,
    w2_squared_pairwise,
)


def random_spd(rng, d=2, scale=1.0):
    a = rng.normal(size=(d, d))
    return scale * (a @ a.T + 0.1 * np.eye(d))


def bures_reference(m1, c1, m2, c2) -> float:
    """Eq. (1) literally, with scipy's Schur-based sqrtm."""
    r1 = scipy.linalg.sqrtm(c1).real
    cross = scipy.linalg.sqrtm(r1 @ c2 @ r1).real
    return float(np.sqrt(np.sum((m1 - m2) ** 2) + np.trace(c1 + c2 - 2 * cross)))


# ---------------------------------------------------------------------------- validation

@pytest.mark.parametrize("weights,means,covs,match", [
    ([0.5, 0.6], [[0, 0], [1, 1]], np.eye(2), "sum to 1"),
    ([-0.5, 1.5], [[0, 0], [1, 1]], np.eye(2), "non-negative"),
    ([1.0], [[0, 0], [1, 1]], np.eye(2), "means"),
    ([1.0], [[0, 0]], [[[1, 2], [0, 1]]], "symmetric"),
    ([1.0], [[0, 0]], [[[1, 0], [0, -1]]], "positive definite"),
    ([1.0], [[0, 0]], np.eye(3), "covariances"),
])
def test_invalid_mixtures(weights, means, covs, match):
    with pytest.raises(ValueError, match=match):
        GaussianMixture(weights, means, covs)


def test_shared_covariance_and_immutability():
    g = GaussianMixture([0.5, 0.5], [[0, 0], [3, 3]], np.eye(2) * 2)
    assert g.covariances.shape == (2, 2, 2)
    with pytest.raises(ValueError):
        g.weights[0] = 1.0


# ----------------------------------------------------------------------- pdf and samples

def test_pdf_matches_scipy_and_integrates_to_one():
    rng = np.random.default_rng(0)
    covs = np.array([random_spd(rng) for _ in range(3)])
    g = GaussianMixture([0.2, 0.3, 0.5], rng.normal(size=(3, 2)), covs)
    pts = rng.normal(size=(50, 2))
    ref = sum(w * stats.multivariate_normal(m, c).pdf(pts)
              for w, m, c in zip(g.weights, g.means, g.covariances, strict=True))
    np.testing.assert_allclose(g.pdf(pts), ref, rtol=1e-12)
    xs = np.linspace(-15, 15, 601)
    xx, yy = np.meshgrid(xs, xs)
    mass = g.pdf(np.c_[xx.ravel(), yy.ravel()]).sum() * (xs[1] - xs[0]) ** 2
    assert mass == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("dim", [2, 3])
def test_mahalanobis_matches_explicit_inverse(dim):
    """Against ``d^T Sigma^-1 d`` with numpy's inverse, for points near and 100 m away
    from thin components (the GCs' scale against the map's)."""
    rng = np.random.default_rng(dim)
    k = 7
    a = rng.normal(size=(k, dim, dim)) * 0.3
    covs = a @ np.swapaxes(a, 1, 2) + 0.01 * np.eye(dim)
    means = rng.normal(size=(k, dim)) * 50
    g = GaussianMixture(np.full(k, 1 / k), means, covs)
    pts = np.concatenate([means + rng.normal(size=(k, dim)) * 0.1,
                          rng.normal(size=(40, dim)) * 100])
    diff = pts[:, None, :] - means[None]
    ref = np.einsum("nki,kij,nkj->nk", diff, np.linalg.inv(covs), diff)
    np.testing.assert_allclose(g.mahalanobis(pts) ** 2, ref, rtol=1e-10)


def test_sampling_moments_within_four_sigma():
    g = GaussianMixture([0.25, 0.75], [[0, 0], [4, -2]], [np.diag([1.0, 2.0]), np.eye(2)])
    n = 200_000
    x = g.sample(n, seed=1)
    mean = g.weights @ g.means
    # Mixture covariance: E[Sigma_j] + Cov(mu_j).
    diff = g.means - mean
    cov = np.einsum("k,kij->ij", g.weights, g.covariances) + (g.weights[:, None] * diff).T @ diff
    se = np.sqrt(np.diag(cov) / n)
    assert np.all(np.abs(x.mean(axis=0) - mean) < 4 * se)
    np.testing.assert_array_equal(g.sample(10, seed=5), g.sample(10, seed=5))


# ------------------------------------------------------------------------------------ W2

def test_w2_equal_covariances_is_mean_distance():
    c = random_spd(np.random.default_rng(1))
    assert w2_gaussian([0, 0], c, [3, 4], c) == pytest.approx(5.0, rel=1e-12)


def test_w2_commuting_covariances_closed_form():
    a, b = np.array([1.0, 4.0]), np.array([9.0, 0.25])
    expected = np.sqrt(1.0 + np.sum((np.sqrt(a) - np.sqrt(b)) ** 2))
    assert w2_gaussian([0, 0], np.diag(a), [1, 0], np.diag(b)) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("d", [2, 3])
def test_w2_against_literal_eq1(d):
    rng = np.random.default_rng(d)
    for _ in range(20):
        m1, m2 = rng.normal(size=d), rng.normal(size=d)
        c1, c2 = random_spd(rng, d), random_spd(rng, d)
        assert w2_gaussian(m1, c1, m2, c2) == pytest.approx(bures_reference(m1, c1, m2, c2),
                                                           rel=1e-9, abs=1e-12)


def test_pairwise_matches_single_calls():
    rng = np.random.default_rng(2)
    m1, m2 = rng.normal(size=(4, 2)), rng.normal(size=(5, 2))
    c1 = np.array([random_spd(rng) for _ in range(4)])
    c2 = np.array([random_spd(rng) for _ in range(5)])
    table = w2_squared_pairwise(m1, c1, m2, c2)
    for i in range(4):
        for j in range(5):
            assert table[i, j] == pytest.approx(w2_gaussian(m1[i], c1[i], m2[j], c2[j]) ** 2,
                                                rel=1e-12)


def test_sqrtm_psd_handles_singular_matrices():
    m = np.array([[1.0, 1.0], [1.0, 1.0]])
    r = sqrtm_psd(m)
    np.testing.assert_allclose(r @ r, m, atol=1e-14)


spd = st.tuples(st.floats(0.05, 5), st.floats(0.05, 5), st.floats(-0.95, 0.95)).map(
    lambda t: np.array([[t[0], t[2] * np.sqrt(t[0] * t[1])], [t[2] * np.sqrt(t[0] * t[1]), t[1]]]))
vec = st.tuples(st.floats(-10, 10), st.floats(-10, 10)).map(np.array)


@given(vec, spd, vec, spd)
def test_w2_symmetric_and_zero_on_itself(m1, c1, m2, c2):
    assert w2_gaussian(m1, c1, m2, c2) == pytest.approx(w2_gaussian(m2, c2, m1, c1), rel=1e-9,
                                                        abs=1e-9)
    assert w2_gaussian(m1, c1, m1, c1) == pytest.approx(0.0, abs=1e-6)


@given(vec, spd, vec, spd, vec, spd)
def test_w2_triangle_inequality(m1, c1, m2, c2, m3, c3):
    d12, d23 = w2_gaussian(m1, c1, m2, c2), w2_gaussian(m2, c2, m3, c3)
    assert w2_gaussian(m1, c1, m3, c3) <= d12 + d23 + 1e-7


def test_w2_mixture_equals_assignment_for_equal_weights():
    """Equal weights 1/n: the transport LP has a permutation optimum (Birkhoff)."""
    rng = np.random.default_rng(4)
    n = 6
    p = GaussianMixture(np.full(n, 1 / n), rng.normal(size=(n, 2)) * 5,
                        [random_spd(rng) for _ in range(n)])
    q = GaussianMixture(np.full(n, 1 / n), rng.normal(size=(n, 2)) * 5,
                        [random_spd(rng) for _ in range(n)])
    cost = w2_squared_pairwise(p.means, p.covariances, q.means, q.covariances)
    rows, cols = linear_sum_assignment(cost)
    dist, plan = w2_mixture(p, q)
    assert dist**2 == pytest.approx(cost[rows, cols].sum() / n, rel=1e-9)
    np.testing.assert_allclose(plan.sum(axis=1), p.weights, atol=1e-9)
    np.testing.assert_allclose(plan.sum(axis=0), q.weights, atol=1e-9)
    assert w2_mixture(p, p)[0] == pytest.approx(0.0, abs=1e-6)


# ---------------------------------------------------------------------------- geodesics

def test_gaussian_geodesic_is_a_constant_speed_geodesic():
    rng = np.random.default_rng(6)
    m1, m2 = rng.normal(size=2), rng.normal(size=2) * 3
    c1, c2 = random_spd(rng), random_spd(rng, scale=3)
    total = w2_gaussian(m1, c1, m2, c2)
    for t in (0.0, 0.25, 0.5, 1.0):
        mt, ct = gaussian_geodesic(m1, c1, m2, c2, t)
        assert w2_gaussian(m1, c1, mt, ct) == pytest.approx(t * total, rel=1e-7, abs=1e-7)
        assert w2_gaussian(mt, ct, m2, c2) == pytest.approx((1 - t) * total, rel=1e-7, abs=1e-7)


def test_interpolated_mixture_endpoints():
    p = GaussianMixture([0.5, 0.5], [[0, 0], [0, 10]], np.eye(2))
    q = GaussianMixture([1.0], [[10, 5]], np.eye(2) * 2)
    start, end = interpolate_mixtures(p, q, 0.0), interpolate_mixtures(p, q, 1.0)
    np.testing.assert_allclose(np.sort(start.means[:, 1]), [0, 10], atol=1e-12)
    np.testing.assert_allclose(end.means, [[10, 5], [10, 5]], atol=1e-12)
    np.testing.assert_allclose(end.covariances, [np.eye(2) * 2] * 2, atol=1e-12)
    half = interpolate_mixtures(p, q, 0.5)
    assert w2_mixture(p, half)[0] == pytest.approx(0.5 * w2_mixture(p, q)[0], rel=1e-6)
    with pytest.raises(ValueError, match="t must be"):
        interpolate_mixtures(p, q, 1.5)


# ------------------------------------------------------------------------------------ EM

def test_em_recovers_separated_components():
    truth = GaussianMixture([0.3, 0.7], [[0, 0], [30, 10]], [np.eye(2) * 4, np.diag([9, 1])])
    x = truth.sample(3000, seed=2)
    fit = fit_gmm(x, seed=0)
    assert fit.n_components == 2
    order = np.argsort(fit.means[:, 0])
    np.testing.assert_allclose(fit.weights[order], truth.weights, atol=0.03)
    np.testing.assert_allclose(fit.means[order], truth.means, atol=0.3)
    with pytest.raises(ValueError, match="at least 2"):
        fit_gmm([[0.0, 0.0]])


@pytest.mark.parametrize("cap", [1, 3, 5, 12])
def test_merged_small_caps_the_components_by_brute_force(cap):
    """At most ``cap`` components: the heaviest ``cap`` kept as they are (means and
    covariances), every other one's weight added to the kept one with the nearest mean
    (brute force over the pairs), the total weight kept."""
    rng = np.random.default_rng(cap)
    n = 12
    w = rng.random(n) + 0.1
    w /= w.sum()
    means = rng.uniform(-50, 50, (n, 2))
    covs = np.array([np.eye(2) * (1 + i) for i in range(n)])
    gmm = GaussianMixture(w, means, covs)
    out = gmm.merged_small(0.0, max_components=cap)
    kept = sorted(np.argsort(-w)[:cap])
    assert out.n_components == min(cap, n)
    np.testing.assert_array_equal(out.means, means[kept])
    np.testing.assert_array_equal(out.covariances, covs[kept])
    expected = w[kept].copy()
    for j in set(range(n)) - set(kept):
        d = [np.sum((means[k] - means[j]) ** 2) for k in kept]
        expected[int(np.argmin(d))] += w[j]
    np.testing.assert_allclose(out.weights, expected / expected.sum(), rtol=1e-12)
    assert abs(out.weights.sum() - 1) < 1e-12


def test_merged_small_applies_the_weight_floor_before_the_cap():
    w = np.array([0.5, 0.3, 0.15, 0.05])
    gmm = GaussianMixture(w, np.array([[0, 0], [10, 0], [20, 0], [21, 0]], float),
                          np.array([np.eye(2)] * 4))
    assert gmm.merged_small(0.1, max_components=8).n_components == 3       # the floor
    two = gmm.merged_small(0.1, max_components=2)                            # then the cap
    np.testing.assert_allclose(two.weights, [0.5, 0.5])
    with pytest.raises(ValueError, match="max_components"):
        gmm.merged_small(0.0, max_components=0)


def test_from_dict_inverts_to_dict_and_checks_the_record():
    rng = np.random.default_rng(5)
    a = rng.normal(size=(3, 2, 2))
    gmm = GaussianMixture(np.array([0.2, 0.5, 0.3]), rng.normal(size=(3, 2)),
                          a @ a.transpose(0, 2, 1) + np.eye(2))
    back = GaussianMixture.from_dict(json.loads(json.dumps(gmm.to_dict())))
    np.testing.assert_array_equal(back.weights, gmm.weights)
    np.testing.assert_array_equal(back.means, gmm.means)
    np.testing.assert_array_equal(back.covariances, gmm.covariances)
    with pytest.raises(ValueError, match="covariances"):
        GaussianMixture.from_dict({"weights": [1.0], "means": [[0.0, 0.0]]})


def test_fit_gmm_fits_on_one_thread_and_restores_the_pools(monkeypatch):
    """EM's fits run with one BLAS and one OpenMP thread (fit_gmm's docstring: the threads
    cost more than they share out on these small arrays); the pools are as before after."""
    from sklearn.mixture import GaussianMixture as SkGaussianMixture

    from tests.conftest import pool_threads

    before, seen = pool_threads(), []
    fit = SkGaussianMixture.fit

    def spy(self, x, y=None):
        seen.append(set(pool_threads().values()))
        return fit(self, x, y)

    monkeypatch.setattr(SkGaussianMixture, "fit", spy)
    rng = np.random.default_rng(3)
    fit_gmm(np.vstack([rng.normal(0, 1, (40, 2)), rng.normal(8, 1, (40, 2))]), seed=0)
    assert seen and all(s == {1} for s in seen)
    assert pool_threads() == before

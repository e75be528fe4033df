"""scripts/target_rim.py against closed forms, an exact distribution and finite differences."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import multivariate_normal, ncx2

from crover_opt.gmm import GaussianMixture
from scripts.target_rim import (
    SHELLS,
    TARGET_REGIONS,
    area_cross_terms,
    exits_after,
    mixture_shells,
)

H = 1.0
ISOTROPIC = GaussianMixture(np.array([0.4, 0.6]), np.array([[0.0, 0.0], [0.0, 60.0]]),
                            np.array([100.0 * np.eye(2)] * 2))
ANISOTROPIC = GaussianMixture(np.array([1.0]), np.array([[1.0, -2.0]]),
                              np.array([[[90.0, 20.0], [20.0, 40.0]]]))


def _points():
    # robots along a ray through the first component's rim (Mahalanobis 0 to 4) and a few
    # elsewhere, the second component's far side included
    ray = np.linspace(0.0, 40.0, 41)[:, None] * np.array([[0.6, -0.8]])
    return np.vstack([ray, [[5.0, 70.0], [-20.0, 95.0], [3.0, 30.0]]])


def test_without_reach_it_is_the_package_cross_term():
    x = _points()
    value, _ = area_cross_terms(x, ISOTROPIC, H, np.inf)
    want = sum(w * multivariate_normal(m, c + H * H * np.eye(2)).pdf(x)
               for w, m, c in zip(ISOTROPIC.weights, ISOTROPIC.means, ISOTROPIC.covariances,
                                  strict=True))
    np.testing.assert_allclose(value, want, rtol=1e-12)


def test_truncation_against_the_exact_disc_probability():
    """Isotropic component: the kernel-weighted mass inside the reach disc is exactly
    N(x; mu, Sigma + h^2 I) times a noncentral chi-square CDF; the tangent-line form used
    differs from it by the disc's curvature, at most phi(0) s / r in probability."""
    reach, sigma2 = 3.0, 100.0
    one = GaussianMixture(np.ones(1), np.zeros((1, 2)), np.array([sigma2 * np.eye(2)]))
    x = np.linspace(0.0, 40.0, 81)[:, None] * np.array([[1.0, 0.0]])
    got, _ = area_cross_terms(x, one, H, reach)
    s2 = H * H / (sigma2 + H * H)                    # whitened posterior variance
    rho = np.abs(x[:, 0]) * np.sqrt(sigma2) / (sigma2 + H * H)
    inside = ncx2.cdf(reach**2 / s2, 2, rho**2 / s2)
    dens = multivariate_normal(np.zeros(2), (sigma2 + H * H) * np.eye(2)).pdf(x)
    exact = dens * inside / (1 - np.exp(-reach**2 / 2))
    bound = np.exp(0) / np.sqrt(2 * np.pi) * np.sqrt(s2) / reach
    assert np.all(np.abs(got - exact) <= bound * dens / (1 - np.exp(-reach**2 / 2)) + 1e-18)
    # deep inside it is the untruncated term over Z; far outside it vanishes
    assert got[0] == pytest.approx(dens[0] / (1 - np.exp(-reach**2 / 2)), rel=1e-12)
    assert got[-1] < 1e-12 * dens[-1]          # 10 s beyond the rim


def test_truncated_integral_against_monte_carlo_anisotropic():
    """c(x) = (1/Z) E_{y ~ N(x, h^2 I)}[N(y; mu, Sigma) 1(maha(y) <= reach)]; 2e5 draws per
    point, compared within 4 standard errors plus the curvature bound of the tangent form."""
    reach = 3.0
    mu, cov = ANISOTROPIC.means[0], ANISOTROPIC.covariances[0]
    rng = np.random.default_rng(5)
    inv = np.linalg.inv(cov)
    lam = np.linalg.eigvalsh(cov)
    s = np.sqrt(np.max(H * H / (lam + H * H)))       # the widest radial spread
    z = 1 - np.exp(-reach**2 / 2)
    # points inside, on the rim along both axes, and just outside
    axes = np.linalg.eigh(cov)[1]
    pts = [mu, mu + 2.0 * np.sqrt(lam[0]) * axes[:, 0]]
    for k in range(2):
        for m in (2.9, 3.0, 3.1):
            pts.append(mu + m * np.sqrt(lam[k]) * axes[:, k])
    pts = np.array(pts)
    got, _ = area_cross_terms(pts, ANISOTROPIC, H, reach)
    pdf = multivariate_normal(mu, cov)
    for x, g in zip(pts, got, strict=True):
        y = x + H * rng.standard_normal((200_000, 2))
        d = y - mu
        inside = np.einsum("ni,ij,nj->n", d, inv, d) <= reach**2
        f = pdf.pdf(y) * inside / z
        se = f.std(ddof=1) / np.sqrt(len(f))
        dens = multivariate_normal(mu, cov + H * H * np.eye(2)).pdf(x) / z
        curvature = s / reach / np.sqrt(2 * np.pi) * dens
        assert abs(g - f.mean()) <= 4 * se + curvature


@pytest.mark.parametrize("gmm", [ISOTROPIC, ANISOTROPIC], ids=["isotropic", "anisotropic"])
def test_gradient_against_finite_differences(gmm):
    x = _points()
    _, grad = area_cross_terms(x, gmm, H, 3.0)
    eps = 1e-5
    fd = np.zeros_like(x)
    for k in range(2):
        e = np.zeros(2)
        e[k] = eps
        fd[:, k] = (area_cross_terms(x + e, gmm, H, 3.0)[0]
                    - area_cross_terms(x - e, gmm, H, 3.0)[0]) / (2 * eps)
    scale = np.abs(fd).max()
    np.testing.assert_allclose(grad, fd, atol=1e-6 * scale)


def test_mixture_shells_of_one_component_are_the_closed_form():
    """A 2-D Gaussian's Mahalanobis distance m has P(m > r) = exp(-r^2 / 2)."""
    one = GaussianMixture(np.ones(1), np.array([[3.0, 4.0]]), np.array([[[9.0, 2.0],
                                                                         [2.0, 5.0]]]))
    samples = 400_000
    got = np.array(mixture_shells(one, samples=samples, seed=3))
    edges = np.array(SHELLS)
    tail = np.exp(-edges**2 / 2)
    want = (tail[:-1] - tail[1:]) * 100
    se = np.sqrt(want / 100 * (1 - want / 100) / samples) * 100
    assert np.all(np.abs(got - want) <= 4 * se + 1e-12)


def test_exits_are_counted_where_the_robot_is_after_leaving():
    # 3 robots over 5 rows: robot 0 leaves at row 1 -> 2 (at x = 145), robot 1 leaves at
    # rows 0 -> 1 (waist) and again 3 -> 4 (elsewhere), robot 2 never leaves
    maha = np.array([[1.0, 2.0, 1.0], [2.0, 3.5, 1.0], [3.2, 2.0, 1.0], [3.3, 2.0, 1.0],
                     [2.0, 3.1, 1.0]])
    positions = np.zeros((5, 3, 2))
    positions[2, 0] = [145.0, 40.0]
    positions[1, 1] = [170.0, 90.0]
    positions[4, 1] = [100.0, 10.0]
    got = exits_after(maha, positions, 3.0, TARGET_REGIONS)
    assert list(got.values()) == [1, 1, 1]
    assert list(exits_after(maha, positions, 3.0, TARGET_REGIONS, after_row=1).values()) \
        == [1, 0, 1]
    # the first region that holds the point takes it
    both = {"a": (0.0, 200.0, 0.0, 200.0), "b": (140.0, 150.0, 0.0, 100.0)}
    assert exits_after(maha, positions, 3.0, both) == {"a": 3, "b": 0, "elsewhere": 0}

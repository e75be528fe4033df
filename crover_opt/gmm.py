"""Gaussian mixtures of the swarm state and their Wasserstein geometry (section III-A).

``GaussianMixture`` is the macroscopic state of the swarm: ``weights`` (K,), ``means``
(K, d) in metres and ``covariances`` (K, d, d) in square metres.  W2 between Gaussians is
eq. (1) (the Bures formula); W2 between mixtures is eq. (2), the discrete transport LP over
the component weights.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog

from .threads import one_thread

__all__ = [
    "GaussianMixture",
    "w2_gaussian",
    "w2_squared_pairwise",
    "w2_mixture",
    "gaussian_geodesic",
    "interpolate_mixtures",
    "fit_gmm",
    "sqrtm_psd",
    "gaussian_densities",
]

# Weights must sum to one within this tolerance (the scenario contract uses the same).
WEIGHT_SUM_TOL = 1e-6


def sqrtm_psd(matrix: np.ndarray) -> np.ndarray:
    """Principal square root of symmetric positive semi-definite matrices ``(..., d, d)``.

    Symmetric eigendecomposition with negative round-off eigenvalues clipped to zero: stable
    where ``scipy.linalg.sqrtm`` (Schur based) returns complex noise for singular input.
    """
    m = np.asarray(matrix, dtype=float)
    sym = 0.5 * (m + np.swapaxes(m, -1, -2))
    vals, vecs = np.linalg.eigh(sym)
    root = np.sqrt(np.clip(vals, 0.0, None))
    return np.einsum("...ij,...j,...kj->...ik", vecs, root, vecs)


def _mahalanobis_sq(points, means: np.ndarray, covariances: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Squared Mahalanobis distances ``(n, K)`` and Cholesky factors ``(K, d, d)``.

    ``|L_k^-1 (x_i - mu_k)|^2`` with ``L_k`` the Cholesky factor of ``Sigma_k``: the K
    inverses of the triangular factors are formed once and applied to all points by
    d(d+1)/2 vectorised products, instead of one batched LAPACK solve per (point,
    component) pair: 0.8 us a pair before, 0.21 s for EstGMM's 1000 outliers of a
    10,000-robot swarm against scenario1's 261 GCs; 7x less after (an idle-core ratio).
    """
    x = np.atleast_2d(np.asarray(points, dtype=float))
    chol = np.linalg.cholesky(covariances)
    inv_chol = np.linalg.inv(chol)                                  # (K, d, d), lower
    diff = x[:, None, :] - means[None, :, :]
    z = np.zeros_like(diff)                                        # z = L^-1 diff
    for i in range(diff.shape[-1]):
        for j in range(i + 1):
            z[..., i] += inv_chol[None, :, i, j] * diff[..., j]
    return np.einsum("nkd,nkd->nk", z, z), chol


def gaussian_densities(points, means, covariances) -> np.ndarray:
    """``N(x_i; mu_k, Sigma_k)`` for every point and Gaussian, ``(n, K)``."""
    mu = np.atleast_2d(np.asarray(means, dtype=float))
    cov = np.asarray(covariances, dtype=float).reshape(len(mu), mu.shape[1], mu.shape[1])
    maha, chol = _mahalanobis_sq(points, mu, cov)
    log_det = 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
    log_norm = -0.5 * (mu.shape[1] * np.log(2 * np.pi) + log_det)
    return np.exp(log_norm[None, :] - 0.5 * maha)


def _check_covariances(covs: np.ndarray, name: str) -> None:
    if not np.all(np.isfinite(covs)):
        raise ValueError(f"{name} must be finite")
    asym = np.abs(covs - np.swapaxes(covs, -1, -2)).max(axis=(-1, -2))
    scale = np.abs(covs).max(axis=(-1, -2))
    if np.any(asym > 1e-9 * np.maximum(scale, 1e-300)):
        raise ValueError(f"{name} must be symmetric")
    if np.any(np.linalg.eigvalsh(covs)[..., 0] <= 0):
        raise ValueError(f"{name} must be positive definite")


@dataclass(frozen=True, eq=False)
class GaussianMixture:
    """A mixture ``sum_j w_j N(mu_j, Sigma_j)``.

    Parameters
    ----------
    weights : (K,) array, non-negative, summing to 1
    means : (K, d) array, metres
    covariances : (K, d, d) array of symmetric positive definite matrices, or one (d, d)
        matrix shared by every component
    """

    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray

    def __post_init__(self) -> None:
        w = np.atleast_1d(np.asarray(self.weights, dtype=float)).copy()
        mu = np.asarray(self.means, dtype=float).copy()
        if mu.ndim == 1:
            mu = mu[None, :]
        cov = np.asarray(self.covariances, dtype=float).copy()
        if w.ndim != 1:
            raise ValueError(f"weights must be 1-D, got shape {w.shape}")
        if mu.ndim != 2 or len(mu) != len(w):
            raise ValueError(f"means must have shape ({len(w)}, d), got {mu.shape}")
        d = mu.shape[1]
        if cov.shape == (d, d):
            cov = np.broadcast_to(cov, (len(w), d, d)).copy()
        if cov.shape != (len(w), d, d):
            raise ValueError(f"covariances must have shape ({len(w)}, {d}, {d}), got {cov.shape}")
        if not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ValueError("weights must be non-negative finite numbers")
        if abs(w.sum() - 1.0) > WEIGHT_SUM_TOL:
            raise ValueError(f"weights must sum to 1, got sum(weights) = {w.sum():.9g}")
        if not np.all(np.isfinite(mu)):
            raise ValueError("means must be finite")
        _check_covariances(cov, "covariances")
        for arr in (w, mu, cov):
            arr.setflags(write=False)
        object.__setattr__(self, "weights", w)
        object.__setattr__(self, "means", mu)
        object.__setattr__(self, "covariances", cov)

    @property
    def n_components(self) -> int:
        return len(self.weights)

    @property
    def dim(self) -> int:
        return self.means.shape[1]

    def component_pdfs(self, points) -> np.ndarray:
        """Density of each component at each point, ``(n, K)`` (weights not applied)."""
        return gaussian_densities(points, self.means, self.covariances)

    def pdf(self, points) -> np.ndarray:
        """Mixture density at each point, ``(n,)``."""
        return self.component_pdfs(points) @ self.weights

    def mahalanobis(self, points) -> np.ndarray:
        """Mahalanobis distance of each point to each component, ``(n, K)``."""
        return np.sqrt(_mahalanobis_sq(points, self.means, self.covariances)[0])

    def sample(self, n: int, *, seed: int | np.random.Generator | None = None) -> np.ndarray:
        """``n`` independent samples, ``(n, d)``; a seed makes them reproducible."""
        rng = np.random.default_rng(seed)
        labels = rng.choice(self.n_components, size=n, p=self.weights / self.weights.sum())
        chol = np.linalg.cholesky(self.covariances)
        z = rng.standard_normal((n, self.dim))
        return self.means[labels] + np.einsum("nij,nj->ni", chol[labels], z)

    def merged_small(self, min_weight: float,
                     max_components: int | None = None) -> GaussianMixture:
        """Fold every component lighter than ``min_weight`` into the nearest heavier one,
        and then, while more than ``max_components`` remain, the lightest ones too.

        The weight moves to the kept component whose mean is closest, so the total and (to
        first order) the spatial distribution are kept while the number of components
        shrinks.  The heaviest component always stays.  Ties in weight keep the earlier
        component.
        """
        keep = self.weights >= min_weight
        keep[np.argmax(self.weights)] = True
        if max_components is not None:
            if max_components < 1:
                raise ValueError(f"max_components must be >= 1, got {max_components}")
            if keep.sum() > max_components:
                order = np.argsort(-self.weights, kind="stable")
                keep[:] = False
                keep[order[:max_components]] = True
        if np.all(keep):
            return self
        kept = np.nonzero(keep)[0]
        w = self.weights[kept].copy()
        for j in np.nonzero(~keep)[0]:
            nearest = np.argmin(np.sum((self.means[kept] - self.means[j]) ** 2, axis=1))
            w[nearest] += self.weights[j]
        return GaussianMixture(w / w.sum(), self.means[kept], self.covariances[kept])

    def to_dict(self) -> dict:
        """The mixture as plain lists (plan.json's form)."""
        return {
            "weights": self.weights.tolist(),
            "means": self.means.tolist(),
            "covariances": self.covariances.tolist(),
        }

    @classmethod
    def from_dict(cls, record: dict) -> GaussianMixture:
        """The mixture of :meth:`to_dict`'s form (plan.json's ``state`` and ``planned``);
        checked as the constructor checks its arrays."""
        missing = [key for key in ("weights", "means", "covariances") if key not in record]
        if missing:
            raise ValueError(f"a mixture record needs {', '.join(missing)}")
        return cls(np.asarray(record["weights"], dtype=float),
                   np.asarray(record["means"], dtype=float),
                   np.asarray(record["covariances"], dtype=float))


def w2_squared_pairwise(means1, covs1, means2, covs2) -> np.ndarray:
    """Squared W2 (eq. 1) between every pair of Gaussians, ``(K1, K2)``.

    In two dimensions the trace of the Bures cross term has the closed form
    ``tr (S1^1/2 S2 S1^1/2)^1/2 = sqrt(tr(S1 S2) + 2 sqrt(det S1 det S2))``
    (for a 2x2 PSD matrix M, ``tr sqrt(M) = sqrt(tr M + 2 sqrt(det M))``), which is exact,
    cheap and vectorised.  Other dimensions use symmetric eigendecompositions.
    """
    m1 = np.atleast_2d(np.asarray(means1, dtype=float))
    m2 = np.atleast_2d(np.asarray(means2, dtype=float))
    c1 = np.asarray(covs1, dtype=float).reshape(len(m1), m1.shape[1], m1.shape[1])
    c2 = np.asarray(covs2, dtype=float).reshape(len(m2), m2.shape[1], m2.shape[1])
    mean_term = ((m1[:, None, :] - m2[None, :, :]) ** 2).sum(axis=-1)
    tr1 = np.trace(c1, axis1=1, axis2=2)
    tr2 = np.trace(c2, axis1=1, axis2=2)
    if m1.shape[1] == 2:
        tr12 = np.einsum("aij,bji->ab", c1, c2)
        det_prod = np.linalg.det(c1)[:, None] * np.linalg.det(c2)[None, :]
        cross = np.sqrt(np.clip(tr12 + 2.0 * np.sqrt(np.clip(det_prod, 0, None)), 0, None))
    else:
        r1 = sqrtm_psd(c1)
        inner = np.einsum("aij,bjk,akl->abil", r1, c2, r1)
        inner = 0.5 * (inner + np.swapaxes(inner, -1, -2))
        cross = np.sqrt(np.clip(np.linalg.eigvalsh(inner), 0, None)).sum(axis=-1)
    w2sq = mean_term + tr1[:, None] + tr2[None, :] - 2.0 * cross
    return np.clip(w2sq, 0.0, None)


def w2_gaussian(mean1, cov1, mean2, cov2) -> float:
    """W2 distance between two Gaussians, eq. (1)."""
    m1 = np.atleast_1d(np.asarray(mean1, dtype=float))
    m2 = np.atleast_1d(np.asarray(mean2, dtype=float))
    d = len(m1)
    c1 = np.asarray(cov1, dtype=float).reshape(1, d, d)
    c2 = np.asarray(cov2, dtype=float).reshape(1, d, d)
    return float(np.sqrt(w2_squared_pairwise(m1[None], c1, m2[None], c2)[0, 0]))


def w2_mixture(p: GaussianMixture, q: GaussianMixture) -> tuple[float, np.ndarray]:
    """W2 between mixtures, eq. (2), and the optimal coupling of their weights.

    Returns
    -------
    distance : float
        ``sqrt(min_pi sum_ij W2^2(g_i, g_j) pi_ij)`` over couplings of the weight vectors.
    plan : (K1, K2) array
        The optimal coupling ``pi``.
    """
    cost = w2_squared_pairwise(p.means, p.covariances, q.means, q.covariances)
    k1, k2 = cost.shape
    a_rows = np.kron(np.eye(k1), np.ones((1, k2)))
    a_cols = np.kron(np.ones((1, k1)), np.eye(k2))
    res = linprog(cost.ravel(), A_eq=np.vstack([a_rows, a_cols]),
                  b_eq=np.concatenate([p.weights, q.weights]), bounds=(0, None), method="highs")
    if not res.success:  # pragma: no cover - the transport LP is always feasible and bounded
        raise RuntimeError(f"transport LP failed: {res.message}")
    plan = np.clip(res.x.reshape(k1, k2), 0.0, None)
    return float(np.sqrt(max(res.fun, 0.0))), plan


def gaussian_geodesic(mean1, cov1, mean2, cov2, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Point at fraction ``t`` of the W2 geodesic (displacement interpolation).

    ``mu_t = (1 - t) mu1 + t mu2``, ``Sigma_t = ((1 - t) I + t T) Sigma1 ((1 - t) I + t T)``
    with ``T = S1^-1/2 (S1^1/2 S2 S1^1/2)^1/2 S1^-1/2`` the optimal transport map.
    """
    m1, m2 = np.asarray(mean1, float), np.asarray(mean2, float)
    c1, c2 = np.asarray(cov1, float), np.asarray(cov2, float)
    r1 = sqrtm_psd(c1)
    r1_inv = np.linalg.inv(r1)
    transport = r1_inv @ sqrtm_psd(r1 @ c2 @ r1) @ r1_inv
    eye = np.eye(len(m1))
    step = (1 - t) * eye + t * transport
    cov_t = step @ c1 @ step.T
    return (1 - t) * m1 + t * m2, 0.5 * (cov_t + cov_t.T)


def interpolate_mixtures(p: GaussianMixture, q: GaussianMixture, t: float,
                         plan: np.ndarray | None = None,
                         min_mass: float = 1e-9) -> GaussianMixture:
    """The mixture at fraction ``t`` between ``p`` and ``q`` (section IV-A, after eq. 10).

    Each pair ``(i, j)`` that the coupling ``plan`` moves mass along (default: the optimal
    coupling of eq. 2) contributes the component ``gaussian_geodesic(g_i, g_j, t)`` with
    weight ``plan[i, j]``: the geodesic of eq. (2) in the space of mixtures.  At ``t = 0`` it
    has the components of ``p`` and at ``t = 1`` those of ``q``, with the same weights.
    """
    if not 0.0 <= t <= 1.0:
        raise ValueError(f"t must be in [0, 1], got {t}")
    if plan is None:
        _, plan = w2_mixture(p, q)
    plan = np.asarray(plan, dtype=float)
    ii, jj = np.nonzero(plan > min_mass)
    weights = plan[ii, jj]
    means, covs = [], []
    for i, j in zip(ii, jj, strict=True):
        m, c = gaussian_geodesic(p.means[i], p.covariances[i], q.means[j], q.covariances[j], t)
        means.append(m)
        covs.append(c)
    return GaussianMixture(weights / weights.sum(), np.array(means), np.array(covs))


def fit_gmm(points, n_components: int | None = None, *, max_components: int = 8,
            seed: int = 0, reg_covar: float = 1e-6) -> GaussianMixture:
    """EM fit of a mixture to points (scikit-learn), the initial swarm GMM of section IV-B.

    With ``n_components=None`` the number of components in ``1..max_components`` (at most
    one per two points) minimises the Bayesian information criterion.

    The fits run on one BLAS and one OpenMP thread: their arrays are a few thousand points
    by 2, and on the 2-core machine two threads cost more than they share out.  Measured
    (``scripts/em_threads.py``, session 32, the 30 start swarms of the reproduction's
    comparison cells): the median fit took 1.7-2.1x longer with the two threads as loaded
    (scenario1, 1000 robots: 0.207 against 0.099 s), and gave the same mixtures to the
    bit; at 25 robots the k-means start took 5 ms a call with two threads (why was not
    profiled further).
    """
    from sklearn.mixture import GaussianMixture as SkGaussianMixture

    x = np.atleast_2d(np.asarray(points, dtype=float))
    if len(x) < 2:
        raise ValueError(f"fit_gmm needs at least 2 points, got {len(x)}")
    candidates = ([n_components] if n_components is not None
                  else range(1, max(1, min(max_components, len(x) // 2)) + 1))
    best, best_bic = None, np.inf
    with one_thread():
        for k in candidates:
            model = SkGaussianMixture(n_components=k, covariance_type="full",
                                      random_state=seed, reg_covar=reg_covar, n_init=1)
            model.fit(x)
            bic = model.bic(x)
            if bic < best_bic:
                best, best_bic = model, bic
    assert best is not None
    w = best.weights_ / best.weights_.sum()
    return GaussianMixture(w, best.means_, best.covariances_)

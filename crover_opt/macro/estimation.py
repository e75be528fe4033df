"""The swarm GMM from robot positions (section IV-B): EM at the start, EstGMM (Alg. 1) after.

EstGMM keeps the plan ``p*_k``'s components as the GMM of the robots that follow it and
represents each outlier (a robot where ``p*_k`` has density below ``eta``) by its most likely
GC of C; the two parts are merged with weights proportional to their robot counts, and
(unlike Alg. 1 as written, see :func:`est_gmm`) each planned component weighs the share of
the inliers that most likely come from it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..gmm import GaussianMixture, fit_gmm
from .discretization import GCSet

__all__ = ["EstGMMResult", "INLIER_WEIGHTS", "initial_gmm", "est_gmm", "outlier_threshold"]


@dataclass(frozen=True, eq=False)
class EstGMMResult:
    """``gmm`` is p_k^est; ``outliers`` flags the outlier robots; ``outlier_gcs`` are the
    GCs (indices into C) that represent them."""

    gmm: GaussianMixture
    outliers: np.ndarray
    outlier_gcs: np.ndarray

    @property
    def n_outliers(self) -> int:
        return int(self.outliers.sum())


def initial_gmm(positions, *, max_components: int = 8, seed: int = 0,
                min_variance: float = 1e-6) -> GaussianMixture:
    """p_0 by EM (scikit-learn) with the number of components chosen by BIC (Alg. 3, l. 2).

    ``min_variance`` (m^2) is added to every covariance's diagonal during EM (scikit-learn's
    ``reg_covar``); callers pass the robot radius squared, the GC set's own lower bound of
    (21c): no part of a swarm is narrower than a robot.  Without it BIC rewards components
    that collapse onto two or three robots, which only small swarms can afford: on
    scenario1 and scenario2 25 robots got 8 components and 50-1000 robots 2 (floor 1e-6
    m^2); with the floor r^2 every size from 25 to 1000 gets 2 (narrow_passages: 1 at 25-50
    robots, 3 at 250-1000, where its three start clusters become resolvable).
    """
    x = np.atleast_2d(np.asarray(positions, dtype=float))
    if len(x) == 1:     # one robot: EM has nothing to fit; the floor's disc around it
        return GaussianMixture(np.ones(1), x.copy(), float(min_variance) * np.eye(2)[None])
    return fit_gmm(x, max_components=max_components, seed=seed,
                   reg_covar=float(min_variance))


def outlier_threshold(planned: GaussianMixture, relative: float) -> float:
    """An absolute density threshold ``eta`` for Alg. 1 from a relative one.

    ``eta = relative * max_j w_j N(mu_j; mu_j, Sigma_j)``: the density a robot must reach, as
    a fraction of the plan's highest component peak.  A pdf threshold in 1/m^2 depends on
    the map's scale; this one does not (1e-3 flags robots beyond about 3.7 standard
    deviations of the heaviest component).
    """
    peaks = planned.weights / (2 * np.pi * np.sqrt(np.linalg.det(planned.covariances)))
    return float(relative * peaks.max())


# How the inliers' part of line 14 is weighted: "counts" (the default) gives each planned
# component the share of the robots that most likely come from it, the rule Alg. 1 applies
# to the outliers; "plan" keeps p*_k's own weights, as Alg. 1 is written.
INLIER_WEIGHTS = ("counts", "plan")


def est_gmm(gcs: GCSet, positions, planned: GaussianMixture, eta: float, *,
            inlier_weights: str = "counts") -> EstGMMResult:
    """Alg. 1: EstGMM.

    Parameters
    ----------
    gcs : the set C
    positions : (N_r, 2) robot positions, metres
    planned : p*_k, the planned mixture for the current step
    eta : absolute density threshold (1/m^2) below which a robot is an outlier
    inlier_weights : ``"counts"``: every robot, inlier or outlier, adds 1/N_r to the weight
        of the component it most likely comes from (planned components for inliers, GCs
        of C for outliers), and planned components that no inlier comes from drop out;
        ``"plan"``: the inliers keep p*_k's weights, scaled by their share (line 14 as
        written).  Alg. 1 as written assumes the inliers are spread as planned; a crowd
        that lags its plan is not: at 1000 robots on scenario1 and scenario2 components of
        p*_k kept 4-11 % of the weight with no robot near them, the mixture grew to 9-11
        components where 250 robots over the same area needed 5-6, and t_p with it
        (docs/design-notes.md, "EstGMM").
    """
    if inlier_weights not in INLIER_WEIGHTS:
        raise ValueError(f"inlier_weights must be one of {', '.join(INLIER_WEIGHTS)}, got "
                         f"{inlier_weights!r}")
    x = np.atleast_2d(np.asarray(positions, dtype=float))
    n_r = len(x)
    density = planned.pdf(x)                       # line 3
    outliers = density < eta                       # line 4
    n_out = int(outliers.sum())
    if inlier_weights == "counts" and n_out < n_r:
        likeliest = np.argmax(planned.component_pdfs(x[~outliers]) * planned.weights, axis=1)
        plan_weights = np.bincount(likeliest, minlength=planned.n_components) / n_r
    else:
        plan_weights = planned.weights * (n_r - n_out) / n_r
    if n_out == 0:
        return EstGMMResult(_without_empty(plan_weights, planned.means, planned.covariances),
                            outliers, np.zeros(0, dtype=int))
    likely = np.argmax(gcs.component_pdfs(x[outliers]), axis=1)   # lines 6-9
    counts = np.bincount(likely, minlength=gcs.size) / n_r        # line 10
    ids = np.nonzero(counts)[0]                                   # line 13
    if n_out == n_r:
        w = counts[ids]
        return EstGMMResult(GaussianMixture(w / w.sum(), gcs.means[ids], gcs.covariances[ids]),
                            outliers, ids)
    # Line 14: the inliers' components with their weights, the outliers' GCs with theirs.
    weights = np.concatenate([plan_weights, counts[ids]])
    means = np.concatenate([planned.means, gcs.means[ids]])
    covs = np.concatenate([planned.covariances, gcs.covariances[ids]])
    merged = _merge_identical(weights, means, covs)
    return EstGMMResult(merged, outliers, ids)


def _without_empty(weights, means, covs) -> GaussianMixture:
    """The mixture of the components with positive weight."""
    keep = weights > 0
    return GaussianMixture(weights[keep] / weights[keep].sum(), means[keep], covs[keep])


def _merge_identical(weights, means, covs) -> GaussianMixture:
    """Sum the weights of components that are the same Gaussian (a GC on both sides)."""
    key = np.round(np.c_[means, covs.reshape(len(covs), -1)], 9)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    w = np.zeros(len(first))
    np.add.at(w, inverse.ravel(), weights)
    return _without_empty(w, means[first], covs[first])

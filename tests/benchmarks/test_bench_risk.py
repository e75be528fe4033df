"""Speed of the risk core: the call the planner makes for every OptiGMM linearisation."""

from __future__ import annotations

import numpy as np
import pytest

from crover_opt.risk import gmm_risk_batch


@pytest.fixture(scope="module")
def planner_sized_batch():
    """50 obstacles x 2 horizon steps = 100 mixtures of 40 components (issue 2's size)."""
    rng = np.random.default_rng(0)
    b, k = 50 * 2, 40
    w = rng.dirichlet(np.full(k, 0.5), size=b)
    mu = rng.normal(-20.0, 10.0, (b, k))  # Y = -sd: most components well outside obstacles
    s = rng.uniform(2.0, 10.0, (b, k))
    return w, mu, s


def test_gmm_cvar_and_gradient_100x40(benchmark, planner_sized_batch):
    w, mu, s = planner_sized_batch
    out = benchmark(gmm_risk_batch, w, mu, s, 0.05, check=False)
    benchmark.extra_info.update(mixtures=w.shape[0], components=w.shape[1],
                                root_iterations=out.iterations)
    assert np.all(np.isfinite(out.cvar)) and out.grad.shape == w.shape


def test_gmm_cvar_and_gradient_100x40_checked(benchmark, planner_sized_batch):
    w, mu, s = planner_sized_batch
    benchmark(gmm_risk_batch, w, mu, s, 0.05, check=True)

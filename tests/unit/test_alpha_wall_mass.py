"""scripts/alpha_wall_mass.py against brute force and closed forms on small synthetic plans."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from crover_opt.geometry import Polygon
from crover_opt.gmm import GaussianMixture
from scripts.alpha_wall_mass import (
    compare_seed,
    component_risk,
    component_split,
    plan_terms,
    weight_shift,
)

SQUARE = Polygon(np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]]))
FAR_SQUARE = Polygon(np.array([[30.0, 0.0], [32.0, 0.0], [32.0, 2.0], [30.0, 2.0]]))


def _cvar(mean, std, alpha=0.05):
    """Eq. (7), written out."""
    return mean + std * stats.norm.pdf(stats.norm.ppf(1 - alpha)) / alpha


def _boundary(polygon, n=4001):
    v = np.vstack([polygon.vertices, polygon.vertices[:1]])
    t = np.linspace(0, 1, n)[:, None]
    return np.vstack([a + t * (b - a) for a, b in zip(v[:-1], v[1:], strict=True)])


def test_component_risk_against_a_dense_boundary():
    rng = np.random.default_rng(3)
    means = np.array([[5.0, 1.0], [-3.0, -4.0], [1.0, 9.0], [26.0, 1.5]])
    a = rng.normal(size=(4, 2, 2))
    covs = a @ a.transpose(0, 2, 1) + 0.1 * np.eye(2)
    d, sigma = component_risk(means, covs, [SQUARE, FAR_SQUARE])
    for k, (m, c) in enumerate(zip(means, covs, strict=True)):
        best = None
        for poly in (SQUARE, FAR_SQUARE):
            pts = _boundary(poly)
            dist = np.linalg.norm(pts - m, axis=1)
            i = int(np.argmin(dist))
            if best is None or dist[i] < best[0]:
                best = (dist[i], (m - pts[i]) / dist[i])
        assert d[k] == pytest.approx(best[0], abs=2e-3)
        assert sigma[k] == pytest.approx(np.sqrt(best[1] @ c @ best[1]), rel=2e-3)


def _plan(weights, means, stds):
    """A plan.json mixture record; :func:`_mixture` the mixture itself."""
    return {"weights": list(weights), "means": [list(m) for m in means],
            "covariances": [(s ** 2 * np.eye(2)).tolist() for s in stds]}


def _mixture(weights, means, stds):
    return GaussianMixture.from_dict(_plan(weights, means, stds))


def test_weight_shift_by_hand():
    # right of SQUARE (x = 2): A 2 m away, B 10 m, C 6 m; isotropic, so sigma_n = std
    a, b, c = [4.0, 1.0], [12.0, 1.0], [8.0, 1.0]
    large = _mixture([0.6, 0.4], [a, b], [1.0, 2.0])
    small = _mixture([0.5, 0.4, 0.1], [a, b, c], [1.0, 2.0, 1.5])
    got = weight_shift(small, large, [SQUARE, FAR_SQUARE])
    assert got["piece"] == 0
    assert got["moved"] == pytest.approx(0.1)
    assert got["gain_d"] == pytest.approx(6.0)
    assert got["loss_d"] == pytest.approx(2.0)
    assert got["gain_sigma_n"] == pytest.approx(1.5)
    assert got["loss_sigma_n"] == pytest.approx(1.0)
    assert got["gain_own_cvar"] == pytest.approx(_cvar(-6.0, 1.5))
    assert got["loss_own_cvar"] == pytest.approx(_cvar(-2.0, 1.0))
    same = weight_shift(large, large, [SQUARE, FAR_SQUARE])
    assert same["moved"] == 0.0 and np.isnan(same["gain_d"])


def test_weight_shift_measures_against_the_large_plans_riskiest_piece():
    # the large plan's mass sits 1 m from FAR_SQUARE (x = 30): that row is the riskiest
    near_far, open_ = [29.0, 1.0], [16.0, 1.0]
    large = _mixture([0.7, 0.3], [near_far, open_], [1.0, 1.0])
    small = _mixture([0.5, 0.5], [near_far, open_], [1.0, 1.0])
    got = weight_shift(small, large, [SQUARE, FAR_SQUARE])
    assert got["piece"] == 1
    assert got["gain_d"] == pytest.approx(14.0) and got["loss_d"] == pytest.approx(1.0)


def test_plan_terms_and_component_split():
    a, b, c = [4.0, 1.0], [12.0, 1.0], [8.0, 1.0]
    small = plan_terms(_mixture([0.5, 0.4, 0.0999, 1e-4], [a, b, c, [40.0, 40.0]],
                                [1.0, 2.0, 1.5, 1.0]), [SQUARE, FAR_SQUARE], 5.0, 1e-3)
    large = plan_terms(_mixture([0.6, 0.4], [a, b], [1.0, 2.0]), [SQUARE, FAR_SQUARE], 5.0,
                       1e-3)
    assert len(small["components"]) == 3              # the 1e-4 weight does not count
    share = np.array([0.5, 0.4, 0.0999]) / 0.9999
    assert small["d"] == pytest.approx(share @ [2.0, 10.0, 6.0])
    assert small["near_mass"] == pytest.approx(share[0])      # only A within 5 m
    assert small["riskiest_piece"] == 0
    extra, shared = component_split(small, large)
    assert [e[:3] for e in extra] == [pytest.approx((6.0, 1.5, 6.0))]
    assert sorted(s[0] for s in shared) == pytest.approx([2.0, 10.0])
    assert all(e[3] == 0.0 for e in extra + shared)   # SQUARE is every one's nearest


def test_compare_seed_uses_only_binding_steps_both_runs_planned():
    a, b = [4.0, 1.0], [12.0, 1.0]
    step = lambda k, w, binding=0: {"macro_step": k, "binding_cvar_rows": binding,  # noqa: E731
                                    "planned": _plan(w, [a, b], [1.0, 1.0])}
    plans = {"0.05": [step(0, [0.5, 0.5]), step(1, [0.2, 0.8], 1), step(2, [0.4, 0.6], 2)],
             "0.3": [step(0, [0.5, 0.5]), step(1, [0.6, 0.4])]}
    row = compare_seed(plans, [SQUARE, FAR_SQUARE], 5.0, 1e-3)
    assert row["steps"] == 1                           # step 2 has no alpha-0.3 plan
    assert row["d_0.05"] == pytest.approx(0.2 * 2 + 0.8 * 10)
    assert row["d_0.3"] == pytest.approx(0.6 * 2 + 0.4 * 10)
    assert row["extra_per_step"] == 0
    plans["0.05"][1]["binding_cvar_rows"] = 0
    plans["0.05"][2]["binding_cvar_rows"] = 0
    assert compare_seed(plans, [SQUARE, FAR_SQUARE], 5.0, 1e-3) is None


def test_counterfactual_summary_reports_the_rows_means():
    from scripts.alpha_counterfactual import summary
    shift = {"moved": 0.1, "piece": 0, "gain_d": 6.0, "loss_d": 2.0, "gain_sigma_n": 1.5,
             "loss_sigma_n": 1.0, "gain_own_cvar": -3.0, "loss_own_cvar": 0.5}
    rows = [{"near_005": 0.04, "near_03": 0.05, "binding_005": 1, "binding_03": 0,
             "components_005": 3, "components_03": 2, "d_005": 5.0, "d_03": 4.0,
             "extra": [[6.0, 1.5, 6.0, 0.0]], "shared": [[2.0, 1.0, 2.0, 0.0]], "shift": shift},
            {"near_005": 0.02, "near_03": 0.02, "binding_005": 2, "binding_03": 1,
             "components_005": 2, "components_03": 2, "d_005": 4.0, "d_03": 4.0,
             "extra": [], "shared": [[4.0, 2.0, 4.0, 1.0]], "shift": {**shift, "moved": 0.3}}]
    text = "\n".join(summary(250, rows, 2))
    assert "2 binding states from 2 runs" in text
    assert "alpha 0.05 in 2 and at alpha 0.3 in 1 of 2" in text
    assert "mean -0.500 %" in text                        # (-1 % + 0 %) / 2
    assert "2.50 against 2.00" in text and "4.500 against 4.000" in text
    assert "the 1 components" in text and "6.00 m from the nearest obstacle" in text
    assert "mean 20.00 % of the swarm" in text and "distance +4.00 m" in text

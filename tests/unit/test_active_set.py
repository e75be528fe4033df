"""The batched dual active-set QP solver against its optimality conditions and Clarabel."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from pydrake.solvers import ClarabelSolver, MathematicalProgram

from crover_opt.micro.active_set import INFEASIBLE, OPTIMAL, admm_qps, solve_qps


def random_qps(seed: int, r: int = 60, n: int = 14, m: int = 30, one_sided: float = 0.5):
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((r, n, n))
    h = a @ a.transpose(0, 2, 1) + 0.1 * np.eye(n)
    g = 5 * rng.standard_normal((r, n))
    gmat = rng.standard_normal((r, m, n))
    lo_g = np.where(rng.random((r, m)) < one_sided, -np.inf, -rng.random((r, m)))
    lo = np.concatenate([np.full((r, n), -1.0), lo_g], axis=1)
    hi = np.concatenate([np.full((r, n), 1.0), rng.random((r, m))], axis=1)
    return h, g, gmat, lo, hi


def clarabel(h, g, c, lo, hi):
    prog = MathematicalProgram()
    v = prog.NewContinuousVariables(len(g))
    prog.AddQuadraticCost(h, g, v, is_convex=True)
    prog.AddLinearConstraint(c, lo, hi, v)
    result = ClarabelSolver().Solve(prog)
    assert result.is_success()
    return result.GetSolution(v)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_answers_satisfy_kkt_and_match_clarabel(seed):
    h, g, gmat, lo, hi = random_qps(seed)
    x, y, status, iterations = solve_qps(h, g, gmat, lo, hi)
    assert np.all(status == OPTIMAL)   # x = 0 is feasible for every instance
    assert iterations.max() > 3        # the instances do have active rows
    for k in range(len(g)):
        c = np.vstack([np.eye(len(g[k])), gmat[k]])
        cx = c @ x[k]
        # Primal feasibility, stationarity, dual signs and complementary slackness:
        # together they certify the optimum of a strictly convex QP.
        assert np.all(cx >= lo[k] - 1e-9) and np.all(cx <= hi[k] + 1e-9)
        np.testing.assert_allclose(h[k] @ x[k] + g[k] + c.T @ y[k], 0.0, atol=1e-8)
        assert np.all(y[k][cx > lo[k] + 1e-7] >= -1e-9)
        assert np.all(y[k][cx < hi[k] - 1e-7] <= 1e-9)
        # An independent interior-point solver reaches the same point (its own tolerance).
        ref = clarabel(h[k], g[k], c, lo[k], hi[k])
        obj = 0.5 * x[k] @ h[k] @ x[k] + g[k] @ x[k]
        obj_ref = 0.5 * ref @ h[k] @ ref + g[k] @ ref
        assert obj <= obj_ref + 1e-7 * (1 + abs(obj_ref))
        np.testing.assert_allclose(x[k], ref, atol=1e-4)


def test_brute_force_over_active_sets_on_tiny_qps():
    """n = 2 with three rows: the optimum is the best KKT point over every active set."""
    rng = np.random.default_rng(5)
    for _ in range(40):
        a = rng.standard_normal((2, 2))
        h = a @ a.T + 0.2 * np.eye(2)
        g = 3 * rng.standard_normal(2)
        gmat = rng.standard_normal((3, 2))
        lo = np.r_[-1.0, -1.0, -np.inf, -0.5, -np.inf]
        hi = np.r_[1.0, 1.0, 0.3, np.inf, 0.4]
        x, _, status, _ = solve_qps(h[None], g[None], gmat[None], lo[None], hi[None])
        assert status[0] == OPTIMAL
        c = np.vstack([np.eye(2), gmat])
        best, best_x = np.inf, None
        bounds = [(i, side) for i in range(5) for side, b in ((0, lo[i]), (1, hi[i]))
                  if np.isfinite(b)]
        for size in range(3):
            for subset in itertools.combinations(bounds, size):
                rows = [i for i, _ in subset]
                if len(set(rows)) < len(rows):
                    continue
                target = np.array([lo[i] if s == 0 else hi[i] for i, s in subset])
                cs = c[rows]
                kkt = np.block([[h, cs.T], [cs, np.zeros((size, size))]])
                if abs(np.linalg.det(kkt)) < 1e-12:
                    continue
                xs = np.linalg.solve(kkt, np.r_[-g, target])[:2]
                cx = c @ xs
                if np.all(cx >= lo - 1e-9) and np.all(cx <= hi + 1e-9):
                    value = 0.5 * xs @ h @ xs + g @ xs
                    if value < best:
                        best, best_x = value, xs
        np.testing.assert_allclose(x[0], best_x, atol=1e-9)


def test_infeasible_rows_are_reported_not_hidden():
    h = np.eye(3)[None]
    g = np.zeros((1, 3))
    gmat = np.array([[[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]]])    # x0 >= 0.5 and -x0 >= 0.2
    lo = np.array([[-1, -1, -1, 0.5, 0.2]], dtype=float)
    hi = np.array([[1, 1, 1, np.inf, np.inf]], dtype=float)
    _, _, status, _ = solve_qps(h, g, gmat, lo, hi)
    assert status[0] == INFEASIBLE


def test_unconstrained_optimum_is_kept_when_feasible():
    h, g, gmat, lo, hi = random_qps(3, r=10)
    lo[:] = -1e6
    hi[:] = 1e6
    x, y, status, iterations = solve_qps(h, g, gmat, lo, hi)
    np.testing.assert_allclose(x, -np.linalg.solve(h, g[..., None])[..., 0], atol=1e-10)
    assert np.all(status == OPTIMAL) and np.all(iterations == 0) and np.all(y == 0)


def test_bad_input_is_refused():
    h, g, gmat, lo, hi = random_qps(0, r=2)
    with pytest.raises(ValueError, match="lower bound exceeds"):
        solve_qps(h, g, gmat, hi, lo - 2)
    with pytest.raises(ValueError, match="shapes"):
        solve_qps(h[:, :3, :3], g, gmat, lo, hi)


def test_admm_fall_back_converges_to_the_active_set_answer():
    """The two QP methods of the fast DMPC, independent algorithms, on the same QPs."""
    h, g, gmat, lo, hi = random_qps(7, r=40)
    x_as, _, status, _ = solve_qps(h, g, gmat, lo, hi)
    assert np.all(status == OPTIMAL)
    x, z, y, its = admm_qps(h, g, gmat, lo, hi, 0.0, rho=1.0, iterations=20000,
                            eps_abs=1e-9, eps_rel=1e-9)
    assert its.max() < 20000
    np.testing.assert_allclose(x, x_as, atol=1e-5)


def test_admm_on_infeasible_rows_returns_a_violating_compromise():
    h = np.eye(3)[None]
    gmat = np.array([[[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]]])    # x0 >= 0.5 and x0 <= -0.2
    lo = np.array([[-1, -1, -1, 0.5, -np.inf]], dtype=float)
    hi = np.array([[1, 1, 1, np.inf, -0.2]], dtype=float)
    x, _, _, its = admm_qps(h, np.zeros((1, 3)), gmat, lo, hi, 0.0)
    assert its[0] == 30 and np.all(np.isfinite(x))
    assert -0.2 < x[0, 0] < 0.5            # between the two rows it cannot keep


@pytest.mark.parametrize("n", [1, 5, 10, 15, 16, 20])
def test_short_dots_within_the_rounding_bound_of_blas(n):
    """``_dot`` (a loop below SEQUENTIAL_DOT terms) against ``a @ b`` (BLAS ddot): within
    the summation error bound ``n eps sum |a_i b_i|`` of either.  On this project's
    machine (OpenBLAS, docs/perf_control_step.md) the two agree bit for bit; the order in
    which a BLAS kernel sums is the CPU's and library's, so the test asks for the bound."""
    from fractions import Fraction

    import numba

    from crover_opt.micro.active_set import _dot

    @numba.njit
    def both(a, b, out):
        for k in range(a.shape[0]):
            out[k, 0] = a[k] @ b[k]
            out[k, 1] = _dot(a[k], b[k])

    rng = np.random.default_rng(n)
    a = rng.standard_normal((20000, n))
    b = rng.standard_normal((20000, n)) * 10.0 ** rng.uniform(-3, 3, (20000, n))
    out = np.empty((len(a), 2))
    both(a, b, out)
    bound = 2 * n * np.finfo(float).eps * np.abs(a * b).sum(axis=1)
    assert np.all(np.abs(out[:, 0] - out[:, 1]) <= bound)
    # The loop against the exact sum of the (rounded) products, in rational arithmetic.
    exact = np.array([float(sum(map(Fraction, row))) for row in (a * b)[:200]])
    assert np.all(np.abs(out[:200, 1] - exact) <= bound[:200])

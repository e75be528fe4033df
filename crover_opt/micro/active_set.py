"""A batched dual active-set QP solver (Goldfarb and Idnani, 1983) for the fast DMPC.

Every robot's linearised DMPC (eq. 12, ``micro/fast_dmpc.py``) is a small strictly convex QP

    min 1/2 x^T H x + g^T x    s.t.   lo <= C x <= hi,     C = [I; G],

with about 14 variables and a few dozen rows of which a handful are active at the answer.
The dual method of Goldfarb and Idnani starts from the unconstrained optimum ``-H^-1 g`` and
adds the most violated row at a time, dropping rows whose multiplier would turn negative,
so that it needs about as many iterations as there are active rows, each O(n^2 + m n).
It returns the exact answer (to rounding) or reports the rows infeasible; the ADMM of
``fast_dmpc`` remains the fall-back for those robots.

The factorisation follows the paper: ``H = L L^T``, ``J = L^-T Q`` with ``L^-1 N = Q [R; 0]``
for the active normals ``N``; rows are added and dropped with Givens rotations.  The primal
step is ``z = J_2 J_2^T n`` and the dual step ``r = R^-1 J_1^T n``.

The robots' QPs are independent: numba's ``prange`` spreads them over the cores.  The
kernels are compiled on first use and cached on disk (``cache=True``).

The batched numpy work around the kernels (the rows, the Hessians) multiplies small
matrices, which BLAS threads cannot speed up; on a machine whose cores numba's threads
have just held they instead wait for one another.  :func:`serial_blas` runs a control step
with one BLAS thread: the same answers to the bit (the closed-loop trajectories were
compared, docs/perf_control_step.md), in a fraction of the time.
"""

from __future__ import annotations

import math
from contextlib import contextmanager

import numba
import numpy as np

from ..threads import one_thread

__all__ = ["OPTIMAL", "INFEASIBLE", "ITERATION_LIMIT", "solve_qps", "admm_qps",
           "serial_blas"]

OPTIMAL, INFEASIBLE, ITERATION_LIMIT = 0, 1, 2


@contextmanager
def serial_blas():
    """One BLAS thread inside the block (see the module's docstring), restored after it.

    Measured on the 2-core machine: a ``(1000, 32) @ (32, 32)`` product right after a
    compiled parallel loop takes 24 ms with OpenBLAS's two threads and 0.3 ms with one.
    """
    with one_thread("blas"):
        yield


# Below this length a dot product is summed term by term, in order: what OpenBLAS's ddot
# (numba's ``@`` on vectors) does for fewer than 16 terms (its vector kernel takes blocks
# of 16), so the answers are the same to the bit without a BLAS call per row and
# iteration (docs/perf_control_step.md, "The crowd"; tests/unit/test_active_set.py).
SEQUENTIAL_DOT = 16


# Relative margin of the bound that lets the active set skip a row that certainly holds:
# far above the rounding of a dot product of a few dozen terms (n u |g| |x|, u = 1.1e-16)
# and of the path length accumulated over the iterations (max_iter u |x|), so that a row
# skipped would have been found within its bounds had it been evaluated: the same rows
# are candidates, the same row is chosen, the same answers.
_SKIP_MARGIN = 1e-9


@numba.njit(cache=True, inline="always")
def _dot(a, b):
    """``a @ b`` of two vectors: by a plain loop for short ones (see SEQUENTIAL_DOT)."""
    if a.shape[0] >= SEQUENTIAL_DOT:
        return a @ b
    s = 0.0
    for i in range(a.shape[0]):
        s += a[i] * b[i]
    return s


@numba.njit(cache=True)
def _row_normal(gmat, j, side, out):
    """The normal ``a`` of one-sided row ``a x >= b``: row ``j`` of ``C`` (box rows first),
    with its sign flipped for the upper side (``-c x >= -hi``)."""
    n = out.shape[0]
    sign = 1.0 if side == 0 else -1.0
    if j < n:
        for i in range(n):
            out[i] = 0.0
        out[j] = sign
    else:
        row = gmat[j - n]
        for i in range(n):
            out[i] = sign * row[i]


@numba.njit(cache=True)
def _drop(l, q, R, J, u, active):
    """Remove the active row at position ``l`` of ``q``; restore ``R`` upper triangular with
    Givens rotations on its rows (and the same rotations on ``J``'s columns).  ``u`` holds
    ``q + 1`` multipliers (the last one the row being added) and shifts with the set."""
    n = J.shape[0]
    for j in range(l, q - 1):
        for i in range(q):
            R[i, j] = R[i, j + 1]
        active[j] = active[j + 1]
    for j in range(l, q):
        u[j] = u[j + 1]
    for i in range(q):
        R[i, q - 1] = 0.0
    for j in range(l, q - 1):
        a, b = R[j, j], R[j + 1, j]
        if b == 0.0:
            continue
        h = math.hypot(a, b)
        c, s = a / h, b / h
        for k in range(j, q - 1):
            r1, r2 = R[j, k], R[j + 1, k]
            R[j, k] = c * r1 + s * r2
            R[j + 1, k] = -s * r1 + c * r2
        for i in range(n):
            j1, j2 = J[i, j], J[i, j + 1]
            J[i, j] = c * j1 + s * j2
            J[i, j + 1] = -s * j1 + c * j2
    return q - 1


@numba.njit(cache=True)
def _solve_one(H, g, gmat, lo, hi, x, y, tol, max_iter):
    """One QP; writes the answer to ``x`` and OSQP-signed multipliers to ``y`` (``H x + g +
    C^T y = 0``, ``y < 0`` on active lower bounds, ``> 0`` on upper).  Returns
    (status, iterations)."""
    n = H.shape[0]
    m = n + gmat.shape[0]
    # H = L L^T, J = L^-T.
    L = np.zeros((n, n))
    for j in range(n):
        s = H[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if s <= 0.0:
            return INFEASIBLE, 0          # not positive definite: let the fall-back decide
        L[j, j] = math.sqrt(s)
        for i in range(j + 1, n):
            s = H[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    J = np.zeros((n, n))                  # J = inv(L)^T, upper triangular
    for c in range(n):                    # column c of inv(L) by forward substitution
        for i in range(c, n):
            s = 1.0 if i == c else 0.0
            for k in range(c, i):
                s -= L[i, k] * J[c, k]
            J[c, i] = s / L[i, i]
    # x = -H^-1 g = -J J^T g
    w = J.T @ g
    for i in range(n):
        x[i] = -_dot(J[i], w)
    norms = np.ones(m)
    for j in range(gmat.shape[0]):
        norms[n + j] = math.sqrt(_dot(gmat[j], gmat[j]))   # 0: a padding row (0 x <= b)

    R = np.zeros((n, n))
    u = np.zeros(n + 1)
    active = np.zeros(n, dtype=np.int64)     # 2 * row + side
    is_active = np.zeros(2 * m, dtype=np.bool_)
    a_p = np.zeros(n)
    d = np.zeros(n)
    z = np.zeros(n)
    r = np.zeros(n)
    q = 0
    iterations = 0
    # Rows that certainly hold are not evaluated again (see _SKIP_MARGIN): row j's last
    # value v_ref[j] was taken after path length path_ref[j] of x; since then x moved at
    # most path - path_ref[j], so g_j x moved at most |g_j| (path - path_ref[j]).
    v_ref = np.zeros(gmat.shape[0])
    path_ref = np.full(gmat.shape[0], -np.inf)
    path = 0.0
    x_start = math.sqrt(_dot(x, x))
    while True:
        # Step 1: the most violated row (relative to its normal's length).
        worst, p = -tol, -1
        x_bound = x_start + path          # |x| <= |x_start| + path
        for j in range(m):
            if norms[j] == 0.0:
                continue
            if j < n:
                v = x[j]
            else:
                k = j - n
                gap = norms[j] * (path - path_ref[k]) * (1.0 + _SKIP_MARGIN) \
                    + _SKIP_MARGIN * (abs(v_ref[k]) + norms[j] * (x_bound + 1.0))
                if v_ref[k] - gap >= lo[j] and v_ref[k] + gap <= hi[j]:
                    continue                  # lo <= g_j x <= hi as computed: not a candidate
                v = _dot(gmat[k], x)
                v_ref[k] = v
                path_ref[k] = path
            if v < lo[j] and not is_active[2 * j]:
                s = (v - lo[j]) / norms[j]
                if s < worst:
                    worst, p = s, 2 * j
            elif v > hi[j] and not is_active[2 * j + 1]:
                s = (hi[j] - v) / norms[j]
                if s < worst:
                    worst, p = s, 2 * j + 1
        if p < 0:
            break
        row, side = p // 2, p % 2
        b_p = lo[row] if side == 0 else -hi[row]
        _row_normal(gmat, row, side, a_p)
        u[q] = 0.0
        # Step 2: move until row p is satisfied (full step) or it proves infeasible.
        while True:
            iterations += 1
            if iterations > max_iter:
                return ITERATION_LIMIT, iterations
            if row < n:
                # a box row, a_p = +-e_row: the sum below has one nonzero term, so it is
                # that term exactly (an exact zero stays +0, as 0.0 + (-0.0) is)
                sign = 1.0 if side == 0 else -1.0
                for i in range(n):
                    s = sign * J[row, i]
                    d[i] = s if s != 0.0 else 0.0
            else:
                for i in range(n):
                    s = 0.0
                    for k in range(n):
                        s += J[k, i] * a_p[k]
                    d[i] = s
            d2 = 0.0
            dn = 0.0
            for i in range(n):
                dn += d[i] * d[i]
                if i >= q:
                    d2 += d[i] * d[i]
            for i in range(n):
                s = 0.0
                for k in range(q, n):
                    s += J[i, k] * d[k]
                z[i] = s
            for i in range(q - 1, -1, -1):       # R r = d_1
                s = d[i]
                for k in range(i + 1, q):
                    s -= R[i, k] * r[k]
                r[i] = s / R[i, i]
            t1, l = np.inf, -1
            for j in range(q):
                if r[j] > 1e-12 and u[j] / r[j] < t1:
                    t1, l = u[j] / r[j], j
            if d2 <= 1e-20 * dn:                 # n_p depends on the active normals
                t2 = np.inf
            else:
                t2 = -(_dot(a_p, x) - b_p) / _dot(z, a_p)
            t = min(t1, t2)
            if t == np.inf:
                return INFEASIBLE, iterations
            if t2 < np.inf:
                for i in range(n):
                    x[i] += t * z[i]
                path += abs(t) * math.sqrt(_dot(z, z))
            for j in range(q):
                u[j] -= t * r[j]
            u[q] += t
            if t2 <= t1:                         # full step: add row p
                for j in range(n - 1, q, -1):
                    a, b = d[j - 1], d[j]
                    if b == 0.0:
                        continue
                    h = math.hypot(a, b)
                    c, s = a / h, b / h
                    d[j - 1], d[j] = h, 0.0
                    for i in range(n):
                        j1, j2 = J[i, j - 1], J[i, j]
                        J[i, j - 1] = c * j1 + s * j2
                        J[i, j] = -s * j1 + c * j2
                for i in range(q + 1):
                    R[i, q] = d[i]
                active[q] = p
                is_active[p] = True
                q += 1
                break
            is_active[active[l]] = False         # partial step: drop row l, go on
            q = _drop(l, q, R, J, u, active)
    for j in range(m):
        y[j] = 0.0
    for k in range(q):
        row, side = active[k] // 2, active[k] % 2
        y[row] += -u[k] if side == 0 else u[k]
    return OPTIMAL, iterations


@numba.njit(cache=True, parallel=True)
def _solve_batch(h, g, gmat, lo, hi, x, y, status, iterations, tol, max_iter):
    for k in numba.prange(h.shape[0]):
        status[k], iterations[k] = _solve_one(h[k], g[k], gmat[k], lo[k], hi[k], x[k], y[k],
                                              tol, max_iter)


def solve_qps(h, g, gmat, lo, hi, *, tol: float = 1e-9, max_iter: int | None = None):
    """Solve ``R`` independent QPs ``min 1/2 x^T H_k x + g_k^T x``, ``lo_k <= [I; G_k] x <= hi_k``.

    Parameters
    ----------
    h : (R, n, n) positive definite Hessians
    g : (R, n) linear terms
    gmat : (R, m, n) general rows ``G_k`` (the box rows ``I`` are implicit)
    lo, hi : (R, n + m) bounds of ``[I; G_k] x`` (``-inf`` / ``inf`` where absent)
    tol : a row counts as violated beyond ``tol`` times its normal's length
    max_iter : active-set changes per QP (default ``3 (n + m)``)

    Returns
    -------
    x : (R, n) answers; y : (R, n + m) multipliers (``H x + g + C^T y = 0``, negative on
    active lower bounds, positive on active upper ones); status : (R,) ``OPTIMAL``,
    ``INFEASIBLE`` or ``ITERATION_LIMIT`` (``x`` then holds the last iterate);
    iterations : (R,) active-set changes.
    """
    h, g, gmat, lo, hi = _checked(h, g, gmat, lo, hi)
    r, n = g.shape
    x = np.empty((r, n))
    y = np.zeros((r, n + gmat.shape[1]))
    status = np.empty(r, dtype=np.int64)
    iterations = np.empty(r, dtype=np.int64)
    limit = 3 * (n + gmat.shape[1]) if max_iter is None else int(max_iter)
    _solve_batch(h, g, gmat, lo, hi, x, y, status, iterations, float(tol), limit)
    return x, y, status, iterations


@numba.njit(cache=True)
def _admm_one(h, kinv, g, gmat, lo, hi, x, z, y, rho, sigma, alpha, max_iter, check_every,
              eps_abs, eps_rel):
    """OSQP's iteration (fixed rho, relaxation alpha) on one QP, from ``x, z, y`` in place;
    stops at the first check (every ``check_every`` iterations) that meets OSQP's
    tolerances.  Returns the iterations done."""
    n = x.shape[0]
    m = gmat.shape[0]
    rhs = np.empty(n)
    x_t = np.empty(n)
    done = 0
    while done < max_iter:
        for _ in range(min(check_every, max_iter - done)):
            for i in range(n):
                rhs[i] = sigma * x[i] - g[i] + rho * z[i] - y[i]
            for j in range(m):
                w = rho * z[n + j] - y[n + j]
                for i in range(n):
                    rhs[i] += gmat[j, i] * w
            for i in range(n):
                x_t[i] = _dot(kinv[i], rhs)
            for j in range(n + m):
                cx = x_t[j] if j < n else _dot(gmat[j - n], x_t)
                relaxed = alpha * cx + (1 - alpha) * z[j]
                z_new = min(max(relaxed + y[j] / rho, lo[j]), hi[j])
                y[j] += rho * (relaxed - z_new)
                z[j] = z_new
            for i in range(n):
                x[i] = alpha * x_t[i] + (1 - alpha) * x[i]
        done += check_every
        # OSQP's residuals: primal |C x - z|, dual |H x + g + C^T y|.
        primal = scale_p = 0.0
        for j in range(n + m):
            cx = x[j] if j < n else _dot(gmat[j - n], x)
            primal = max(primal, abs(cx - z[j]))
            scale_p = max(scale_p, abs(cx), abs(z[j]))
        dual = scale_d = 0.0
        g_max = 0.0
        for i in range(n):
            hx = _dot(h[i], x)
            cty = y[i]
            for j in range(m):
                cty += gmat[j, i] * y[n + j]
            dual = max(dual, abs(hx + g[i] + cty))
            scale_d = max(scale_d, abs(hx), abs(cty))
            g_max = max(g_max, abs(g[i]))
        scale_d = max(scale_d, g_max)
        if primal <= eps_abs + eps_rel * scale_p and dual <= eps_abs + eps_rel * scale_d:
            break
    return min(done, max_iter)


@numba.njit(cache=True, parallel=True)
def _admm_batch(h, kinv, g, gmat, lo, hi, x, z, y, iterations, rho, sigma, alpha, max_iter,
                check_every, eps_abs, eps_rel):
    for k in numba.prange(h.shape[0]):
        iterations[k] = _admm_one(h[k], kinv[k], g[k], gmat[k], lo[k], hi[k], x[k], z[k],
                                  y[k], rho, sigma, alpha, max_iter, check_every, eps_abs,
                                  eps_rel)


def admm_qps(h, g, gmat, lo, hi, y, *, rho: float = 10.0, sigma: float = 1e-6,
             alpha: float = 1.6, iterations: int = 30, check_every: int = 5,
             eps_abs: float = 1e-4, eps_rel: float = 1e-3):
    """The same QPs as :func:`solve_qps` by ADMM (OSQP's iteration with a fixed ``rho``),
    from ``x = 0`` and the multipliers ``y`` (a warm start), each QP stopping when it meets
    OSQP's tolerances or after ``iterations``.  On infeasible rows it returns the iterate
    it reached: a compromise that violates rows, which the caller must treat as such.

    Returns ``x (R, n)``, ``z (R, n + m)`` (the clipped row values), ``y`` and the
    iterations of each QP.
    """
    h, g, gmat, lo, hi = _checked(h, g, gmat, lo, hi)
    r, n = g.shape
    shape = lo.shape
    y = np.array(np.broadcast_to(y, shape), dtype=float)
    kinv = np.linalg.inv(h + (sigma + rho) * np.eye(n) + rho * (gmat.transpose(0, 2, 1) @ gmat))
    x = np.zeros((r, n))
    z = np.clip(np.zeros(shape), lo, hi)
    its = np.zeros(r, dtype=np.int64)
    _admm_batch(h, np.ascontiguousarray(kinv), g, gmat, lo, hi, x, z, y, its, float(rho),
                float(sigma), float(alpha), int(iterations), int(check_every), float(eps_abs),
                float(eps_rel))
    return x, z, y, its


def _checked(h, g, gmat, lo, hi):
    """The QP data of :func:`solve_qps` and :func:`admm_qps` as contiguous float arrays,
    the bounds broadcast to ``(R, n + m)``; inconsistent shapes or crossed bounds refused."""
    h = np.ascontiguousarray(h, dtype=float)
    g = np.ascontiguousarray(g, dtype=float)
    gmat = np.ascontiguousarray(gmat, dtype=float)
    r, n = g.shape
    if h.shape != (r, n, n) or gmat.ndim != 3 or gmat.shape[0] != r or gmat.shape[2] != n:
        raise ValueError(f"inconsistent QP shapes: h {h.shape}, g {g.shape}, G {gmat.shape}")
    shape = (r, n + gmat.shape[1])
    lo = np.ascontiguousarray(np.broadcast_to(lo, shape), dtype=float)
    hi = np.ascontiguousarray(np.broadcast_to(hi, shape), dtype=float)
    if np.any(lo > hi):
        raise ValueError("a row's lower bound exceeds its upper bound")
    return h, g, gmat, lo, hi

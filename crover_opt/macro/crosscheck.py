"""A second door into problem (P): the exact nonlinear program solved by Ipopt (CasADi).

The CVaR constraints (9i) are written in Rockafellar-Uryasev form, smooth in the weights
and one extra variable ``z`` per (obstacle, step):

    z + (1/alpha) sum_j omega_j E[(Y_j - z)^+] <= epsilon,
    E[(Y - z)^+] = s phi((mu - z)/s) + (mu - z) Phi((mu - z)/s)     for Y ~ N(mu, s^2),

which is equivalent to ``CVaR_alpha <= epsilon`` because CVaR is the minimum over ``z`` of
the left-hand side (eq. 6).  Ipopt is local, so it runs from several starts (OptiGMM's
answer, the stay flows, uniform and random flows) and the best feasible answer is kept.
Feasibility of every answer is judged with the exact Theorem-1 CVaR, not the R-U form.

On tiny instances (one source and one target component, h = 1) the flows live on a
simplex and :func:`brute_force_edges` is a third, solver-free reference: a linear
objective over a polytope minus convex sets ({CVaR > eps} is convex since CVaR is concave)
attains its minimum on an edge of the polytope (reverse convex programming, Hillestad and
Jacobsen 1980), so scanning every edge finds the global optimum.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .optigmm import MacroProblem, stay_flows

__all__ = ["IpoptResult", "solve_ipopt", "brute_force_edges", "FEASIBLE_TOL"]

# An Ipopt answer counts as feasible when its exact CVaR excess (metres) and marginal error
# are below this.  Its answer is clipped to F >= 0 first; Ipopt's bound relaxation is set to
# 1e-12 (default 1e-8: clipping flows of -1e-8 moved CVaR by up to 7e-5 m through gradients
# of 1e3; turning relaxation off entirely made Ipopt 40x slower here).
FEASIBLE_TOL = 1e-7


@dataclass(frozen=True, eq=False)
class IpoptResult:
    """Best feasible Ipopt answer over the starts (``flows`` is None when none was)."""

    objective: float
    flows: np.ndarray | None
    max_cvar_violation: float
    starts: int
    feasible_starts: int
    time_s: float
    objectives: tuple
    statuses: tuple


def _casadi_sparse(matrix: sp.spmatrix):
    import casadi as ca

    m = sp.csc_matrix(matrix)
    return ca.DM(ca.Sparsity(m.shape[0], m.shape[1], m.indptr.tolist(), m.indices.tolist()),
                 m.data.tolist())


def _build_nlp(problem: MacroProblem):
    import casadi as ca

    flows = problem.flows
    n_f = flows.n_flows
    n_o = problem.n_obstacles
    n_r = problem.n_rows
    offset = float(np.min(flows.cost))
    scale = float(max(np.max(flows.cost) - offset, 1e-12))
    f = ca.SX.sym("F", n_f)
    z = ca.SX.sym("z", n_r)
    cost = ca.DM((flows.cost - offset) / scale)
    objective = ca.dot(cost, f)
    a_marg, b_marg = flows.marginal_constraints()
    g = [ca.mtimes(_casadi_sparse(a_marg), f) - ca.DM(b_marg)]
    lbg = [np.zeros(a_marg.shape[0])]
    ubg = [np.zeros(a_marg.shape[0])]
    inv_sqrt2 = 1.0 / np.sqrt(2.0)
    inv_sqrt2pi = 1.0 / np.sqrt(2.0 * np.pi)
    for p, m in enumerate(flows.weight_maps):
        omega = ca.mtimes(_casadi_sparse(m), f)
        k = m.shape[0]
        if problem.density_bound < 1.0:
            g.append(omega)
            lbg.append(np.full(k, -np.inf))
            ubg.append(np.full(k, problem.density_bound))
        for l in range(n_o):
            r = p * n_o + l
            mu = ca.DM(problem.risk_means[r, :k])
            s = ca.DM(problem.risk_stds[r, :k])
            t = (mu - z[r]) / s
            excess = s * inv_sqrt2pi * ca.exp(-0.5 * t * t) + (mu - z[r]) * 0.5 * (1.0 + ca.erf(
                t * inv_sqrt2))
            g.append(z[r] + ca.dot(omega, excess) / problem.alpha)
            lbg.append([-np.inf])
            ubg.append([problem.epsilon])
    x = ca.vertcat(f, z)
    nlp = {"x": x, "f": objective, "g": ca.vertcat(*g)}
    bounds = {
        "lbx": np.concatenate([np.zeros(n_f), np.full(n_r, -np.inf)]),
        "ubx": np.full(n_f + n_r, np.inf),
        "lbg": np.concatenate([np.atleast_1d(v) for v in lbg]),
        "ubg": np.concatenate([np.atleast_1d(v) for v in ubg]),
    }
    return nlp, bounds, (offset, scale)


def default_starts(problem: MacroProblem, n_starts: int, *, seed: int = 0,
                   optigmm_flows: np.ndarray | None = None) -> list[np.ndarray]:
    """OptiGMM's answer (if given), the stay flows, uniform flows, then random flows."""
    rng = np.random.default_rng(seed)
    n_f = problem.flows.n_flows
    starts = []
    if optigmm_flows is not None:
        starts.append(np.asarray(optigmm_flows, dtype=float))
    starts.append(stay_flows(problem.flows, problem.gcs))
    starts.append(np.full(n_f, 1.0 / n_f))
    while len(starts) < n_starts:
        starts.append(rng.dirichlet(np.full(n_f, 0.5)))
    return starts[:n_starts]


def solve_ipopt(problem: MacroProblem, *, starts: int | list = 8, seed: int = 0,
                optigmm_flows: np.ndarray | None = None, tol: float = 1e-10,
                max_iter: int = 3000) -> IpoptResult:
    """The exact (P) by Ipopt from several starts; the best feasible answer is kept."""
    import casadi as ca

    t0 = time.perf_counter()
    nlp, bounds, _ = _build_nlp(problem)
    solver = ca.nlpsol("exact_P", "ipopt", nlp, {
        "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
        "ipopt.tol": tol, "ipopt.constr_viol_tol": 1e-10, "ipopt.max_iter": max_iter,
        "ipopt.acceptable_tol": 1e-8, "ipopt.bound_relax_factor": 1e-12,
    })
    start_list = starts if isinstance(starts, list) else default_starts(
        problem, int(starts), seed=seed, optigmm_flows=optigmm_flows)
    a_marg, b_marg = problem.flows.marginal_constraints()
    best_obj, best_flows, best_violation = np.inf, None, np.inf
    objectives, statuses = [], []
    feasible = 0
    n_f = problem.flows.n_flows
    for f0 in start_list:
        z0 = problem.risk(f0).var if problem.n_rows else np.zeros(0)
        z0 = np.where(np.isfinite(z0), z0, 0.0)
        try:
            sol = solver(x0=np.concatenate([f0, z0]), **bounds)
            status = solver.stats()["return_status"]
        except RuntimeError as exc:  # a failed start is recorded, the others go on
            statuses.append(f"error: {exc}")
            objectives.append(np.inf)
            continue
        statuses.append(status)
        f = np.clip(np.asarray(sol["x"]).ravel()[:n_f], 0.0, None)
        violation = problem.max_cvar_violation(f)
        marginal = float(np.max(np.abs(a_marg @ f - b_marg)))
        obj = problem.objective(f)
        objectives.append(obj)
        if violation <= FEASIBLE_TOL and marginal <= FEASIBLE_TOL:
            feasible += 1
            if obj < best_obj:
                best_obj, best_flows, best_violation = obj, f, violation
    return IpoptResult(objective=float(best_obj), flows=best_flows,
                       max_cvar_violation=float(best_violation if best_flows is not None
                                                else np.nan),
                       starts=len(start_list), feasible_starts=feasible,
                       time_s=time.perf_counter() - t0, objectives=tuple(objectives),
                       statuses=tuple(statuses))


def brute_force_edges(problem: MacroProblem, *, samples: int = 4001) -> tuple[float, np.ndarray]:
    """Global optimum of a tiny (P) whose flows form a simplex, by scanning its edges.

    Requires one source and one target component (then the marginals say only
    ``sum F = 1``).  Every vertex and every edge of the simplex is sampled ``samples`` times;
    where feasibility changes along an edge the boundary is found by bisection.  Returns
    ``(objective, flows)``.
    """
    flows = problem.flows
    if flows.source.n_components != 1 or flows.target.n_components != 1:
        raise ValueError("brute force needs one source and one target component")
    n = flows.n_flows
    if n > 12:
        raise ValueError(f"brute force is for tiny instances, got {n} flows")
    eye = np.eye(n)

    def feasible(points: np.ndarray) -> np.ndarray:
        return np.all(problem.cvar_many(points) <= problem.epsilon, axis=1)

    best_obj, best = np.inf, None
    t = np.linspace(0.0, 1.0, samples)
    for i in range(n):
        for j in range(i + 1, n):
            pts = (1 - t)[:, None] * eye[i] + t[:, None] * eye[j]
            ok = feasible(pts)
            candidates = list(pts[ok])
            for idx in np.nonzero(ok[1:] != ok[:-1])[0]:
                lo, hi = t[idx], t[idx + 1]
                good_lo = ok[idx]
                for _ in range(60):  # bisection to machine precision on the edge
                    mid = 0.5 * (lo + hi)
                    pm = (1 - mid) * eye[i] + mid * eye[j]
                    if feasible(pm[None])[0] == good_lo:
                        lo = mid
                    else:
                        hi = mid
                edge_t = lo if good_lo else hi
                candidates.append((1 - edge_t) * eye[i] + edge_t * eye[j])
            for c in candidates:
                obj = problem.objective(c)
                if obj < best_obj:
                    best_obj, best = obj, c
    if best is None:
        raise ValueError("no feasible point on any edge: the instance is infeasible")
    return float(best_obj), best

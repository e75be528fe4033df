"""OptiGMM, the sequential convex programming of Alg. 2 (section VI), on problem (P)
(:mod:`crover_opt.macro.problem`).

OptiGMM linearises each CVaR at the current feasible iterate (27), with the gradient of
Prop. 1 and the chain rule (26), and solves the strongly convex QP (28):

    min  c^T F + tau/2 ||F - F_hat||^2   s.t. (9b)-(9h), CVaR_hat + g^T (omega - omega_hat) <= eps

then steps ``F_hat <- F_hat + gamma (F* - F_hat)`` until ``||F* - F_hat|| < eta``.  CVaR is
concave in the weights, so the linearisation over-estimates it: every iterate is feasible
for the exact constraint, and the objective never increases (section VI-C).

Implementation notes
--------------------
* The QP is one Drake MathematicalProgram per macro step, in the step ``d = F - F_hat``.
  In ``d`` the proximal Hessian, the marginal rows (``A d = 0``) and the links
  ``delta_omega_p = M_p d`` never change; between iterations only the bounds ``d >= -F_hat``
  and the linearised CVaR rows are updated (``UpdateCoefficients`` / ``set_bounds``).
  Each CVaR row touches only the ``delta_omega`` of its step, not every flow.
* The proximal term is added as diagonal blocks: Drake's quadratic costs take dense Hessians.
* The costs are divided by their largest value so that ``tau`` is scale free.
* A feasible start: by default every component stays at its nearest GC for the horizon
  ("stay" flows).  When that violates a CVaR constraint, a phase one minimises the sum of
  the linearised excesses (slacks ``s >= 0``) by the same SCP until the exact CVaR is
  feasible.  When phase one stalls above zero the problem is treated as infeasible: the
  slacks stay, penalised, the result says ``relaxed`` and the failure is counted.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..risk import RiskEvaluation
from .flow import FlowPaths
from .problem import MacroPlan, MacroProblem, shifted_flows, stay_flows

__all__ = ["OptiGMMResult", "solve_optigmm", "kkt_residual"]

# Keep this much (metres) of each CVaR margin unused by a QP step, absorbing QP solver error.
ROW_MARGIN = 1e-6
# Phase one aims this far (metres) inside the CVaR bound and stops once ROW_MARGIN inside.
PHASE_ONE_MARGIN = 2e-6
# Step halvings tried when QP error makes a step infeasible for the exact CVaR.
MAX_STEP_HALVINGS = 20
# Penalty of the slacks when the problem has no feasible point (normalised cost units).
ELASTIC_PENALTY = 1e3
# An optimality step that lowers the objective by less than this fraction of the flow-cost
# range ends the SCP (beside Alg. 2's ||F* - F_hat|| < eta).  Swept over 265 macro states of
# seven runs (scripts/optigmm_tolerance_sweep.py, docs/design-notes.md "OptiGMM"): 1e-9 gave
# 4.8 iterations per state on average and up to 50 (proximal crawls between tied paths),
# 1e-6 gives 3.1 and at most 22 with the objective at most 5.3e-5 (relative) above a
# 300-iteration reference; 1e-5 would cut the crawls to 6 iterations but costs up to 7.6e-4,
# too close to the 1 % of the Ipopt cross-check's claim.
OBJECTIVE_TOL = 1e-6
# Clarabel's gap and feasibility tolerances for the QP (28).
QP_TOLERANCE = 1e-11
# A start whose weights exceed their (9h) bound by more than this goes through phase one
# (whose QPs hold (9h) exactly, up to Clarabel's feasibility error of about 1e-11).
DENSITY_TOLERANCE = 1e-9
# OSQP (first order) for the same QP: tolerances as tight as it reaches in double precision
# on these problems, and iterations enough for them (the ``solver="osqp"`` option only).
OSQP_OPTIONS = {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 40000}
# Diagonal block size of the proximal term (see the module docstring).
PROX_BLOCK = 128


@dataclass(frozen=True, eq=False)
class OptiGMMResult(MacroPlan):
    """The outcome of :func:`solve_optigmm`: a :class:`MacroPlan` with the SCP's history.

    ``status`` ``converged`` means ``||F* - F_hat|| < eta``; ``qp_failed`` returns the last
    iterate.
    """

    phase_one_iterations: int = 0
    objective_history: tuple = ()
    max_cvar_history: tuple = ()
    step_history: tuple = ()


class _SubproblemQP:
    """The QP (28) of one macro step as a Drake program in ``d = F - F_hat``."""

    def __init__(self, problem: MacroProblem, tau: float, solver: str) -> None:
        from pydrake.solvers import (
            ClarabelSolver,
            MathematicalProgram,
            OsqpSolver,
            SolverOptions,
        )

        self.problem = problem
        flows = problem.flows
        n_f = flows.n_flows
        sizes = problem.layer_sizes
        n_w = int(sum(sizes))
        n_r = problem.n_rows
        self.n_f, self.n_w, self.n_r = n_f, n_w, n_r
        self.offsets = np.concatenate([[0], np.cumsum(sizes)])

        prog = MathematicalProgram()
        self.d = prog.NewContinuousVariables(n_f, "d")
        self.dw = prog.NewContinuousVariables(n_w, "dw")
        self.s = prog.NewContinuousVariables(n_r, "s") if n_r else np.zeros(0, dtype=object)

        link = sp.hstack([sp.vstack(flows.weight_maps), -sp.identity(n_w)]).tocsc()
        prog.AddLinearEqualityConstraint(link, np.zeros(n_w), np.concatenate([self.d, self.dw])
                                         ).evaluator().set_description("omega = M F (22)")
        a_marg, _ = flows.marginal_constraints()
        prog.AddLinearEqualityConstraint(a_marg.tocsc(), np.zeros(a_marg.shape[0]), self.d
                                         ).evaluator().set_description("marginals (9b)-(9g)")
        self.d_bounds = prog.AddBoundingBoxConstraint(np.zeros(n_f), np.full(n_f, np.inf),
                                                      self.d)
        self.w_bounds = prog.AddBoundingBoxConstraint(np.full(n_w, -np.inf),
                                                      np.full(n_w, np.inf), self.dw)
        if n_r:
            self.s_bounds = prog.AddBoundingBoxConstraint(np.zeros(n_r), np.zeros(n_r), self.s)
            self.rows = prog.AddLinearConstraint(np.zeros((n_r, n_w + n_r)),
                                                 np.full(n_r, -np.inf), np.zeros(n_r),
                                                 np.concatenate([self.dw, self.s]))
            self.rows.evaluator().set_description("linearised CVaR (27)")
            self.cost_s = prog.AddLinearCost(np.zeros(n_r), 0.0, self.s)
        self.cost_d = prog.AddLinearCost(self._normalised_cost(), 0.0, self.d)
        for start in range(0, n_f, PROX_BLOCK):
            block = self.d[start:start + PROX_BLOCK]
            prog.AddQuadraticCost(tau * np.eye(len(block)), np.zeros(len(block)), block,
                                  is_convex=True)
        self.prog = prog
        self.solver_name = solver
        self.solver = {"clarabel": ClarabelSolver, "osqp": OsqpSolver}[solver]()
        self.options = SolverOptions()
        if solver == "clarabel":
            # The stopping test ||F* - F_hat|| < eta needs QP solutions accurate to well
            # below eta: with proximal weight tau an objective error e moves the minimiser
            # by about sqrt(2 e / tau), so the default gaps of 1e-8 are not enough.
            sid = ClarabelSolver.id()
            for key in ("tol_gap_abs", "tol_gap_rel", "tol_feas"):
                self.options.SetOption(sid, key, QP_TOLERANCE)
        if solver == "osqp":
            sid = OsqpSolver.id()
            for key, value in OSQP_OPTIONS.items():
                self.options.SetOption(sid, key, value)

    def _normalised_cost(self) -> np.ndarray:
        return self.problem.normalised_cost()

    def solve(self, f_hat: np.ndarray, risk: RiskEvaluation, mode: str):
        """One QP (28) at ``f_hat``; mode ``phase_one``, ``optimality`` or ``elastic``.

        Returns ``(d, s)`` or ``None`` if the solver failed.
        """
        problem = self.problem
        n_r, n_w = self.n_r, self.n_w
        self.d_bounds.evaluator().set_bounds(-f_hat, np.full(self.n_f, np.inf))
        omega_hat = np.concatenate(problem.flows.weights(f_hat))
        self.w_bounds.evaluator().set_bounds(-omega_hat,
                                             problem.density_caps - omega_hat)
        if n_r:
            a = np.zeros((n_r, n_w + n_r))
            n_o = problem.n_obstacles
            for p in range(problem.horizon):
                lo, hi = self.offsets[p], self.offsets[p + 1]
                rows = slice(p * n_o, (p + 1) * n_o)
                a[rows, lo:hi] = risk.grad[rows, :hi - lo]
            a[:, n_w:] = -np.eye(n_r)
            margin = problem.epsilon - risk.cvar
            if mode == "phase_one":
                # Aim strictly inside: phase one hands over an iterate with CVaR at most
                # epsilon - PHASE_ONE_MARGIN, so the optimality QPs start feasible.
                ub = margin - PHASE_ONE_MARGIN
            else:
                # Leave ROW_MARGIN of every CVaR margin unused, which absorbs the QP's
                # feasibility error (about 1e-11 in omega times gradients of up to 1e3 m),
                # while d = 0 stays feasible for a feasible iterate.
                ub = np.where(margin >= 2 * ROW_MARGIN, margin - ROW_MARGIN,
                              np.where(margin > 0, 0.5 * margin, margin))
            self.rows.evaluator().UpdateCoefficients(a, np.full(n_r, -np.inf), ub)
            if mode == "optimality":
                self.s_bounds.evaluator().set_bounds(np.zeros(n_r), np.zeros(n_r))
                self.cost_s.evaluator().UpdateCoefficients(np.zeros(n_r), 0.0)
            else:
                self.s_bounds.evaluator().set_bounds(np.zeros(n_r), np.full(n_r, np.inf))
                weight = 1.0 if mode == "phase_one" else ELASTIC_PENALTY
                self.cost_s.evaluator().UpdateCoefficients(np.full(n_r, weight), 0.0)
        c = self._normalised_cost()
        self.cost_d.evaluator().UpdateCoefficients(np.zeros_like(c) if mode == "phase_one"
                                                   else c, 0.0)
        try:
            result = self.solver.Solve(self.prog, None, self.options)
        except RuntimeError:  # a solver that throws is a failed subproblem, not a crash
            return None
        if not result.is_success():
            return None
        d = result.GetSolution(self.d)
        s = result.GetSolution(self.s) if n_r else np.zeros(0)
        return d, s


def _start_excess(problem: MacroProblem, risk: RiskEvaluation, flows: np.ndarray) -> float:
    """``max CVaR - (epsilon - ROW_MARGIN)``, or the (9h) excess when that is positive:
    positive when a start needs phase one."""
    density = problem.density_excess(flows)
    if density > DENSITY_TOLERANCE:
        return density
    if problem.n_rows == 0:
        return -np.inf
    return float(np.max(risk.cvar) - (problem.epsilon - ROW_MARGIN))


def solve_optigmm(problem: MacroProblem, *, tau: float = 1e-3, gamma: float = 1.0,
                  eta: float = 1e-3, max_iterations: int = 50, solver: str = "clarabel",
                  initial_flows: np.ndarray | None = None,
                  warm_start: tuple[FlowPaths, np.ndarray] | None = None,
                  max_phase_one: int = 50, objective_tol: float = OBJECTIVE_TOL,
                  phase_one_only: bool = False) -> OptiGMMResult:
    """OptiGMM (Alg. 2) on problem (P); never raises for an infeasible or failed QP.

    Parameters
    ----------
    tau : proximal weight of (28a), with the flow costs normalised to [0, 1]
    gamma : step size in (0, 1]
    eta : stop when ``||F* - F_hat||_2 < eta`` (Alg. 2) ...
    objective_tol : ... or when an optimality step lowers the objective by less than this
        fraction of the flow-cost range
    initial_flows : a starting flow vector satisfying the marginals; it need not satisfy
        the CVaR constraints.  Default: the warm start if it is feasible, else the stay
        flows if they are, else whichever of the two violates less (then phase one).
    warm_start : ``(flows, solution)`` of the previous macro step, see
        :func:`shifted_flows`
    phase_one_only : stop at the first feasible iterate (a feasible point of (P) that owes
        nothing to the objective; ``crover crosscheck`` starts Ipopt from such points)
    """
    start_time = time.perf_counter()
    flows = problem.flows
    if initial_flows is not None:
        f_hat, start = np.clip(np.asarray(initial_flows, dtype=float), 0.0, None), "given"
        risk = problem.risk(f_hat)
    else:
        stay = stay_flows(flows, problem.gcs)
        candidates = []
        if warm_start is not None:
            candidates.append((shifted_flows(flows, problem.gcs, *warm_start, stay=stay)[0],
                               "warm"))
        candidates.append((stay, "stay"))
        scored = []
        for order, (f, name) in enumerate(candidates):
            r = problem.risk(f)
            scored.append((_start_excess(problem, r, f), order, f, name, r))
        feasible = [c for c in scored if c[0] <= 0.0]
        # The first feasible candidate (warm before stay), else the least violating one.
        _, _, f_hat, start, risk = (min(feasible, key=lambda c: c[1]) if feasible
                                    else min(scored, key=lambda c: c[0]))
    qp = _SubproblemQP(problem, tau, solver)
    # The optimality QPs need ROW_MARGIN of room in every CVaR row; a start with less goes
    # through phase one first.
    mode = "optimality" if _start_excess(problem, risk, f_hat) <= 0.0 else "phase_one"
    objective_history = [problem.objective(f_hat)]
    cvar_history = [float(np.max(risk.cvar)) if problem.n_rows else -np.inf]
    step_history: list[float] = []
    failures = 0
    status = "max_iterations"
    phase_one_iterations = 0
    iterations = 0
    best_feasible = f_hat if mode == "optimality" else None
    stop_reason = "iterations"

    # A phase-one-only call that starts feasible has nothing to do.
    while (iterations < max_iterations + max_phase_one
           and not (phase_one_only and mode == "optimality")):
        solution = qp.solve(f_hat, risk, mode)
        if solution is None:
            failures += 1
            status = "qp_failed"
            break
        d, _ = solution
        step = float(np.linalg.norm(d))
        f_new = np.clip(f_hat + gamma * d, 0.0, None)
        risk_new = problem.risk(f_new)
        violation_new = problem.violation(risk_new)
        iterations += 1
        step_history.append(step)

        if mode == "phase_one":
            phase_one_iterations += 1
            f_hat, risk = f_new, risk_new
            if _start_excess(problem, risk_new, f_hat) <= 0.0:
                mode = "optimality"
                best_feasible = f_hat
                if phase_one_only:
                    objective_history.append(problem.objective(f_hat))
                    cvar_history.append(float(np.max(risk.cvar)))
                    status, stop_reason = "converged", "phase_one"
                    break
            elif step < eta or phase_one_iterations >= max_phase_one:
                mode = "elastic"  # no feasible point reachable: keep penalised slacks
                failures += 1
            objective_history.append(problem.objective(f_hat))
            cvar_history.append(float(np.max(risk.cvar)))
            continue

        if mode == "optimality" and violation_new > 0.0:
            # Only QP solver error can do this: the linearisation is an upper bound, so every
            # point between F_hat and F* is feasible for the linearised rows.  Halve the step
            # until the exact CVaR holds; if it never does, keep the last iterate and stop.
            for _ in range(MAX_STEP_HALVINGS):
                d = 0.5 * d
                f_new = np.clip(f_hat + gamma * d, 0.0, None)
                risk_new = problem.risk(f_new)
                violation_new = problem.violation(risk_new)
                if violation_new == 0.0:
                    break
            step = float(np.linalg.norm(d))
            step_history[-1] = step
            if violation_new > 0.0:
                failures += 1
                status = "qp_failed"
                break
        f_hat, risk = f_new, risk_new
        if mode == "optimality":
            best_feasible = f_hat
        objective_history.append(problem.objective(f_hat))
        cvar_history.append(float(np.max(risk.cvar)) if problem.n_rows else -np.inf)
        decrease = (objective_history[-2] - objective_history[-1]) / problem.cost_scale
        if step < eta or (mode == "optimality" and 0 <= decrease < objective_tol):
            # Alg. 2 stops on the step; on nearly tied flow costs the proximal iteration
            # can keep shifting mass between tied paths by more than eta while the
            # normalised objective no longer moves, so that ends the loop too.
            stop_reason = "step" if step < eta else "objective"
            status = "converged" if mode == "optimality" else "relaxed"
            break
        if iterations - phase_one_iterations >= max_iterations:
            status = "max_iterations" if mode == "optimality" else "relaxed"
            break

    final = best_feasible if best_feasible is not None else f_hat
    if mode == "elastic" and status != "qp_failed":
        status = "relaxed"
        final = f_hat
    return OptiGMMResult.of(
        problem, final, status=status, iterations=iterations, started=start_time,
        solver=solver, failures=failures, phase_one_iterations=phase_one_iterations,
        objective_history=tuple(objective_history), max_cvar_history=tuple(cvar_history),
        step_history=tuple(step_history),
        extra={"n_flows": flows.n_flows, "n_rows": problem.n_rows, "stop": stop_reason,
               "start": start, "layer_sizes": problem.layer_sizes})


def kkt_residual(problem: MacroProblem, flows: np.ndarray, *, active_tol: float = 1e-7,
                 zero_tol: float = 1e-7) -> dict:
    """Relative stationarity residual of (P) at ``flows``, with the best multipliers.

    Solves ``min || c + J_A^T lam + D_A^T rho - A^T nu - mu ||`` over ``lam, rho, mu >= 0``
    and free ``nu``, where ``J_A`` are the gradients (eq. 26) of the CVaR rows within
    ``active_tol`` of epsilon, ``D_A`` the active density rows and ``mu`` lives on the flows
    below ``zero_tol`` (complementarity by construction).  Returns the residual divided by
    ``||c||`` and the primal feasibility figures.
    """
    from scipy.optimize import lsq_linear

    c = problem.flows.cost
    a_marg, b_marg = problem.flows.marginal_constraints()
    columns, lower = [], []
    if problem.n_rows:
        cvar = problem.risk(flows).cvar
        active = cvar >= problem.epsilon - active_tol
        if np.any(active):
            columns.append(problem.cvar_flow_gradients(flows)[active].T)
            lower.append(np.zeros(active.sum()))
    omega = np.concatenate(problem.flows.weights(flows))
    dens_active = omega >= problem.density_caps - active_tol
    if np.any(dens_active):
        m_all = sp.vstack(problem.flows.weight_maps).tocsr()
        columns.append(m_all[dens_active].toarray().T)
        lower.append(np.zeros(dens_active.sum()))
    columns.append(-a_marg.toarray().T)
    lower.append(np.full(a_marg.shape[0], -np.inf))
    zero = flows <= zero_tol
    columns.append(-np.eye(len(c))[:, zero])
    lower.append(np.zeros(zero.sum()))
    mat = np.hstack(columns)
    fit = lsq_linear(mat, -c, bounds=(np.concatenate(lower), np.full(mat.shape[1], np.inf)),
                     method="bvls", tol=1e-14, lsmr_tol="auto")
    residual = mat @ fit.x + c
    return {
        "stationarity": float(np.linalg.norm(residual) / max(np.linalg.norm(c), 1e-300)),
        "marginal_error": float(np.max(np.abs(a_marg @ flows - b_marg))),
        "min_flow": float(flows.min()),
        "max_cvar_violation": problem.max_cvar_violation(flows),
    }

"""CC-ADOC in our framework: the paper's chance-constrained ADOC comparison (section VII-B).

Zhu et al.'s ADOC plans the swarm's GMM greedily and keeps it off obstacles with a penalty:
the inner product of the swarm's density with the occupancy map.  The paper compares with
its chance-constrained variant.  Here it shares everything with C-ROVER except the three
things the paper names as its weaknesses:

* **greedy one-step planning**: the MPC (P) with horizon h = 1.  ADOC's step minimises a
  Q-functional, the Lagrangian of one step plus a value functional V of the next state
  (its approximate dynamic programming).  Here V is the exact cost-to-go of the same
  Lagrangian on the GC graph (:func:`value_functional`: Dijkstra with the transport cost
  ``W2^2`` and the obstacle term below on every GC entered) in place of (9a)'s
  transport-only Q, so the plan knows where the target is and what the way there costs;
* **chance constraints instead of CVaR**: for every obstacle l,
  ``P(-sd(X_{k+1}, O_l) > epsilon) = sum_j omega_j Phi((mu_j - epsilon) / s_j) <= alpha``
  with the Gaussian components ``(mu_j, s_j)`` of ``-sd`` of Lemmas 1-2: linear in the
  weights, so one LP per step solves it exactly; the depth of a violation is not seen;
* **a penalty-based obstacle term**: the Lagrangian adds ``rho * sum_j omega_j occ_j``
  with ``occ_j = sum_l P(sd(X^j, O_l) < 0)``, the mass of GC j inside the obstacles (the
  inner product of the density with the occupancy map, under the same linearised SDF),
  with rho in the units of W2^2 (:data:`OCCUPANCY_PENALTY` grid hops);
* **no risk-aware covariances**: the GCs of kappa = 0 (eq. 21 without the CVaR term's
  weighting), i.e. the round GCs of Fig. 8(a).

When the chance constraints leave no feasible point the rows are relaxed with slacks of a
large penalty and the step counts as a solver failure (as OptiGMM's phase one does).
The result carries the exact CVaR violation of the plan (Theorem 1), which shows what the
chance constraint lets through.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import scipy.sparse as sp
from scipy.special import ndtr

from ..macro.planner import MacroPlanner
from ..macro.problem import MacroPlan, build_macro_problem
from ..macro.transport import cost_to_go
from ..risk import risk_components

__all__ = ["CCADOCPlanner", "OCCUPANCY_PENALTY", "gc_occupancy", "value_functional"]

# Weight rho of the Lagrangian's obstacle term in grid hops: a unit of mass inside the
# obstacles costs as much as moving it OCCUPANCY_PENALTY grid spacings (W2^2 of one hop =
# spacing^2).  Perfect-tracking rollouts (macro_rollout, 45 steps), file seed and seeds
# 1, 2: with 0 (transport-only cost-to-go) scenario1 with 25 robots stalls on the file
# seed (the chance row of the first obstacle is used up by components parked in the
# 10 m strip under it and in front of the middle corridor); 1 stalls there too; 3 completes
# scenario1 with 25 robots and scenario2 with 25, but leaves 30 % short with 50 robots
# (seed 1); 10 completes all of them (19-24 steps), as does 30 on scenario2.
OCCUPANCY_PENALTY = 10.0
# Penalty of the chance-constraint slacks when the LP has no feasible point.
ELASTIC_PENALTY = 1e3


def gc_occupancy(gcs, obstacles) -> np.ndarray:
    """``occ_j = sum_l P(sd(X^j, O_l) < 0)`` of every GC: its mass inside the obstacles, the
    inner product of the GC's density with the occupancy map (linearised SDF, Lemma 1)."""
    if not len(obstacles):
        return np.zeros(gcs.size)
    mu, s = risk_components(gcs.means, gcs.covariances, obstacles)
    return ndtr(mu / s).sum(axis=0)


def value_functional(graph, node_cost) -> np.ndarray:
    """ADOC's value functional on the GC graph: the cost-to-go ``V(m, n)`` of the Lagrangian
    ``W2^2 + node_cost`` (a move into GC ``m'`` pays ``node_cost[m']``) from GC ``m`` to
    target component ``n``, by Dijkstra over the reversed graph; ``(G, N_target)``, ``inf``
    where the transport graph's terminal cost is.

    With ``node_cost = 0`` it is the transport graph's terminal cost Q; the last hop into a
    target component is priced as :func:`~crover_opt.macro.transport.source_edges` links it.
    """
    return cost_to_go(graph, node_cost=node_cost)


class CCADOCPlanner(MacroPlanner):
    """The macroscopic stage of CC-ADOC with C-ROVER's interface (``plan``, ``estimate``...)."""

    # EstGMM as Alg. 1 is written (the inliers keep the plan's weights), not C-ROVER's robot
    # counts.  A greedy step moves a share of a component one cell; the APF does not pull
    # any robot out of a crowd toward a lighter neighbour, so the counts report the move
    # undone and the next LP starts where the last one did.  scenario1, file seed, closed
    # loop at run code e045653: 25 robots stop at 64 % after 600 s (the last 14 macro steps
    # plan 0.059 of a 0.20 component one cell east and see 0.20 back where it was) and 50
    # arrive in 402 s with D = 208 m; with the plan's weights 25 arrive in 269 s and 50 in
    # 271 s with D = 170 m (docs/design-notes.md, "CC-ADOC").
    inlier_weights = "plan"

    def __init__(self, scenario, *, horizon: int = 1, occupancy_penalty: float =
                 OCCUPANCY_PENALTY) -> None:
        super().__init__(scenario, kappa=0.0)
        self.horizon = int(horizon)
        self.occupancy_penalty = float(occupancy_penalty)
        # rho in m^2, the units of W2^2: OCCUPANCY_PENALTY hops of the grid per unit of mass
        # inside the obstacles.
        self.rho = self.occupancy_penalty * self.settings.grid_spacing ** 2
        self.occupancy = gc_occupancy(self.gcs, self.obstacles)
        # Q-functional = stage Lagrangian + value functional of the next state: the terminal
        # cost is the cost-to-go of the same Lagrangian, obstacle term included.
        self.graph = dataclasses.replace(
            self.graph, terminal_cost=value_functional(self.graph, self.rho * self.occupancy))

    def plan(self, state, *, initial_flows=None, warm: bool = True):
        from pydrake.solvers import ClarabelSolver, MathematicalProgram

        t0 = time.perf_counter()
        p = self.settings
        problem = build_macro_problem(state, self.graph, self.obstacles,
                                      alpha=p.alpha, epsilon=p.epsilon, horizon=self.horizon,
                                      lambda_stage=p.lambda_stage,
                                      lambda_terminal=p.lambda_terminal,
                                      density_bound=p.density_bound)
        flows = problem.flows
        n_f, n_o = flows.n_flows, problem.n_obstacles
        m = sp.vstack(flows.weight_maps).tocsr()           # omega (all steps) = m F
        # P(-sd > eps) of every (row, GC).
        tail = ndtr((problem.risk_means - problem.epsilon) / problem.risk_stds)
        rows = []
        offset = 0
        for step, size in enumerate(problem.layer_sizes):
            block = slice(step * n_o, (step + 1) * n_o)
            chance = np.zeros((n_o, m.shape[0]))
            chance[:, offset:offset + size] = tail[block, :size]
            rows.append(chance)
            offset += size
        # The Lagrangian's obstacle term on every planned step, then (9a) with it scaled
        # to [0, 1] as OptiGMM's cost is.
        occupancy = self.occupancy[np.concatenate(flows.layer_gcs)]
        cost = flows.cost + p.lambda_stage * self.rho * (m.T @ occupancy)
        cost = (cost - cost.min()) / max(float(cost.max() - cost.min()), 1e-12)

        prog = MathematicalProgram()
        f = prog.NewContinuousVariables(n_f, "F")
        a_marg, b_marg = flows.marginal_constraints()
        prog.AddLinearEqualityConstraint(a_marg.toarray(), b_marg, f)
        prog.AddBoundingBoxConstraint(0.0, np.inf, f)
        prog.AddLinearConstraint(m.toarray(), np.zeros(m.shape[0]),
                                 np.full(m.shape[0], p.density_bound), f)
        prog.AddLinearCost(cost, 0.0, f)
        n_r = problem.n_rows
        if n_r:
            s = prog.NewContinuousVariables(n_r, "s")
            prog.AddBoundingBoxConstraint(0.0, np.inf, s)
            chance = np.vstack(rows) @ m.toarray()
            prog.AddLinearConstraint(np.hstack([chance, -np.eye(n_r)]),
                                     np.full(n_r, -np.inf), np.full(n_r, problem.alpha),
                                     np.concatenate([f, s]))
            prog.AddLinearCost(np.full(n_r, ELASTIC_PENALTY), 0.0, s)
        failures = 0
        status = "converged"
        try:
            result = ClarabelSolver().Solve(prog)
            ok = result.is_success()
        except RuntimeError:
            ok = False
        if ok:
            solution = np.clip(result.GetSolution(f), 0.0, None)
            if n_r and np.max(result.GetSolution(s)) > 1e-7:
                status, failures = "relaxed", 1
        else:   # keep every component where it is (a counted failure)
            from ..macro.problem import stay_flows

            solution, status, failures = stay_flows(flows, self.gcs), "qp_failed", 1
        return problem, MacroPlan.of(problem, solution, status=status, iterations=1,
                                     started=t0, solver="clarabel-lp", failures=failures,
                                     extra={"n_flows": n_f, "n_rows": n_r,
                                            "method": "cc-adoc"})


def make_guidance(scenario, model, config=None):
    """CC-ADOC's guidance (``--method cc-adoc``): the GMM guidance over :class:`CCADOCPlanner`."""
    from ..macro.guidance import GMMGuidance

    return GMMGuidance(CCADOCPlanner(scenario), model,
                       getattr(config, "guidance", None), name="cc-adoc")

"""The macroscopic stage as one object: C and its graph once per map, (P) + OptiGMM per step."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..gmm import GaussianMixture
from .discretization import GCSet, gc_set_for_scenario
from .estimation import EstGMMResult, est_gmm, initial_gmm, outlier_threshold
from .optigmm import solve_optigmm
from .problem import MacroPlan, MacroProblem, problem_from_settings
from .transport import TransportGraph, build_transport_graph, macro_step_duration, transport_radius

__all__ = ["MacroPlanner", "MacroStep", "macro_rollout"]


@dataclass(frozen=True, eq=False)
class MacroStep:
    """One planning step: the state it started from, problem (P) and OptiGMM's answer."""

    index: int
    state: GaussianMixture
    problem: MacroProblem
    result: MacroPlan


class MacroPlanner:
    """Risk-aware discretisation and transport graph of a scenario, then OptiGMM per step.

    The scenario is read once, here: C and the transport graph are built from its map, and
    the planner keeps only the typed parts it uses afterwards (``settings``: the
    ``[planner]`` table; ``swarm``: robot, target, arrival region, seed; ``obstacles``).

    Parameters
    ----------
    scenario : Scenario
    kappa : override of the scenario's kappa (eq. 21)
    solver : QP solver of OptiGMM (``clarabel`` or ``osqp``)
    """

    # EstGMM's weights of the inliers (:func:`~crover_opt.macro.estimation.est_gmm`): the
    # robots' counts, which keep the component count, and t_p, flat in N_r
    # (docs/design-notes.md, "EstGMM").
    inlier_weights: str = "counts"

    def __init__(self, scenario, *, kappa: float | None = None, solver: str = "clarabel"):
        self.settings = scenario.planner
        self.swarm = scenario.swarm
        self.obstacles = scenario.convex_obstacles
        self.n_robots = scenario.n_robots
        self.solver = solver
        self.gcs: GCSet = gc_set_for_scenario(scenario, kappa=kappa)
        self.radius = transport_radius(self.settings, self.swarm.robot)
        self.step_duration = macro_step_duration(self.settings, self.swarm.robot)
        self.graph: TransportGraph = build_transport_graph(
            self.gcs, self.swarm.target, self.radius, self.obstacles,
            clearance=self.settings.mean_clearance(self.swarm.robot.radius))
        self._previous: tuple | None = None

    def problem(self, state: GaussianMixture) -> MacroProblem:
        """(P) at ``state`` with the scenario's planner settings."""
        return problem_from_settings(state, self.graph, self.obstacles, self.settings,
                                     robot_radius=self.swarm.robot.radius,
                                     n_robots=self.n_robots)

    def plan(self, state: GaussianMixture, *, initial_flows=None, warm: bool = True
             ) -> tuple[MacroProblem, MacroPlan]:
        """(P) at ``state`` solved by OptiGMM, warm-started from the previous call's plan."""
        p = self.settings
        problem = self.problem(state)
        result = solve_optigmm(problem, tau=p.tau, gamma=p.gamma, eta=p.eta,
                               max_iterations=p.max_iterations, solver=self.solver,
                               initial_flows=initial_flows,
                               warm_start=self._previous if warm else None)
        self._previous = (problem.flows, result.flows)
        return problem, result

    def estimate(self, positions, planned: GaussianMixture) -> EstGMMResult:
        """EstGMM (Alg. 1) with outlier GCs lighter than ``min_component_weight`` folded in,
        and at most ``max_components`` components (the lightest fold into the nearest).

        One stray robot of a thousand is a GC of weight 0.001; planning it as a component of
        its own would make t_p grow with N_r, against the paper's central claim.  Clusters
        of outliers at least ``min_component_weight`` heavy stay components of their own.
        """
        eta = outlier_threshold(planned, self.settings.outlier_threshold)
        est = est_gmm(self.gcs, positions, planned, eta, inlier_weights=self.inlier_weights)
        merged = est.gmm.merged_small(self.settings.min_component_weight,
                                      self.settings.max_components)
        return EstGMMResult(merged, est.outliers, est.outlier_gcs)

    def next_state(self, result: MacroPlan) -> GaussianMixture:
        """The planned mixture of the next step with negligible components folded in."""
        return result.next_gmm.merged_small(self.settings.min_component_weight,
                                            self.settings.max_components)

    def at_target(self, state: GaussianMixture) -> bool:
        """Whether every component's mean lies within the target's arrival region."""
        maha = self.swarm.target.mahalanobis(state.means).min(axis=1)
        return bool(np.all(maha <= self.swarm.reach_mahalanobis))


def macro_rollout(scenario, *, max_steps: int = 60, planner: MacroPlanner | None = None,
                  positions=None) -> list[MacroStep]:
    """Run the macroscopic stage alone, each plan taken as the next state (perfect tracking).

    Starts from the EM mixture of the robots' start positions (Alg. 3, line 2) and stops when
    the planned mixture lies in the target area or after ``max_steps``.  These are the swarm
    states that ``crover crosscheck`` samples.
    """
    planner = planner or MacroPlanner(scenario)
    x0 = scenario.start_positions if positions is None else positions
    state = initial_gmm(x0, seed=scenario.swarm.seed,
                        min_variance=scenario.swarm.robot.radius ** 2)
    steps = []
    for k in range(max_steps):
        problem, result = planner.plan(state)
        steps.append(MacroStep(k, state, problem, result))
        state = planner.next_state(result)
        if planner.at_target(state):
            break
    return steps

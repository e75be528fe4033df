"""C-ROVER's macroscopic stage as the closed loop's guidance: lines 2, 4-6 and 10 of Alg. 3.

Per macro step k (the loop of :mod:`crover_opt.sim.loop` calls these):

* ``step``: OptiGMM on (P) at p_k gives pi*_k and p*_{k+1} (line 4); the GMMs interpolated
  between p_k and p*_{k+1} along pi*_k (line 5); APF waypoints through them, eq. (11)
  (line 6).  Robots that no component of p_k accounts for (stragglers), and robots whose
  straight transport to their end point crosses an obstacle (``blocked``), follow their
  shortest path in the transport graph (:func:`crover_opt.macro.transport.straggler_paths`).
* ``observe``: p_{k+1} = EstGMM(x(k + 1), p*_{k+1}, C) (line 10).

A macro step lasts ``MacroPlanner.step_duration`` (one transport radius at the tracking
speed); the waypoints of eq. (11) are spread evenly over it and the DMPC tracks them in time.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..gmm import GaussianMixture, interpolate_mixtures, w2_mixture
from ..guidance import GuidedStep
from ..micro.apf import APFConfig, apf_waypoints, transport_targets
from .estimation import initial_gmm
from .planner import MacroPlanner
from .transport import congested_cost_to_go, segments_clear, straggler_paths

__all__ = ["GuidanceConfig", "GMMGuidance", "apf_config_for", "first_transport",
           "plan_transport", "crover_guidance", "kappa0_guidance"]

# Share of the top speed a straggler's graph path is laid out for (the DMPC needs a little
# slack to catch up after turning).
STRAGGLER_SPEED_SHARE = 0.9


@dataclass(frozen=True)
class GuidanceConfig:
    """Settings of the GMM guidance that are not the paper's (those are in the scenario).

    apf_period : macro-step seconds per APF iteration of eq. (11)
    straggler_mahalanobis : robots farther than this from every component of p_k follow
        the transport graph on their own
    route_blocked : robots whose straight transport crosses an obstacle follow it too
    path_clearance : robot radii a robot's path keeps from obstacles, or, where it is
        nearer already, the robot's own clearance
        (:func:`~crover_opt.macro.transport.segments_clear`): a straight transport that
        would not keep it is routed along the graph, and a graph path drops the robot's
        offset from its GC where it would not; 0: only crossing an obstacle counts.
        12 (1.44 m for the bundled robots): the knee of a sweep of 0-16 on
        narrow_passages and scenario2 (``docs/design-notes.md``, "Paths that keep
        clear of walls"; ``results/path_clearance/``)
    apf : potential-field settings; None: :func:`apf_config_for` the map and robot
    """

    apf_period: float = 0.5
    straggler_mahalanobis: float = 3.0
    route_blocked: bool = True
    path_clearance: float = 12.0
    apf: APFConfig | None = None

    def __post_init__(self) -> None:
        if not (np.isfinite(self.path_clearance) and self.path_clearance >= 0):
            raise ValueError(f"path_clearance must be finite and >= 0, got "
                             f"{self.path_clearance}")


def apf_config_for(grid_spacing: float, radius: float) -> APFConfig:
    """Potential-field settings scaled to the map (its GC grid spacing) and the robot
    (its radius)."""
    return APFConfig(bandwidth=max(0.1 * grid_spacing, 2 * radius),
                     influence=2 * radius, max_step=0.05 * grid_spacing)


def first_transport(problem, result) -> tuple[np.ndarray, GaussianMixture]:
    """pi*_k as a coupling between p_k's components and the GCs of p*_{k+1} (eq. 10)."""
    paths = problem.flows.paths
    flows = np.clip(result.flows, 0.0, None)
    gcs, column = np.unique(paths[:, 1], return_inverse=True)
    coupling = np.zeros((problem.flows.source.n_components, len(gcs)))
    np.add.at(coupling, (paths[:, 0], column.ravel()), flows)
    mass = coupling.sum(axis=0)
    keep = mass > 1e-9
    coupling = coupling[:, keep]
    w = mass[keep]
    nxt = GaussianMixture(w / w.sum(), problem.gcs.means[gcs[keep]],
                          problem.gcs.covariances[gcs[keep]])
    return coupling / coupling.sum(), nxt


def plan_transport(planner: MacroPlanner, state: GaussianMixture
                   ) -> tuple[object, object, np.ndarray, GaussianMixture, bool]:
    """One macro step's planning, as Algorithm 1 line 4 counts it in t_p: OptiGMM from
    ``state``, the first transport pi*_k (eq. 10) and, once the planned mixture is at the
    target, the last approach into the target mixture itself with its W2 coupling.

    Returns ``(problem, result, coupling, planned, final)``.  The guidance step and the
    re-timing of t_p (``reproduce/retime.py``) both call this, so they time the same work.
    """
    problem, result = planner.plan(state)
    coupling, planned = first_transport(problem, result)
    final = planner.at_target(planned)
    if final:   # the last approach: into the target mixture itself
        planned = planner.swarm.target
        coupling = w2_mixture(state, planned)[1]
    return problem, result, coupling, planned, final


class GMMGuidance:
    """C-ROVER's guidance (see the module docstring) over a macroscopic planner.

    ``planner`` is a :class:`MacroPlanner` (C-ROVER, or kappa = 0 for the ablation; the
    CC-ADOC baseline's planner is one with another solver).  The guidance reads the map, the
    swarm's target and the planner settings from it, never from the scenario.
    """

    control = None

    def __init__(self, planner: MacroPlanner, model, config: GuidanceConfig | None = None, *,
                 name: str = "crover") -> None:
        self.planner, self.model = planner, model
        self.config = config or GuidanceConfig()
        self.name = name
        self.obstacles = planner.obstacles
        self.apf = self.config.apf or apf_config_for(planner.settings.grid_spacing,
                                                     model.radius)
        self.state: GaussianMixture | None = None
        self._planned = None
        self._result = None
        self._final = False

    @property
    def kappa(self) -> float | None:
        return getattr(self.planner.gcs, "kappa", None)

    def start(self, positions) -> None:                               # line 2
        swarm = self.planner.swarm
        self.state = initial_gmm(positions, seed=swarm.seed,
                                 min_variance=swarm.robot.radius ** 2)

    def step(self, p_now, macro_step: int) -> GuidedStep:
        cfg, model, planner, state = self.config, self.model, self.planner, self.state
        t0 = time.perf_counter()                                      # line 4: OptiGMM
        _, result, coupling, planned, final = plan_transport(planner, state)
        t_plan = time.perf_counter() - t0
        duration = planner.step_duration
        steps = max(1, int(round(duration / model.dt)))
        n_apf = max(2, int(round(duration / cfg.apf_period)))
        period = steps * model.dt / n_apf
        # lines 5-6: interpolated GMMs and APF waypoints
        t0 = time.perf_counter()
        mixtures = [interpolate_mixtures(state, planned, s / n_apf, plan=coupling)
                    for s in range(1, n_apf + 1)]
        counts = {"assignment_fallbacks": 0}
        ends = transport_targets(p_now, state, planned, coupling, counts=counts)
        t_frac = np.linspace(0.0, 1.0, n_apf + 1)[:, None, None]
        carrier = p_now[None] + t_frac * (ends - p_now)[None]
        stray = state.mahalanobis(p_now).min(axis=1) > cfg.straggler_mahalanobis
        # A component's affine transport map carries all its robots the same way: those
        # beside a wall the move passes around would be pressed into it (scenario1, 10,000
        # robots: the last 1093 packed at 0.51 against one obstacle's face). They are led
        # around it along the graph as the stragglers are.
        blocked = np.zeros_like(stray)
        clearance = cfg.path_clearance * model.radius
        if cfg.route_blocked:
            blocked[~stray] = ~segments_clear(p_now[~stray], ends[~stray],
                                              planner.graph.obstacles, clearance=clearance)
        stray |= blocked
        if np.any(stray):
            budget = STRAGGLER_SPEED_SHARE * model.v_max * steps * model.dt
            peak = planner.settings.straggler_congestion
            to_go = None if peak <= 0 else congested_cost_to_go(
                p_now, planner.graph, model.radius, planner.settings.grid_spacing, peak)
            carrier[:, stray] = straggler_paths(p_now[stray], planner.graph, budget, n_apf,
                                                to_go=to_go, clearance=clearance)
        waypoints = apf_waypoints(p_now, mixtures, model.radius, self.obstacles, self.apf,
                                  carrier=carrier)
        t_waypoints = time.perf_counter() - t0
        record = {"macro_step": macro_step, "estimated": state.to_dict(),
                  "planned": planned.to_dict(),
                  "stragglers": int(stray.sum()), "blocked": int(blocked.sum()),
                  "assignment_fallbacks": counts["assignment_fallbacks"],
                  "binding_cvar_rows": result.binding_rows,
                  "optigmm": {"status": result.status, "iterations": result.iterations,
                              "objective": result.objective,
                              "max_cvar_violation": result.max_cvar_violation,
                              "time_s": result.time_s}}
        self._planned, self._result, self._final = planned, result, final
        # A split made by the fallback is a recovered failure of the exact solver.
        failures = int(result.failures) + counts["assignment_fallbacks"]
        return GuidedStep(waypoints, steps, period, record, failures, t_plan,
                          t_waypoints)

    def observe(self, positions) -> int:                              # line 10: EstGMM
        planned = self._planned if self._final else self.planner.next_state(self._result)
        est = self.planner.estimate(positions, planned)
        self.state = est.gmm
        return int(est.n_outliers)


def crover_guidance(scenario, model, config=None) -> GMMGuidance:
    """C-ROVER (``--method crover``); ``config`` a LoopConfig or None."""
    return GMMGuidance(MacroPlanner(scenario), model,
                       getattr(config, "guidance", None))


def kappa0_guidance(scenario, model, config=None) -> GMMGuidance:
    """C-ROVER on round GCs, kappa = 0 (``--method kappa0``, Table IV's ablation)."""
    return GMMGuidance(MacroPlanner(scenario, kappa=0.0), model,
                       getattr(config, "guidance", None), name="kappa0")

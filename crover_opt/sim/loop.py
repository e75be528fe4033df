"""The closed loop of C-ROVER, Alg. 3.

Once per map: the risk-aware GC set C and its transport graph (cached on disk).  Then

    p_0 = EM(x(0))                                              (line 2)
    per macro step k until the robots have arrived:
        OptiGMM on (P) at p_k -> pi*_k, p*_{k+1}                 (line 4)     t_p
        interpolated GMMs between p_k and p*_{k+1} along pi*_k   (line 5)     t_c
        APF waypoints through them, eq. (11)                     (line 6)     t_c
        every controller step: DMPC for every robot, eq. (12)    (lines 7-9)  t_c
            and the robots move with their exact model (RK4 of the nonlinear kinematics)
        p_{k+1} = EstGMM(x(k + 1), p*_{k+1}, C)                  (line 10)    t_p

A macro step lasts ``MacroPlanner.step_duration`` (one transport radius at 70 % of the top
speed); with ``LoopConfig(adaptive_step=True)`` it lasts what its longest planned move
(between the means of a pair that pi*_k moves weight along) needs at that speed, at least
30 % of the nominal step (measured: 5 % less simulated time on scenario1 with 250 robots;
off by default).  The waypoints of eq. (11) are spread evenly over the step and the DMPC
tracks them in time.

The run stops when the swarm has arrived (the fraction ``arrival_fraction`` of robots inside
the target area, INTERFACE.md section 3), at the simulated-time bound, after
``max_macro_steps``, at a wall-clock bound, or on Ctrl-C; whatever stops it, the trajectories
so far are returned (``stopped`` says why) so that the caller can write a partial run.

Faults for tests and robustness studies (:class:`Faults`): stuck robots (their inputs are
ignored), noise on the positions the planner and controllers measure, and injected solver
failures (a robot's subproblem treated as failed: it brakes, and it is counted).
"""

from __future__ import annotations

import signal
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from ..gmm import GaussianMixture, interpolate_mixtures, w2_mixture
from ..macro.estimation import initial_gmm
from ..macro.planner import MacroPlanner
from ..micro.apf import APFConfig, apf_waypoints, transport_targets
from ..micro.controller import ControlConfig, SwarmController
from ..micro.dmpc import DMPCConfig
from ..micro.models import model_for_robot
from .metrics import arrived, trajectory_metrics

__all__ = ["Faults", "LoopConfig", "RunResult", "GuidedStep", "GMMGuidance", "run_closed_loop",
           "apf_config_for", "first_transport", "graph_paths"]


@dataclass(frozen=True)
class Faults:
    """Injected faults; all off by default.

    stuck : indices of robots that never move (their inputs are ignored)
    stuck_fraction : alternatively, this fraction of robots chosen at random (``seed``)
    position_noise : standard deviation (m) of the noise on measured positions (what
        EstGMM, APF and the controllers see; the robots' true positions are recorded)
    solver_failure_rate : probability per robot and control step that its subproblem is
        treated as failed (the robot brakes; counted in ``solver_failures``)
    seed : seed of the fault draws
    """

    stuck: tuple[int, ...] = ()
    stuck_fraction: float = 0.0
    position_noise: float = 0.0
    solver_failure_rate: float = 0.0
    seed: int = 12345

    def stuck_mask(self, n: int) -> np.ndarray:
        mask = np.zeros(n, dtype=bool)
        mask[list(self.stuck)] = True
        if self.stuck_fraction > 0:
            rng = np.random.default_rng(self.seed)
            k = int(round(self.stuck_fraction * n))
            mask[rng.choice(n, size=k, replace=False)] = True
        return mask


@dataclass(frozen=True)
class LoopConfig:
    """Settings of the closed loop (the scenario file holds the paper's parameters)."""

    max_macro_steps: int | None = None
    max_time: float | None = None          # simulated seconds; None: the scenario's
    max_wall_time: float | None = None     # wall-clock seconds; None: unbounded
    arrival_fraction: float = 1.0          # the swarm has arrived when this share has
    apf_period: float = 0.5                # macro-step seconds per APF iteration (eq. 11)
    straggler_mahalanobis: float = 3.0     # robots farther from every component follow C
    adaptive_step: bool = False            # a macro step lasts what its longest move needs
    min_step_fraction: float = 0.3         # ... but at least this share of the nominal step
    control: ControlConfig | None = None   # None: from the scenario's [controller]
    apf: APFConfig | None = None           # None: apf_config_for(scenario)
    faults: Faults = field(default_factory=Faults)
    progress: bool = False
    record_every_macro: bool = True        # keep the planned GMM of every step (plan.json)


@dataclass
class RunResult:
    """A run, complete or partial."""

    scenario: object
    positions: np.ndarray              # (T + 1, N, 2) true centres at every controller step
    headings: np.ndarray               # (T + 1, N)
    dt: float
    radius: float
    stopped: str
    macro_steps: int
    t_s: float
    t_p_s: float
    t_c_s: float
    solver_failures: int
    plans: list                        # per macro step: dict of the planned GMM and stats
    stuck: np.ndarray                  # (N,) bool
    outliers: list                     # EstGMM's outlier count per macro step
    control_times: dict                # seconds per part of the control steps
    control_steps: int
    qp_inaccurate: int = 0             # fast DMPC answers beyond tolerance (then filtered)
    t_est_s: float = 0.0               # the EM and EstGMM part of t_p
    filtered: int = 0                  # robot-steps whose speed the safety filter changed
    recoveries: int = 0                # reversing manoeuvres of stuck Ackermann cars
    metrics: dict = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return bool(self.metrics.get("success", False))


def apf_config_for(scenario, model) -> APFConfig:
    """Potential-field settings scaled to the map (grid spacing) and the robot (radius)."""
    spacing = scenario.planner.grid_spacing
    return APFConfig(bandwidth=max(0.1 * spacing, 2 * model.radius),
                     influence=2 * model.radius, max_step=0.05 * spacing)


@contextmanager
def _interruptible():
    """Turn SIGTERM into KeyboardInterrupt while the loop runs (Ctrl-C already is one)."""
    def handler(signum, frame):  # pragma: no cover - exercised by the CLI test
        raise KeyboardInterrupt
    try:
        previous = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        previous = None
    try:
        yield
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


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


def graph_paths(points, graph, budget: float, n_steps: int) -> np.ndarray:
    """Paths along the transport graph toward the target for robots far from the swarm.

    A robot that no component of the swarm's mixture accounts for (a straggler) is planned
    for individually: from its GC (the one of highest density at the robot, as in EstGMM)
    it follows the successors of least ``W2^2 + min_n Q(., n)`` (edge cost plus Dijkstra
    cost-to-go, the terms of eq. 9a), i.e. its shortest path to the target in C, for
    ``budget`` metres (what the robot can drive in one macro step).  Half of the robot's
    offset from its GC's mean is kept, so that the stragglers of one GC do not all aim at
    one point.  The graph's edges are collision-free segments, so the robot is led around
    obstacles that the straight pull of the APF would push it against.

    Returns the paths sampled at ``n_steps + 1`` evenly spaced arc lengths,
    ``(n_steps + 1, n, 2)``.
    """
    from ..macro.transport import segments_clear

    gcs = graph.gcs
    p = np.atleast_2d(points)
    # The robot's GC: of the most likely ones, the first whose mean it can see (a wall
    # between robot and GC would make the path's first leg run into it).
    dens = gcs.component_pdfs(p)
    ranked = np.argsort(-dens, axis=1, kind="stable")[:, :16]
    seen = segments_clear(np.repeat(p, ranked.shape[1], axis=0),
                          gcs.means[ranked.ravel()], graph.obstacles).reshape(ranked.shape)
    to_go = graph.terminal_cost.min(axis=1)
    # Of those within a transport radius, the one of least cost-to-go: a straggler's first
    # GC never lies behind it, so its path makes progress from one macro step to the next.
    near = np.linalg.norm(gcs.means[ranked] - p[:, None, :], axis=2) <= graph.radius
    score = np.where(seen & near, to_go[ranked], np.inf)
    first = np.where(np.isfinite(score).any(axis=1), np.argmin(score, axis=1),
                     np.where(seen.any(axis=1), np.argmax(seen, axis=1), 0))
    here = ranked[np.arange(len(p)), first]
    out = np.empty((n_steps + 1, len(p), 2))
    for k, g in enumerate(here):
        offset = 0.5 * (p[k] - gcs.means[g])
        corners = [p[k], gcs.means[g] + offset]
        length = np.linalg.norm(corners[1] - corners[0])
        while length < budget:
            nbrs = graph.indices[graph.indptr[g]:graph.indptr[g + 1]]
            cost = graph.edge_cost[graph.indptr[g]:graph.indptr[g + 1]] + to_go[nbrs]
            cost[nbrs == g] = np.inf            # staying always ties with the best hop
            best = int(np.argmin(cost))
            if not np.isfinite(cost[best]) or to_go[nbrs[best]] >= to_go[g]:
                break                           # the bottom of the cost-to-go: arrived
            g = nbrs[best]
            corners.append(gcs.means[g] + offset)
            length += np.linalg.norm(corners[-1] - corners[-2])
        out[:, k] = _along(np.array(corners), min(budget, length), n_steps)
    return out


def _along(corners: np.ndarray, length: float, n_steps: int) -> np.ndarray:
    """Points at ``n_steps + 1`` even arc lengths in ``[0, length]`` of a polyline."""
    seg = np.linalg.norm(np.diff(corners, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.linspace(0.0, length, n_steps + 1)
    return np.c_[np.interp(s, cum, corners[:, 0]), np.interp(s, cum, corners[:, 1])]


def _longest_move(source: GaussianMixture, target: GaussianMixture, coupling) -> float:
    """The longest distance between the means of a pair the coupling moves weight along."""
    ii, jj = np.nonzero(coupling > 1e-6 * coupling.max())
    if len(ii) == 0:
        return 0.0
    return float(np.linalg.norm(source.means[ii] - target.means[jj], axis=1).max())


def _reference(waypoints: np.ndarray, period: float, times: np.ndarray) -> np.ndarray:
    """Waypoints ``(S + 1, N, 2)`` at ``s * period`` read at ``times`` (H,): ``(N, H, 2)``,
    linear in between, the last one held after the end."""
    s = len(waypoints) - 1
    u = np.clip(times / period, 0.0, s)
    idx = np.minimum(np.floor(u).astype(int), max(s - 1, 0))
    frac = (u - idx)[:, None, None]
    nxt = np.minimum(idx + 1, s)
    ref = waypoints[idx] + frac * (waypoints[nxt] - waypoints[idx])
    return ref.transpose(1, 0, 2)


def _gmm_record(gmm: GaussianMixture) -> dict:
    return {"weights": gmm.weights.tolist(), "means": gmm.means.tolist(),
            "covariances": gmm.covariances.tolist()}


@dataclass
class GuidedStep:
    """What a guidance hands the control loop for one macro step.

    waypoints : (S + 1, N, 2) waypoints at ``s * period``, s = 0..S (the first is where the
        robots are)
    steps : controller steps of this macro step
    period : seconds between waypoints
    record : the step's entry of plan.json (or None)
    failures : solver failures of the planning, counted in ``solver_failures``
    t_plan, t_waypoints : wall seconds of the planning (t_p) and of the waypoints (t_c)
    """

    waypoints: np.ndarray
    steps: int
    period: float
    record: dict | None
    failures: int
    t_plan: float
    t_waypoints: float


class GMMGuidance:
    """C-ROVER's macroscopic stage as the loop's guidance: lines 2, 4-6 and 10 of Alg. 3.

    ``planner`` is a :class:`MacroPlanner` (C-ROVER, or kappa = 0 for the ablation) or any
    object with its interface (the CC-ADOC baseline's planner).
    """

    name = "crover"

    def __init__(self, scenario, planner, model, cfg: LoopConfig) -> None:
        self.scenario, self.planner, self.model, self.cfg = scenario, planner, model, cfg
        self.obstacles = scenario.convex_obstacles
        self.apf = cfg.apf or apf_config_for(scenario, model)
        self.state = None
        self._planned = None
        self._result = None
        self._final = False

    @property
    def kappa(self):
        return getattr(self.planner.gcs, "kappa", None)

    def start(self, positions) -> None:                               # line 2
        self.state = initial_gmm(positions, seed=self.scenario.swarm.seed)

    def step(self, p_now, macro_step: int) -> GuidedStep:
        from ..macro.transport import TRACKING_SPEED_FRACTION

        cfg, model, planner, state = self.cfg, self.model, self.planner, self.state
        t0 = time.perf_counter()                                      # line 4: OptiGMM
        problem, result = planner.plan(state)
        coupling, planned = first_transport(problem, result)
        final = planner.at_target(planned)
        if final:   # the last approach: into the target mixture itself
            planned = self.scenario.swarm.target
            coupling = w2_mixture(state, planned)[1]
        t_plan = time.perf_counter() - t0
        # The step lasts what its longest planned move needs at the tracking speed
        # (at most the nominal step, which covers a whole transport radius).
        duration = planner.step_duration
        if cfg.adaptive_step:
            duration = min(duration, max(
                cfg.min_step_fraction * duration,
                _longest_move(state, planned, coupling)
                / (TRACKING_SPEED_FRACTION * model.v_max)))
        steps = max(1, int(round(duration / model.dt)))
        n_apf = max(2, int(round(duration / cfg.apf_period)))
        period = steps * model.dt / n_apf
        # lines 5-6: interpolated GMMs and APF waypoints
        t0 = time.perf_counter()
        mixtures = [interpolate_mixtures(state, planned, s / n_apf, plan=coupling)
                    for s in range(1, n_apf + 1)]
        ends = transport_targets(p_now, state, planned, coupling)
        t_frac = np.linspace(0.0, 1.0, n_apf + 1)[:, None, None]
        carrier = p_now[None] + t_frac * (ends - p_now)[None]
        stray = state.mahalanobis(p_now).min(axis=1) > cfg.straggler_mahalanobis
        if np.any(stray):
            carrier[:, stray] = graph_paths(p_now[stray], planner.graph,
                                            0.9 * model.v_max * steps * model.dt, n_apf)
        waypoints = apf_waypoints(p_now, mixtures, model.radius, self.obstacles, self.apf,
                                  carrier=carrier)
        t_waypoints = time.perf_counter() - t0
        record = None
        if cfg.record_every_macro:
            record = {"macro_step": macro_step, "state": _gmm_record(state),
                      "planned": _gmm_record(planned),
                      "optigmm": {"status": result.status, "iterations": result.iterations,
                                  "objective": result.objective,
                                  "max_cvar_violation": result.max_cvar_violation,
                                  "time_s": result.time_s}}
        self._planned, self._result, self._final = planned, result, final
        return GuidedStep(waypoints, steps, period, record, int(result.failures), t_plan,
                          t_waypoints)

    def observe(self, positions) -> int:                              # line 10: EstGMM
        planned = self._planned if self._final else self.planner.next_state(self._result)
        est = self.planner.estimate(positions, planned)
        self.state = est.gmm
        return int(est.n_outliers)


def run_closed_loop(scenario, config: LoopConfig | None = None, *, planner=None,
                    kappa: float | None = None, guidance=None) -> RunResult:
    """Alg. 3 on ``scenario``; returns the (possibly partial) run with its metrics.

    ``guidance`` (default: :class:`GMMGuidance` over ``planner``, itself by default a
    :class:`MacroPlanner` of the scenario) makes the waypoints of every macro step; the
    baselines of :mod:`crover_opt.baselines` bring their own.
    """
    cfg = config or LoopConfig()
    wall0 = time.perf_counter()
    ctrl_cfg = scenario.controller
    model = model_for_robot(scenario.swarm.robot, dt=ctrl_cfg.dt)
    control = cfg.control or ControlConfig(dmpc=DMPCConfig(horizon=ctrl_cfg.horizon))
    n = scenario.n_robots
    dt = model.dt
    max_time = cfg.max_time if cfg.max_time is not None else scenario.swarm.max_time
    target, reach = scenario.swarm.target, scenario.swarm.reach_mahalanobis
    faults = cfg.faults
    stuck = faults.stuck_mask(n)
    moving = ~stuck
    noise_rng = np.random.default_rng(faults.seed + 1)
    fail_rng = np.random.default_rng(faults.seed + 2)

    t_p = t_c = t_est = 0.0
    t0 = time.perf_counter()
    import sklearn.mixture  # noqa: F401  (EM's import is set-up, not planning time)

    if guidance is None:
        planner = planner or MacroPlanner(scenario, kappa=kappa)     # line 1 (cached)
        guidance = GMMGuidance(scenario, planner, model, cfg)
    controller = SwarmController(model, n, guidance.obstacles, config=control)
    start = scenario.start_positions
    heading0 = _initial_headings(start, target)
    states = np.array([model.initial_state(p, h) for p, h in zip(start, heading0,
                                                                   strict=True)])
    step_all = model.step.map(n, "thread", 2) if n >= 200 else model.step.map(n)
    setup_s = time.perf_counter() - t0

    def measured(p):
        if faults.position_noise > 0:
            return p + faults.position_noise * noise_rng.standard_normal(p.shape)
        return p

    positions = [states[:, :2].copy()]
    headings = [_heading(states, model)]
    velocity = np.zeros((n, 2))
    plans, outliers = [], []
    failures = 0
    control_times = dict.fromkeys(("apf", "neighbours", "orca", "polytopes", "dmpc", "filter"),
                                  0.0)
    inaccurate = filtered = recoveries = 0
    control_steps = 0
    stopped = None
    macro_steps = 0
    max_steps_total = int(np.ceil(max_time / dt - 1e-9))
    progress = _progress(cfg.progress, max_steps_total, scenario.name)

    t0 = time.perf_counter()
    guidance.start(measured(start))                                   # line 2
    t_est += time.perf_counter() - t0
    t_p += time.perf_counter() - t0
    try:
        with _interruptible():
            while stopped is None:
                if cfg.max_macro_steps is not None and macro_steps >= cfg.max_macro_steps:
                    stopped = "max_macro_steps"
                    break
                guided = guidance.step(measured(states[:, :2]), macro_steps)  # lines 4-6
                failures += guided.failures
                t_p += guided.t_plan
                t_c += guided.t_waypoints
                control_times["apf"] += guided.t_waypoints
                if guided.record is not None:
                    plans.append(guided.record)
                waypoints, apf_period = guided.waypoints, guided.period
                # lines 7-9: DMPC every controller step, the robots move
                horizon_times = dt * np.arange(1, controller.horizon + 1)
                for j in range(guided.steps):
                    refs = _reference(waypoints, apf_period, j * dt + horizon_times)
                    t0 = time.perf_counter()
                    seen = states.copy()
                    seen[:, :2] = measured(states[:, :2])
                    u, report = controller.step(seen, velocity, refs, active=moving)
                    dt_ctl = time.perf_counter() - t0
                    t_c += dt_ctl
                    for key, value in report.times.items():
                        control_times[key] += value
                    failures += report.failures
                    inaccurate += report.inaccurate
                    filtered += report.filtered
                    recoveries += report.recoveries
                    if faults.solver_failure_rate > 0:
                        injected = moving & (fail_rng.random(n) < faults.solver_failure_rate)
                        u[injected] = model.hover_input()
                        failures += int(injected.sum())
                    u[stuck] = model.hover_input()
                    new_states = np.asarray(step_all(states.T, u.T)).T
                    new_states[stuck] = states[stuck]
                    velocity = (new_states[:, :2] - states[:, :2]) / dt
                    states = new_states
                    positions.append(states[:, :2].copy())
                    headings.append(_heading(states, model))
                    control_steps += 1
                    sim_time = control_steps * dt
                    here = arrived(states[:, :2], target, reach)
                    progress.update(1)
                    progress.set_postfix_str(
                        f"k={macro_steps} t={sim_time:.1f}s arrived={int(here.sum())}/{n} "
                        f"t_p={t_p:.1f}s t_c={t_c:.1f}s", refresh=False)
                    if here.mean() >= cfg.arrival_fraction - 1e-12:
                        stopped = "arrived"
                        break
                    if control_steps >= max_steps_total:
                        stopped = "max_time"
                        break
                    if cfg.max_wall_time is not None and \
                            time.perf_counter() - wall0 > cfg.max_wall_time:
                        stopped = "max_wall_time"
                        break
                macro_steps += 1
                if stopped is not None:
                    break
                t0 = time.perf_counter()
                outliers.append(guidance.observe(measured(states[:, :2])))   # line 10
                t_est += time.perf_counter() - t0
                t_p += time.perf_counter() - t0
    except KeyboardInterrupt:
        stopped = "interrupted"
    finally:
        progress.close()

    run = RunResult(
        scenario=scenario, positions=np.array(positions), headings=np.array(headings),
        dt=dt, radius=model.radius, stopped=stopped, macro_steps=macro_steps,
        t_s=time.perf_counter() - wall0, t_p_s=t_p, t_c_s=t_c, solver_failures=failures,
        plans=plans, stuck=stuck, outliers=outliers, control_times=control_times,
        control_steps=control_steps, qp_inaccurate=inaccurate, t_est_s=t_est,
        filtered=filtered, recoveries=recoveries)
    run.metrics = run_metrics(run, setup_s=setup_s, kappa=guidance.kappa
                              if guidance.kappa is not None else kappa,
                              method=getattr(guidance, "name", "crover"))
    return run


def run_metrics(run: RunResult, *, setup_s: float = 0.0, kappa=None,
                method: str = "crover") -> dict:
    """metrics.json: INTERFACE.md section 4 plus timing shares and fault counts."""
    sc = run.scenario
    traj = trajectory_metrics(run.positions, run.dt, run.radius, sc.obstacles,
                              sc.swarm.target, sc.swarm.reach_mahalanobis)
    contact = (traj["min_dij_m"] is not None and traj["min_dij_m"] < 0) or \
        (traj["min_dio_m"] is not None and traj["min_dio_m"] < 0)
    success = run.stopped == "arrived" and not contact
    n_ctl = max(run.control_steps, 1)
    return {
        "scenario": sc.name, "method": method, "n_robots": int(sc.n_robots),
        "seed": int(sc.swarm.seed),
        "alpha": float(sc.planner.alpha),
        "kappa": float(kappa if kappa is not None else sc.planner.kappa),
        "success": bool(success), "stopped": run.stopped, "contact": bool(contact),
        "reached_fraction": traj["reached_fraction"],
        "macro_steps": int(run.macro_steps), "sim_time_s": float(run.control_steps * run.dt),
        "control_steps": int(run.control_steps),
        "t_s": float(run.t_s), "t_p_s": float(run.t_p_s), "t_c_s": float(run.t_c_s),
        "t_p_per_macro_step_s": float(run.t_p_s / max(run.macro_steps, 1)),
        "t_p_estimation_s": float(run.t_est_s),
        "components_per_macro_step": [len(p["state"]["weights"]) for p in run.plans],
        "t_c_per_control_step_s": float(run.t_c_s / n_ctl),
        "t_setup_s": float(setup_s),
        "control_time_shares": {k: float(v / max(run.t_c_s, 1e-12))
                                for k, v in run.control_times.items()},
        "D_mean_m": traj["D_mean_m"], "min_dij_m": traj["min_dij_m"],
        "min_dio_m": traj["min_dio_m"], "E_mean": traj["E_mean"],
        "solver_failures": int(run.solver_failures),
        "qp_inaccurate": int(run.qp_inaccurate),
        "filtered_moves": int(run.filtered),
        "recoveries": int(run.recoveries),
        "stuck_robots": int(run.stuck.sum()),
        "estgmm_outliers_max": int(max(run.outliers, default=0)),
        "estgmm_outliers_last": int(run.outliers[-1]) if run.outliers else 0,
        "dt": float(run.dt), "radius_m": float(run.radius),
        "robot_model": sc.swarm.robot.model,
    }


def _initial_headings(start: np.ndarray, target) -> np.ndarray:
    """Each robot faces the nearest target mean (a deterministic, sensible start)."""
    d = target.means[None, :, :] - start[:, None, :]
    nearest = np.argmin(np.sum(d * d, axis=2), axis=1)
    v = d[np.arange(len(start)), nearest]
    return np.arctan2(v[:, 1], v[:, 0])


def _heading(states: np.ndarray, model) -> np.ndarray:
    return states[:, 8] if model.name == "quadrotor" else states[:, 2]


class _NoProgress:
    def update(self, *_):
        pass

    def set_postfix_str(self, *_args, **_kw):
        pass

    def close(self):
        pass


def _progress(enabled: bool, total: int, name: str):
    if not enabled:
        return _NoProgress()
    from tqdm import tqdm

    return tqdm(total=total, desc=f"crover {name}", unit="step", file=sys.stderr,
                dynamic_ncols=True, mininterval=0.5)

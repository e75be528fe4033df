"""The closed loop of C-ROVER, Alg. 3, for any guidance (:mod:`crover_opt.guidance`).

    guidance.start(x(0))                           p_0 = EM(x(0))                 (line 2)
    per macro step k until the robots have arrived:
        guidance.step(x(k))                        OptiGMM, GMMs, APF waypoints   (lines 4-6)
        every controller step: DMPC for every robot, eq. (12), and the robots move with
            their exact model (RK4 of the nonlinear kinematics)                  (lines 7-9)
        guidance.observe(x(k + 1))                 p_{k+1} = EstGMM(...)          (line 10)

C-ROVER's guidance is :class:`crover_opt.macro.guidance.GMMGuidance`; the baselines bring
their own (:mod:`crover_opt.baselines`).  Wall time is charged to t_p (planning: the
guidance's ``t_plan``, ``start`` and ``observe``) and t_c (control: the guidance's waypoints
and the controller).

The run stops when the swarm has arrived (the fraction ``arrival_fraction`` of robots inside
the target area, INTERFACE.md section 3), at the simulated-time bound, after
``max_macro_steps``, at a wall-clock bound, or on Ctrl-C / SIGTERM; whatever stops it, the
trajectories so far are returned (``stopped`` says why) so that the caller can write a
partial run.

Faults for robustness studies (:class:`Faults`): stuck robots (their inputs are ignored),
noise on the positions the planner and controllers measure (the robots move by their true
positions, which are recorded), and injected solver failures (a robot's subproblem treated
as failed: it brakes, and it is counted).
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from ..guidance import complete_plan_record
from ..macro.guidance import GuidanceConfig, crover_guidance
from ..micro.controller import ControlConfig, SwarmController
from ..micro.dmpc import DMPCConfig
from ..micro.models import CASADI_LOCK, model_for_robot
from ..micro.warmup import warm_up
from ..provenance import provenance
from .metrics import arrived, run_metrics

__all__ = ["Faults", "LoopConfig", "RunResult", "Tally", "run_closed_loop"]

# The robots' exact motion (CasADi's map of the RK4 step) runs on this many threads (the
# machine's two cores) from this swarm size on; below it the threads cost more than they
# save.
MOTION_THREADS = 2
THREADED_MOTION_ROBOTS = 200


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

    def record(self, n: int | None = None) -> dict:
        """The faults as metrics.json records them; with the swarm size ``n``, ``stuck``
        lists every stuck robot (those given and those drawn by ``stuck_fraction``)."""
        stuck = list(self.stuck) if n is None else np.flatnonzero(self.stuck_mask(n)).tolist()
        return {"position_noise_m": float(self.position_noise),
                "stuck_fraction": float(self.stuck_fraction), "stuck": stuck,
                "solver_failure_rate": float(self.solver_failure_rate),
                "fault_seed": int(self.seed)}


@dataclass(frozen=True)
class LoopConfig:
    """Settings of the closed loop (the scenario file holds the paper's parameters)."""

    max_macro_steps: int | None = None
    max_time: float | None = None          # simulated seconds; None: the scenario's
    max_wall_time: float | None = None     # wall-clock seconds; None: unbounded
    arrival_fraction: float = 1.0          # the swarm has arrived when this share has
    control: ControlConfig | None = None   # None: default_control(scenario, faults)
    guidance: GuidanceConfig = field(default_factory=GuidanceConfig)
    faults: Faults = field(default_factory=Faults)
    progress: bool = False


@dataclass
class Tally:
    """What a run counts and times, accumulated step by step."""

    t_p: float = 0.0                   # planning wall seconds (EstGMM + OptiGMM)
    t_c: float = 0.0                   # control wall seconds (APF + DMPC)
    t_est: float = 0.0                 # the EM and EstGMM part of t_p
    last_est: float = 0.0              # the EM or EstGMM that gave the next step's state
    failures: int = 0                  # solver failures, recovered
    inaccurate: int = 0                # fast DMPC answers beyond tolerance (then filtered)
    filtered: int = 0                  # robot-steps whose move the safety filter changed
    recoveries: int = 0                # reversing manoeuvres of stuck Ackermann cars
    accel_breaks: int = 0              # robot-steps whose speed changed beyond a_max dt
    turns: int = 0                     # lone robots at rest that turned on the spot
    macro_steps: int = 0
    control_steps: int = 0
    plans: list = field(default_factory=list)      # plan.json's entry of every macro step
    outliers: list = field(default_factory=list)   # EstGMM's outliers per macro step
    control_times: dict = field(default_factory=lambda: dict.fromkeys(
        ("apf", "neighbours", "orca", "polytopes", "dmpc", "filter"), 0.0))

    @contextmanager
    def estimating(self):
        """Time a block as planning by estimation (EM, EstGMM)."""
        t0 = time.perf_counter()
        yield
        elapsed = time.perf_counter() - t0
        self.t_est += elapsed
        self.t_p += elapsed
        self.last_est = elapsed

    def add_guided(self, guided, dt: float) -> None:
        self.failures += guided.failures
        self.t_p += guided.t_plan
        self.t_c += guided.t_waypoints
        self.control_times["apf"] += guided.t_waypoints
        self.plans.append({**complete_plan_record(guided, self.macro_steps, dt),
                           "sim_time_s": self.control_steps * dt,
                           "control_step": self.control_steps,
                           "estimation_time_s": self.last_est})

    def add_control(self, report, seconds: float) -> None:
        self.t_c += seconds
        for key, value in report.times.items():
            self.control_times[key] += value
        self.failures += report.failures
        self.inaccurate += report.inaccurate
        self.filtered += report.filtered
        self.recoveries += report.recoveries
        self.accel_breaks += report.accel_breaks
        self.turns += report.turns


@dataclass
class RunResult:
    """A run, complete or partial."""

    scenario: object
    positions: np.ndarray              # (T + 1, N, 2) true centres at every controller step
    headings: np.ndarray               # (T + 1, N)
    dt: float
    radius: float
    stopped: str
    t_s: float
    t_setup_s: float
    tally: Tally
    stuck: np.ndarray                  # (N,) bool
    method: str = "crover"
    kappa: float | None = None
    faults: Faults = field(default_factory=Faults)
    controller: str = "fast"                      # the DMPC that ran: "fast" or "exact"
    controller_compiled: bool | None = None       # the exact DMPC compiled to C (or not)
    metrics: dict = field(default_factory=dict)
    files: dict = field(default_factory=dict)     # the files written, by name

    @property
    def success(self) -> bool:
        return bool(self.metrics.get("success", False))

    @property
    def plans(self) -> list:
        return self.tally.plans

    @property
    def macro_steps(self) -> int:
        return self.tally.macro_steps

    @property
    def control_steps(self) -> int:
        return self.tally.control_steps


class SimulatedSwarm:
    """The robots' true states, what the controllers measure of them, and their motion."""

    def __init__(self, start: np.ndarray, target, model, faults: Faults) -> None:
        """``start`` ``(N, 2)`` positions; every robot first faces the nearest component of
        the ``target`` mixture."""
        self.model, self.faults = model, faults
        n = len(start)
        self.stuck = faults.stuck_mask(n)
        self.moving = ~self.stuck
        self._noise_rng = np.random.default_rng(faults.seed + 1)
        self._fail_rng = np.random.default_rng(faults.seed + 2)
        heading0 = _initial_headings(start, target)
        self.states = np.array([model.initial_state(p, h)
                                for p, h in zip(start, heading0, strict=True)])
        self._step_all = None     # the model's compiled closed form (RobotModel.step_many)
        if not model.capabilities.closed_form_rollout:
            with CASADI_LOCK:
                self._step_all = (model.step.map(n, "thread", MOTION_THREADS)
                                  if n >= THREADED_MOTION_ROBOTS else model.step.map(n))
        self.velocity = np.zeros((n, 2))
        self.positions = [self.states[:, :2].copy()]
        self.headings = [model.heading(self.states)]

    def measured(self, points=None) -> np.ndarray:
        """Positions as the robots' localisation reports them (``points``: the true ones)."""
        p = self.states[:, :2] if points is None else points
        if self.faults.position_noise > 0:
            return p + self.faults.position_noise * self._noise_rng.standard_normal(p.shape)
        return p

    def measured_states(self) -> np.ndarray:
        seen = self.states.copy()
        seen[:, :2] = self.measured()
        return seen

    def inject_failures(self, u: np.ndarray) -> int:
        """Injected solver failures and stuck robots: their inputs replaced by rest."""
        injected = 0
        if self.faults.solver_failure_rate > 0:
            hit = self.moving & (self._fail_rng.random(len(u)) < self.faults.solver_failure_rate)
            u[hit] = self.model.hover_input()
            injected = int(hit.sum())
        u[self.stuck] = self.model.hover_input()
        return injected

    def advance(self, u: np.ndarray) -> None:
        """One controller step of the exact model for every robot."""
        new_states = self.model.step_many(self.states, u, self._step_all)
        new_states[self.stuck] = self.states[self.stuck]
        self.velocity = (new_states[:, :2] - self.states[:, :2]) / self.model.dt
        self.states = new_states
        self.positions.append(new_states[:, :2].copy())
        self.headings.append(self.model.heading(new_states))


def default_control(scenario, faults: Faults, solver: str | None = None) -> ControlConfig:
    """The controller's settings for ``scenario``: its DMPC (or ``solver``) and horizon,
    told the larger of the scenario's localisation error and the injected one (noise that
    is injected is also told to the controller, whose margins grow with it)."""
    told = max(float(scenario.controller.position_noise), float(faults.position_noise))
    return ControlConfig(solver=solver or scenario.controller.dmpc, position_noise=told,
                         dmpc=DMPCConfig(horizon=scenario.controller.horizon))


def run_closed_loop(scenario, config: LoopConfig | None = None, *, guidance=None,
                    model=None) -> RunResult:
    """Alg. 3 on ``scenario`` with ``guidance`` (default C-ROVER's); the (possibly partial)
    run with its metrics."""
    cfg, wall0 = config or LoopConfig(), time.perf_counter()
    model = model or model_for_robot(scenario.swarm.robot, dt=scenario.controller.dt)
    import sklearn.mixture  # noqa: F401  (EM's import is set-up, not planning time)

    origin = provenance()   # the code as it is when the run starts, not when it ends

    guidance = guidance or crover_guidance(scenario, model, cfg)                 # line 1
    control = guidance.control or cfg.control or default_control(scenario, cfg.faults)
    controller = SwarmController(model, scenario.n_robots, guidance.obstacles, config=control,
                                 workspace=scenario.workspace.bounds)
    if controller.solver == "fast":   # compiled kernels: set-up time, never t_c
        warm_up(model, progress=cfg.progress)
    swarm = SimulatedSwarm(scenario.start_positions, scenario.swarm.target, model, cfg.faults)
    tally, dt = Tally(), model.dt
    setup_s = time.perf_counter() - wall0
    horizon_times = dt * np.arange(1, controller.horizon + 1)
    with tally.estimating():
        guidance.start(swarm.measured(scenario.start_positions))                 # line 2
    stopped = None
    with _progress(cfg.progress, scenario.n_robots, scenario.name) as bar:
        try:
            with _interruptible() as interrupted:
                while stopped is None:
                    if cfg.max_macro_steps is not None and \
                            tally.macro_steps >= cfg.max_macro_steps:
                        stopped = "max_macro_steps"
                        break
                    if interrupted.is_set():
                        stopped = "interrupted"
                        break
                    guided = guidance.step(swarm.measured(), tally.macro_steps)  # lines 4-6
                    tally.add_guided(guided, dt)
                    for j in range(guided.steps):                               # lines 7-9
                        refs = _reference(guided.waypoints, guided.period,
                                          j * dt + horizon_times)
                        t0 = time.perf_counter()
                        u, report = controller.step(swarm.measured_states(), swarm.velocity,
                                                    refs, active=swarm.moving)
                        tally.add_control(report, time.perf_counter() - t0)
                        tally.failures += swarm.inject_failures(u)
                        swarm.advance(u)
                        tally.control_steps += 1
                        stopped = ("interrupted" if interrupted.is_set() else
                                   _stop_reason(cfg, scenario.swarm, swarm, tally, wall0, bar))
                        if stopped is not None:
                            break
                    tally.macro_steps += 1
                    if stopped is None:
                        with tally.estimating():                                # line 10
                            tally.outliers.append(guidance.observe(swarm.measured()))
        except KeyboardInterrupt:
            stopped = "interrupted"
    run = RunResult(scenario=scenario, positions=np.array(swarm.positions),
                    headings=np.array(swarm.headings), dt=dt, radius=model.radius,
                    stopped=stopped, t_s=time.perf_counter() - wall0, t_setup_s=setup_s,
                    tally=tally, stuck=swarm.stuck, method=guidance.name,
                    kappa=guidance.kappa, faults=cfg.faults, controller=controller.solver,
                    controller_compiled=controller.exact_compiled)
    run.metrics = run_metrics(run, origin)
    return run


def _stop_reason(cfg: LoopConfig, sw, swarm: SimulatedSwarm, tally: Tally, wall0: float,
                 bar) -> str | None:
    """Why the run stops after this control step, or None (and the progress bar moves);
    ``sw`` is the scenario's :class:`~crover_opt.scenario.SwarmConfig`."""
    here = arrived(swarm.states[:, :2], sw.target, sw.reach_mahalanobis)
    sim_time = tally.control_steps * swarm.model.dt
    bar.show(int(here.sum()), tally, sim_time)
    max_time = cfg.max_time if cfg.max_time is not None else sw.max_time
    if here.mean() >= cfg.arrival_fraction - 1e-12:
        return "arrived"
    if tally.control_steps >= int(np.ceil(max_time / swarm.model.dt - 1e-9)):
        return "max_time"
    if cfg.max_wall_time is not None and time.perf_counter() - wall0 > cfg.max_wall_time:
        return "max_wall_time"
    return None


@contextmanager
def _interruptible():
    """SIGINT (Ctrl-C) and SIGTERM while the loop runs: a flag, which the loop reads after
    every control step and before every macro plan; a second signal raises KeyboardInterrupt.

    The default KeyboardInterrupt is raised wherever the main thread happens to be: inside
    a compiled kernel it became ``SystemError: CPUDispatcher(<function _unicycle_rollout>)
    returned a result with an exception set`` (an internal error, exit 1), and in a
    finaliser Python prints it and drops it, so the run went on to exit 0.  Off the main
    thread (a sweep's worker) no handler can be set and signals keep their defaults.
    """
    interrupted = threading.Event()

    def handler(signum, frame):  # pragma: no cover - exercised by the CLI test
        if interrupted.is_set():
            raise KeyboardInterrupt
        interrupted.set()

    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, handler)
    try:
        yield interrupted
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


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


def _initial_headings(start: np.ndarray, target) -> np.ndarray:
    """Each robot faces the nearest target mean (a deterministic, sensible start)."""
    d = target.means[None, :, :] - start[:, None, :]
    nearest = np.argmin(np.sum(d * d, axis=2), axis=1)
    v = d[np.arange(len(start)), nearest]
    return np.arctan2(v[:, 1], v[:, 0])


class _Progress:
    """The run's progress bar: robots arrived out of the swarm, with simulated time."""

    # Seconds between redraws.  The bar is redrawn on a clock, not by tqdm's count-based
    # ``update``: while no robot arrives the count stands still, and tqdm's adaptive
    # ``miniters`` then froze the bar for minutes (a 10,000-robot run showed nothing new
    # for 8 minutes).
    REDRAW_S = 0.5

    def __init__(self, enabled: bool, n_robots: int, name: str) -> None:
        self._bar = None
        self._drawn = float("-inf")
        if enabled:
            from tqdm import tqdm

            self._bar = tqdm(total=n_robots, desc=f"crover {name}",
                             unit="robot", file=sys.stderr, dynamic_ncols=True,
                             mininterval=0.5)

    def show(self, n_arrived: int, tally: Tally, sim_time: float) -> None:
        if self._bar is None:
            return
        now = time.monotonic()
        if now - self._drawn < self.REDRAW_S and n_arrived == self._bar.n:
            return
        self._drawn = now
        self._bar.n = n_arrived
        self._bar.set_postfix_str(
            f"macro step {tally.macro_steps}, {sim_time:.1f} s simulated, "
            f"t_p {tally.t_p:.1f} s, t_c {tally.t_c:.1f} s", refresh=False)
        self._bar.refresh()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


@contextmanager
def _progress(enabled: bool, n_robots: int, name: str):
    bar = _Progress(enabled, n_robots, name)
    try:
        yield bar
    finally:
        bar.close()

"""One control step for the whole swarm (section IV-C.2): neighbours, ORCA, polytopes, DMPC.

:class:`SwarmController` owns the per-robot DMPCs of a swarm and turns the robots' states,
planar velocities and waypoint references into the inputs to apply now:

1. neighbour search (k-d tree, at most ``max_neighbours`` per robot);
2. ORCA half-planes of every (robot, neighbour) pair (``micro/orca.py``), on the first move;
3. obstacle-free polytopes around each robot (``micro/polytopes.py``), at every predicted step;
4. the DMPC of eq. (12): ``fast`` (one batched linearised QP for all robots,
   ``micro/fast_dmpc.py``) or ``exact`` (one compiled Ipopt NLP per robot, ``micro/dmpc.py``);
5. for differential drive, the exact first move checked against the rows
   (``micro/safety.py``): the speed is clipped into the rows' interval.

Both collision constraints use the radius inflated by ``safety_margin`` (a fraction of the
radius): the QP predicts the first move with the linearised model, the robots move with the
exact one, and the margin absorbs the difference.  A robot whose subproblem fails (rows
that admit no move, an Ipopt failure) takes the least-violating or braking move and is
counted in :attr:`StepReport.failures` (``solver_failures`` of metrics.json).

Localisation noise (``ControlConfig.position_noise``, sigma per axis): the measured
positions are the true ones plus Gaussian errors, so each collision row is tightened by
the quantile of the error it is exposed to (:func:`noise_margins`, chance-constrained
buffered Voronoi cells): an obstacle row by ``z sigma`` (``n . e_i ~ N(0, sigma^2)``), a
pair's distance by ``z sqrt(2) sigma`` (``n . (e_i - e_j) ~ N(0, 2 sigma^2)``, half of it
given up by each robot), with ``z`` the quantile of :data:`NOISE_ROW_PROBABILITY`.  The
derivation is in docs/design-notes.md ("Localisation noise (micro/)").
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from statistics import NormalDist

import numpy as np
from scipy.spatial import cKDTree

from .dmpc import DMPCConfig, ExactDMPC
from .fast_dmpc import FastDMPC
from .models import RobotModel
from .orca import neighbour_pairs, orca_half_planes, pairs_within
from .polytopes import joined, obstacle_half_planes, workspace_half_planes
from .safety import (
    filter_by_braking,
    filter_by_speed_scaling,
    filter_first_move,
    stopping_distance,
    voronoi_rows,
)

__all__ = ["ControlConfig", "StepReport", "SwarmController", "NOISE_ROW_PROBABILITY",
           "noise_margins"]

# Probability, per collision row and control step, that the row holds on the TRUE
# positions although it was built from measured ones (the chance constraint of the
# noise margins).  Reason: a 250-robot run of 3000 control steps has of the order of 1e5
# binding rows (a robot has one or two binding rows in a crowd and none in the open); at
# 1 - 1e-4 a run expects about 10 breaches of the inflated radius, each of which still
# has the 10 % radius margin (safety_margin) before a contact.  Measured with it:
# scenario2, 250 robots, sigma 2 and 5 cm, and the labs at 1 cm (results/noise/table.md).
NOISE_ROW_PROBABILITY = 0.9999

# The right-hand rule of deadlocks (ControlConfig.detour_angle).  pi/2: a blocked robot's
# reference points along the boundary of its cell (tangential in a ring-shaped jam).
# Measured on the 100-robot antipodal exchange (tests/unit/test_controller.py): without
# it 37 % arrive and the ring around the centre stands still from 30 s on.
DETOUR_ANGLE = np.pi / 2
# Seconds of standing still before a robot counts as blocked: longer than a turn on the
# spot (pi / omega_max = 1.05 s for the paper's robot) so that robots turning to leave
# are not taken for blocked ones.
BLOCKED_AFTER = 1.5
# Seconds a blocked robot keeps right: a few top-speed moves of its own length.
DETOUR_FOR = 2.0
# A robot moving slower than this share of v_max "stands still" (the Ackermann recovery's
# threshold, 0.2, too).
STILL_SPEED = 0.2
# Turning on the spot (ControlConfig.turn_on_the_spot): a lone robot at rest turns when
# the direction to its reference is more than AXIS_OFF (rad) off its heading axis, and
# stops turning within AXIS_ALIGNED of it.  0.1 rad: at that angle the move along the
# axis still takes it 99.5 % of the way toward the reference (cos 0.1).
AXIS_OFF = 0.1
AXIS_ALIGNED = 0.02


def noise_margins(sigma: float, probability: float = NOISE_ROW_PROBABILITY
                  ) -> tuple[float, float]:
    """The margins ``(pair, obstacle)`` (m) that Gaussian localisation errors of standard
    deviation ``sigma`` per axis exceed with probability ``1 - probability`` per row.

    A row ``n . p <= b`` built from a measured position ``p + e`` holds on the true one
    when ``n . e`` stays below the margin; ``n . e ~ N(0, sigma^2)`` for a unit ``n``, so
    the obstacle margin is ``z sigma``, ``z = Phi^-1(probability)`` (one-sided).  A pair's
    buffered-Voronoi rows see the relative error ``n . (e_i - e_j) ~ N(0, 2 sigma^2)``
    (independent errors of the two robots): the pair's distance keeps ``z sqrt(2) sigma``.
    """
    if not sigma >= 0:
        raise ValueError(f"position_noise must be >= 0, got {sigma}")
    if not 0.5 <= probability < 1:
        raise ValueError(f"probability must be in [0.5, 1), got {probability}")
    if sigma == 0:
        return 0.0, 0.0
    z = NormalDist().inv_cdf(probability)
    return z * np.sqrt(2.0) * sigma, z * sigma


@dataclass(frozen=True)
class ControlConfig:
    solver: str = "auto"            # "fast", "exact", or "auto" (fast where it exists)
    orca_tau: float = 2.0           # ORCA time horizon, seconds
    max_neighbours: int = 10        # RVO2's maxNeighbors
    safety_margin: float = 0.1      # radius inflation of both collision constraints (fraction)
    # Standard deviation (m, per axis) of the localisation error of the measured positions:
    # the collision rows keep the margins of :func:`noise_margins` on top of the radius.
    position_noise: float = 0.0
    dmpc: DMPCConfig = field(default_factory=DMPCConfig)
    # Ackermann recovery: a car that has barely moved for ``stuck_after`` seconds while its
    # reference is ahead backs up for ``reverse_for`` seconds, wheels turned so that its nose
    # swings toward the reference (the move still passes the safety filter).
    recovery: bool = True
    stuck_after: float = 3.0
    reverse_for: float = 2.5
    # C-ROVER keeps its collision rows hard: buffered-Voronoi rows and the first-move filter
    # (micro/safety.py).  ``hard_safety=False`` drops both and, with
    # ``soft_collision_weight``, turns the QP's ORCA and obstacle rows into penalties (the
    # PC baseline: soft collision constraints, so robots may touch).
    hard_safety: bool = True
    soft_collision_weight: float | None = None
    # Differential drive: keep room to stop within a_max on the robot's side of the gap to
    # every neighbour too, not only before walls (``braking_pairs`` of
    # micro.safety.filter_first_move), where the a_max window allows it.  Without it a
    # robot in a crowd drives at full speed up to a neighbour's row and then has to drop
    # its speed beyond a_max dt (scenario1, 1000 robots: 0.27 % of robot-steps).
    pair_braking_room: bool = True
    # Deadlocks (a crowd whose members push at each other and stand still, each kept by
    # its hard rows): a robot that has stood still for ``blocked_after`` seconds while its
    # reference is ahead and a neighbour is in contact range keeps to the right for
    # ``detour_for`` seconds: its references are turned ``detour_angle`` to the right about
    # its position (a consistent passing side: every robot of a jam turns the same way, so
    # the jam rotates like a roundabout instead of pressing).  None disables it.
    detour_angle: float | None = DETOUR_ANGLE
    blocked_after: float = BLOCKED_AFTER
    detour_for: float = DETOUR_FOR
    # A robot at rest whose reference lies off its heading axis is a fixed point of the
    # DMPC: at zero speed the predicted positions do not depend on the turn rate (x' = v
    # cos(theta), y' = v sin(theta)), so the linearised QP's best answer is to stay, and
    # its next nominal is again the rest.  Measured (scenario2, 250 robots, alpha 0.3,
    # seed 1): one robot stood 0.01 m from a wall, facing along it, from 178 s to the
    # 600 s bound while its path led away from the wall (backing along its axis would have
    # brought it closer).  With ``turn_on_the_spot`` a robot that can (differential
    # drive) and has stood still for ``blocked_after`` seconds with no neighbour in
    # contact range (the keep-right rule's case) and its horizon's last reference more
    # than AXIS_OFF off its heading axis turns on the spot toward it (forward or backward,
    # the smaller turn) until it is within AXIS_ALIGNED, for at most ``detour_for``
    # seconds.  Its position does not change, so every hard row is kept.
    turn_on_the_spot: bool = True


@dataclass
class StepReport:
    """What one control step cost and how many subproblems failed."""

    failures: int = 0          # robots whose rows admitted no move (least violation taken)
    inaccurate: int = 0        # fast DMPC answers beyond the residual tolerance (filtered)
    filtered: int = 0          # speeds the first-move filter changed
    recoveries: int = 0        # Ackermann cars that started a reversing manoeuvre
    hessian_fallbacks: int = 0  # exact DMPC: Gauss-Newton solves re-solved exactly
    accel_breaks: int = 0      # speeds changed by more than a_max dt (safety came first)
    turns: int = 0             # lone robots at rest that started turning on the spot
    times: dict = field(default_factory=lambda: dict.fromkeys(
        ("neighbours", "orca", "polytopes", "dmpc", "filter"), 0.0))


class SwarmController:
    """The microscopic controller of ``n_robots`` robots of one model.

    ``obstacles`` are convex polygons; ``workspace`` the box (xmin, xmax, ymin, ymax) the
    robots must stay in (None: unbounded), whose edges give position rows as the
    obstacles do (:func:`~crover_opt.micro.polytopes.workspace_half_planes`).
    """

    def __init__(self, model: RobotModel, n_robots: int, obstacles, *,
                 config: ControlConfig | None = None, workspace=None) -> None:
        cfg = config or ControlConfig()
        solver = "fast" if cfg.solver == "auto" else cfg.solver
        if solver not in ("fast", "exact"):
            raise ValueError(f"solver must be 'fast', 'exact' or 'auto', got {cfg.solver!r}")
        self.model, self.cfg, self.solver = model, cfg, solver
        self.n_robots = n_robots
        self.obstacles = tuple(obstacles)
        self.workspace = None if workspace is None else tuple(float(v) for v in workspace)
        self.safe_radius = model.radius * (1 + cfg.safety_margin)
        # Localisation noise: a pair's distance keeps pair_margin more, an obstacle row
        # obstacle_margin more (the obstacle rows are those of a larger radius).
        self.pair_margin, self.obstacle_margin = noise_margins(cfg.position_noise)
        self.obstacle_radius = self.safe_radius + self.obstacle_margin
        # ORCA plans with the same buffered radius as the Voronoi rows (half the pair's
        # margin per robot), so that the plan and the hard rows agree.
        self.orca_radius = self.safe_radius + self.pair_margin / 2
        horizon = cfg.dmpc.horizon
        # Obstacles farther than a horizon's travel cannot be reached in this solve.
        self.obstacle_reach = model.v_max * model.dt * horizon + 2 * self.obstacle_radius
        self.neighbour_reach = 2 * self.orca_radius + 2 * model.v_max * cfg.orca_tau
        # Pairs that can touch within one move (the filter's buffered-Voronoi rows).
        self.contact_reach = 2 * self.orca_radius + 2.5 * model.v_max * model.dt
        # Pairs whose robots could meet within a move and the stopping distance each.
        # (no a_max: no stopping distance, only the move)
        stop = (float(stopping_distance(model.v_max, model.speed_step, model.dt))
                if np.isfinite(model.speed_step) else 0.0)
        self.braking_reach = max(self.contact_reach,
                                 2 * self.orca_radius + 2 * (model.v_max * model.dt + stop))
        if solver == "fast":
            # No braking inside: for differential drive the first-move filter below makes
            # every answer safe; for the others the answer violating its rows least is
            # better than a "brake" (a quadrotor holding hover thrust keeps its tilt).
            self._fast = FastDMPC(model, n_robots, cfg.dmpc, brake_residual=np.inf,
                                  soft_collision_weight=cfg.soft_collision_weight)
        else:
            self._exact = [ExactDMPC(model, cfg.dmpc) for _ in range(n_robots)]
        self._still = np.zeros(n_robots)         # seconds each car has barely moved
        self._blocked = np.zeros(n_robots)       # seconds each robot has stood blocked
        self._detour = np.zeros(n_robots)        # seconds of keeping right left
        self._alone_still = np.zeros(n_robots)   # seconds each robot has stood still alone
        self._turn = np.zeros(n_robots)          # seconds of turning on the spot left
        self._reverse = np.zeros(n_robots)       # seconds of reversing left
        self._last_p: np.ndarray | None = None
        self._speed = np.zeros(n_robots)         # the forward speeds applied last step

    @property
    def horizon(self) -> int:
        return self.cfg.dmpc.horizon

    @property
    def exact_compiled(self) -> bool | None:
        """Whether the exact DMPC's functions run compiled (micro/codegen.py); None for
        the fast DMPC."""
        if self.solver != "exact":
            return None
        from .dmpc import _OptiCall

        return all(isinstance(ctl._fn, _OptiCall) for ctl in self._exact)

    def step(self, states, velocities, references, *, active=None) -> tuple[np.ndarray,
                                                                          StepReport]:
        """The inputs ``(R, n_u)`` for this control step.

        Parameters
        ----------
        states : (R, n_x) current states
        velocities : (R, 2) current planar velocities (for ORCA), m/s
        references : (R, N, 2) waypoints for the predicted positions 1..N
        active : optional (R,) bool, robots that take part (the others are still seen by
            their neighbours as robots standing still)
        """
        report = StepReport()
        x = np.asarray(states, dtype=float)
        p = x[:, :2]
        t0 = time.perf_counter()
        tree = cKDTree(p)               # one k-d tree serves every neighbour search
        pairs = neighbour_pairs(p, self.neighbour_reach, self.cfg.max_neighbours, tree=tree)
        caps = self.model.capabilities
        # The braking pairs (room to stop before a neighbour, exact filter) hold the close
        # ones: one search at the larger reach, the close pairs kept by distance.
        braking = None
        if (self.cfg.hard_safety and caps.first_move_filter == "exact"
                and self.cfg.pair_braking_room and np.isfinite(self.model.speed_step)):
            braking = neighbour_pairs(p, self.braking_reach, tree=tree)
            close = pairs_within(p, braking, self.contact_reach)
        else:
            close = neighbour_pairs(p, self.contact_reach, tree=tree)
        if self.cfg.detour_angle is not None and self.cfg.hard_safety:
            references = self._keep_right(p, velocities, references, close, active)
        t1 = time.perf_counter()
        planes = orca_half_planes(p, velocities, self.orca_radius, tau=self.cfg.orca_tau,
                                  dt=self.model.dt, pairs=pairs)
        t2 = time.perf_counter()
        walls = obstacle_half_planes(p, self.obstacle_radius, self.obstacles,
                                     self.obstacle_reach)
        if self.workspace is not None:
            walls = joined(walls, workspace_half_planes(p, self.obstacle_radius,
                                                        self.workspace, self.obstacle_reach))
        n_walls = len(walls.owner)          # the polytope rows (Voronoi rows may follow)
        t3 = time.perf_counter()
        if caps.voronoi_rows_in_qp and self.cfg.hard_safety:
            # Buffered-Voronoi rows (see micro/safety.py) join the polytope rows: each
            # robot plans inside its half of the gap to every close neighbour, which keeps
            # robots of any model apart when all of them keep it.  (Differential-drive
            # robots get them exactly, in the first-move filter below.)
            walls = _with_voronoi_rows(walls, p, close, self.safe_radius, self.pair_margin)
        if self.solver == "fast":
            sol = self._fast.solve(x, references, orca=(planes.owner, planes.normal,
                                                        planes.offset),
                                   obstacles=(walls.owner, walls.normal, walls.offset))
            u = sol.u
            failed = np.zeros(len(x), dtype=bool)
            report.inaccurate = int(np.sum(sol.primal_residual > 1e-2))
        else:
            u = np.empty((len(x), self.model.n_u))
            failed = np.zeros(len(x), dtype=bool)
            si = caps.speed_input_index
            for i, ctl in enumerate(self._exact):
                if active is not None and not active[i]:
                    u[i] = self.model.hover_input()
                    continue
                sol = ctl.solve(x[i], references[i],
                                orca=_rows(planes, i, np.zeros(2), self.cfg.dmpc.max_orca),
                                obstacles=_rows(walls, i, p[i], self.cfg.dmpc.max_obstacles))
                u[i] = sol.u
                report.hessian_fallbacks += sol.fallback
                # A failed solve or a row the robot cannot keep: brake (the safe action).
                if not np.isfinite(sol.slack) or (sol.slack > 1e-3 and self.cfg.hard_safety):
                    u[i] = self._brake(i, x[i], sol)
                    failed[i] = True
                if si is not None:
                    # a_max on the move applied now, from the speed applied last step, as
                    # the fast DMPC does: the DMPC's own row starts from its last answer
                    # (not the filtered or reversing speed) and holds to Ipopt's tolerance
                    u[i, si] = self.model.within_speed_step(u[i, si], self._speed[i])
        if self.cfg.turn_on_the_spot and caps.turns_on_the_spot and self.cfg.hard_safety:
            report.turns = self._turn_on_the_spot(x, u, velocities, references, close,
                                                  active)
        t4 = time.perf_counter()
        if not self.cfg.hard_safety:
            pass
        elif caps.first_move_filter == "exact":
            u, changed, empty = filter_first_move(
                x, u, self.model, radius=self.safe_radius,
                orca=(planes.owner, planes.normal, planes.offset),
                obstacles=(walls.owner, walls.normal, walls.offset), pairs=close,
                pair_margin=self.pair_margin, previous=self._speed,
                speed_step=self.model.speed_step, braking_pairs=braking)
            failed |= empty
            report.filtered = int(changed.sum())
        elif caps.first_move_filter == "braking":
            u, changed, empty = filter_by_braking(
                x, u, self.model, radius=self.safe_radius,
                obstacles=(walls.owner[:n_walls], walls.normal[:n_walls],
                           walls.offset[:n_walls]), pairs=close,
                pair_margin=self.pair_margin, altitude_band=self.cfg.dmpc.altitude_band)
            failed |= empty
            report.filtered = int(changed.sum())
            # The next plan starts from the applied input.
            if self.solver == "fast":
                self._fast.u_prev[:] = u
            else:
                for ctl, applied in zip(self._exact, u, strict=True):
                    ctl.applied(applied)
        elif caps.first_move_filter == "speed_scaling":
            if self.cfg.recovery and caps.recovery:
                report.recoveries = self._recover(x, u, references, active)
            u, changed, empty = filter_by_speed_scaling(
                x, u, self.model, radius=self.safe_radius,
                obstacles=(walls.owner[:n_walls], walls.normal[:n_walls],
                           walls.offset[:n_walls]), pairs=close,
                pair_margin=self.pair_margin, previous=self._speed,
                speed_step=self.model.speed_step)
            failed |= empty
            report.filtered = int(changed.sum())
        si = caps.speed_input_index
        if si is not None:
            step = self.model.speed_step
            report.accel_breaks = int(np.sum(np.abs(u[:, si] - self._speed) > step + 1e-9))
            self._speed = u[:, si].copy()
            if self.solver == "fast":    # the QP's rate rows start from the applied speed
                self._fast.u_prev[:, si] = self._speed
        if active is not None:
            failed &= np.asarray(active, dtype=bool)
        report.failures = int(failed.sum())
        t5 = time.perf_counter()
        report.times.update(neighbours=t1 - t0, orca=t2 - t1, polytopes=t3 - t2, dmpc=t4 - t3,
                            filter=t5 - t4)
        return u, report


    def _brake(self, i: int, state, sol) -> np.ndarray:
        """The exact DMPC's answer replaced after a failed solve or a row it cannot keep.

        A robot that stands still at its hover input (differential drive, Ackermann) brakes
        toward it: its forward speed falls by at most ``a_max dt`` per step where the robot
        file bounds the acceleration (hover at once took agv_lab's cars from 0.1 m/s to rest
        in one step, twice a_max dt, 23 times in 8 macro steps), with the other inputs at
        hover; the first-move filter then takes the share of that speed the hard rows allow.
        A quadrotor at hover thrust keeps its tilt and accelerates (measured on
        uav_lab, exact DMPC: hover inputs took robots from 0.15 to 0.8 m/s in three steps
        and into contact), so there the least-violating answer (a row it cannot keep) or
        the braking law (a failed solve) goes to the braking filter, which takes the least
        blend toward the brake that keeps the hard rows, as for the fast DMPC.
        """
        if self.model.capabilities.first_move_filter != "braking" or not self.cfg.hard_safety:
            u = self.model.hover_input().copy()
            si, step = self.model.capabilities.speed_input_index, self.model.speed_step
            if si is not None and np.isfinite(step):
                previous = self._speed[i]
                u[si] = np.sign(previous) * max(abs(previous) - step, 0.0)
            return u
        if np.isfinite(sol.slack):
            return sol.u
        return self.model.braking_input(state)[0]

    def _keep_right(self, p, velocities, references, close, active):
        """The right-hand rule of deadlocks (``ControlConfig.detour_angle``): the references
        of robots that stand blocked are turned to the right about their positions.

        Blocked: slower than ``STILL_SPEED v_max`` (the true planar velocity, not the
        measured positions, which may be noisy) while the horizon's last reference is more
        than a radius away and some neighbour is within contact range, for
        ``blocked_after`` seconds in a row.  (The last reference, not the first: every
        macro step's waypoints start at the robot, so the first is under a radius away at
        each plan.  On narrow_passages a plan comes every 1.4 s, under ``blocked_after``,
        and the rule never fired: 48 robots stood jammed at a passage mouth from 40 s to
        the 300 s bound.)  Returns the references (a copy where changed).
        """
        cfg, dt = self.cfg, self.model.dt
        speed = np.linalg.norm(np.asarray(velocities, dtype=float), axis=1)
        wants = np.linalg.norm(references[:, -1] - p, axis=1) > self.model.radius
        crowded = np.zeros(len(p), dtype=bool)
        crowded[close[0]] = True
        if active is not None:
            wants &= np.asarray(active, dtype=bool)
        still = (speed < STILL_SPEED * self.model.v_max) & wants & crowded
        self._blocked = np.where(still & (self._detour <= 0), self._blocked + dt, 0.0)
        start = self._blocked >= cfg.blocked_after
        self._detour[start] = cfg.detour_for
        self._blocked[start] = 0.0
        turning = self._detour > 0
        if not np.any(turning):
            return references
        self._detour[turning] -= dt
        c, s = np.cos(-cfg.detour_angle), np.sin(-cfg.detour_angle)
        rot = np.array([[c, -s], [s, c]])
        refs = np.array(references, dtype=float)
        rel = refs[turning] - p[turning, None]
        refs[turning] = p[turning, None] + rel @ rot.T
        return refs

    def _turn_on_the_spot(self, x, u, velocities, references, close, active) -> int:
        """Lone robots at rest turn toward their reference (``ControlConfig.
        turn_on_the_spot``), in place on ``u``: zero forward speed (reached within
        ``a_max``) and the turn rate that brings the heading axis onto the direction of
        the horizon's last reference.  Returns the number of robots that start turning.
        """
        cfg, m, dt = self.cfg, self.model, self.model.dt
        p = x[:, :2]
        to_ref = references[:, -1] - p
        axis_error = _axis_error(np.arctan2(to_ref[:, 1], to_ref[:, 0]), m.heading(x))
        speed = np.linalg.norm(np.asarray(velocities, dtype=float), axis=1)
        wants = np.linalg.norm(to_ref, axis=1) > m.radius
        if active is not None:
            wants &= np.asarray(active, dtype=bool)
        alone = np.ones(len(p), dtype=bool)
        alone[close[0]] = False
        still = (speed < STILL_SPEED * m.v_max) & wants & alone & (self._turn <= 0) \
            & (np.abs(axis_error) > AXIS_OFF)
        self._alone_still = np.where(still, self._alone_still + dt, 0.0)
        start = self._alone_still >= cfg.blocked_after
        self._turn[start] = cfg.detour_for
        self._alone_still[start] = 0.0
        self._turn[(self._turn > 0) & ((np.abs(axis_error) <= AXIS_ALIGNED) | ~wants)] = 0.0
        turning = self._turn > 0
        if np.any(turning):
            si = m.capabilities.speed_input_index
            omega_max = m.input_upper[1]
            u[turning, si] = m.within_speed_step(np.zeros(int(turning.sum())),
                                                 self._speed[turning])
            u[turning, 1] = np.clip(axis_error[turning] / dt, -omega_max, omega_max)
            self._turn[turning] -= dt
            # the next solve's rate terms start from the turn applied, not the QP's rest
            if self.solver == "fast":
                self._fast.u_prev[turning] = u[turning]
            else:
                for i in np.nonzero(turning)[0]:
                    self._exact[i].applied(u[i])
        return int(start.sum())

    def _recover(self, x, u, references, active) -> int:
        """Ackermann cars stuck in front of a wall or a corner back up (in place, on ``u``).

        A car is stuck when it moved less than 20 % of a top-speed step while its first
        reference point is more than a radius away, for ``stuck_after`` seconds in a row.
        It then reverses at 60 % of the top speed for ``reverse_for`` seconds, steering
        toward ``-sign(e) * steering_max`` where ``e`` is the heading error to the reference
        (backing up with the wheels turned away swings the nose toward it).  Returns the
        number of cars that start reversing now.
        """
        m, dt = self.model, self.model.dt
        p = x[:, :2]
        if self._last_p is None:
            self._last_p = p.copy()
        moved = np.linalg.norm(p - self._last_p, axis=1)
        self._last_p = p.copy()
        ahead = references[:, 0] - p
        wants = np.linalg.norm(ahead, axis=1) > m.radius
        if active is not None:
            wants &= np.asarray(active, dtype=bool)
        barely = (moved < 0.2 * m.v_max * dt) & wants & (self._reverse <= 0)
        self._still = np.where(barely, self._still + dt, 0.0)
        start = self._still >= self.cfg.stuck_after
        self._reverse[start] = self.cfg.reverse_for
        self._still[start] = 0.0
        backing = self._reverse > 0
        if np.any(backing):
            err = np.arctan2(ahead[backing, 1], ahead[backing, 0]) - x[backing, 2]
            err = (err + np.pi) % (2 * np.pi) - np.pi
            target = -np.sign(err) * m.params["steering_max"]
            rate_max = m.params["steering_rate_max"]
            # a_max kept while reversing
            u[backing, 0] = m.within_speed_step(-0.6 * m.v_max, self._speed[backing])
            u[backing, 1] = np.clip((target - x[backing, 3]) / dt, -rate_max, rate_max)
            self._reverse[backing] -= dt
        return int(start.sum())


def _axis_error(direction, heading):
    """The signed turn (rad, in ``[-pi/2, pi/2)``) that brings the heading axis (forward
    or backward, whichever is nearer) onto ``direction``."""
    return (np.asarray(direction) - np.asarray(heading) + np.pi / 2) % np.pi - np.pi / 2


def _with_voronoi_rows(walls, p, pairs, radius, margin=0.0):
    """``walls`` plus the buffered-Voronoi rows of ``pairs`` (:func:`safety.voronoi_rows`)
    as position half-planes ``normal . p <= normal . p_i + room``."""
    from .polytopes import ObstaclePlanes

    if len(pairs[0]) == 0:
        return walls
    owner, normal, room = voronoi_rows(p, pairs, radius, margin)
    offset = np.einsum("ki,ki->k", normal, p[owner]) + room
    return ObstaclePlanes(np.concatenate([walls.owner, owner]),
                          np.concatenate([walls.normal, normal]),
                          np.concatenate([walls.offset, offset]))


def _rows(planes, i: int, at: np.ndarray, cap: int):
    """Robot ``i``'s rows ``n . q <= b``, at most ``cap``: those with the least room at
    ``at`` (the current position for position rows, zero for velocity rows)."""
    mask = planes.owner == i
    normal, offset = planes.normal[mask], planes.offset[mask]
    if len(offset) > cap:
        keep = np.argsort(offset - normal @ at, kind="stable")[:cap]
        normal, offset = normal[keep], offset[keep]
    return normal, offset

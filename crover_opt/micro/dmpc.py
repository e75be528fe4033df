"""Distributed MPC per robot, eq. (12) (section IV-C.2): the exact nonlinear form.

Each robot tracks its APF waypoints over the horizon,

    min  sum_k q |p_{k+1} - ref_k|^2 + r |u_k - u_hover|^2 + r_d |u_k - u_{k-1}|^2
    s.t. x_{k+1} = step(x_k, u_k)     (the model's RK4 step, C_dynamic = 0)
         input and state bounds, |v_k - v_{k-1}| <= a_max dt for a speed input
         ORCA:      n . (p_1 - p_0) / dt <= b            (robot-robot, on the first move)
         polytopes: n . p_k <= b, k = 1..N                 (robot-obstacle)

A flying robot (an altitude state) also pays ``q_altitude (z_k - altitude)^2 + q_climb
vz_k^2 + r_thrust ((T_k - T_{k-1}) / T_hover)^2`` and keeps ``|z_k - altitude| <=
altitude_band`` (soft, priced above the collision rows); a velocity state keeps the speed
polygon of :meth:`RobotModel.speed_rows` at every step, both sampled and as the step's
mean ``(p_{k+1} - p_k) / dt``.

The collision rows are soft, with slacks penalised by ``slack_weight``: a crowded robot
whose rows admit nothing still gets the input that violates them least, and the slack
says so (counted by the caller), instead of a failed solve.

:class:`ExactDMPC` builds the problem once per model and configuration with
``casadi.Opti`` and Ipopt, shared by every robot of the model in the process (the NLP is
the same; its parameters are inputs), with its functions compiled to C and kept on disk
(:mod:`crover_opt.micro.codegen`; interpreted when ``CROVER_CODEGEN=0`` or without a C
compiler, to the same answers).  Each robot warm-starts its solve from its previous one:
its states and inputs shifted one step, its constraint multipliers as they were.  The
linearised batched QP (the ``fast`` solver) is :mod:`crover_opt.micro.fast_dmpc`.
"""

from __future__ import annotations

import time
import weakref
from dataclasses import dataclass

import numpy as np

from .codegen import compiled_nlpsol
from .models import CASADI_LOCK, RobotModel

__all__ = ["DMPCConfig", "DMPCSolution", "ExactDMPC"]


@dataclass(frozen=True)
class DMPCConfig:
    horizon: int = 16            # steps of dt
    q_track: float = 10.0        # weight of the squared tracking error, per step
    r_input: float = 1e-2        # weight of the input's distance from hover
    r_rate: float = 1e-1         # weight of input changes
    max_orca: int = 10           # ORCA rows (unused ones are padded away)
    max_obstacles: int = 8       # obstacle half-planes (unused ones padded away)
    slack_weight: float = 1e4    # penalty on violated collision rows
    # A flying robot (docs/design-notes.md, "The exact DMPC's altitude"): the thrust in
    # newtons (0.27 N hover) was almost free under r_input and r_rate, so the NLP switched
    # it between 0 and thrust_max to move and to shrink collision slacks, and the
    # quadrotors sank to the z >= 0 bound (uav_lab, 3 macro steps).  It now keeps
    # |z_k - altitude| <= altitude_band (soft, priced above the collision rows), tracks the
    # altitude and a level flight, and prices thrust changes in hover thrusts.
    altitude_band: float = 0.05  # m
    altitude_weight: float = 1e5  # penalty on leaving the band (per m, per step)
    q_altitude: float = 100.0    # weight of the squared altitude error, per step
    q_climb: float = 10.0        # weight of the squared vertical speed, per step
    r_thrust: float = 10.0       # weight of the squared thrust change / hover thrust
    max_iter: int = 200          # Ipopt iterations per solve
    # Ipopt's Hessian: "exact", "cost" (Gauss-Newton: the cost's constant Hessian, with an
    # exact-Hessian re-solve when it fails), or "auto": "cost" for the quadrotor, whose exact
    # Hessian through RK4 is most of its solve time, "exact" for the others.
    hessian: str = "auto"
    max_iter_cost: int = 50      # Gauss-Newton iterations before the exact re-solve
    mu_init: float = 1e-3        # Ipopt's first barrier parameter (warm-started solves)
    tol: float = 1e-6            # Ipopt's convergence tolerance
    # Start each solve from the last solve's constraint multipliers as well as its shifted
    # states and inputs (Ipopt's warm_start_init_point uses them; without them it starts
    # the duals from zero).  On uav_lab (`scripts/perf/exact_dmpc_stats.py uav_lab 2`, alone
    # on the machine) it cut Ipopt's iterations from 16.7 to 14.4 per solve and the mean
    # solve from 71.6 to 66.7 ms; ddr_lab 10.0 to 6.3 iterations, 14.1 to 9.7 ms.  Over a
    # whole run the trajectory changes too: `crover run uav_lab` side by side with and
    # without them, 52.6 against 52.5 ms per robot per step (docs/perf_control_step.md,
    # sessions 28 and 29).
    warm_multipliers: bool = True
    # Compile the NLP's functions to C once per machine (codegen.py; the same answers to
    # the bit).  uav_lab, 360 recorded solves replayed: 57.5 against 83.3 ms per solve
    # (docs/perf_control_step.md, session 30).
    codegen: bool = True


@dataclass(frozen=True)
class DMPCSolution:
    u: np.ndarray            # the input to apply now
    states: np.ndarray       # predicted states (N + 1, n_x)
    inputs: np.ndarray       # predicted inputs (N, n_u)
    slack: float             # largest collision-row violation (0 when all hold)
    success: bool            # Ipopt converged
    time_s: float
    fallback: bool = False   # the Gauss-Newton solve failed and the exact one answered


class _Problem:
    """The NLP of eq. (12) for one model and configuration, with its compiled solvers:
    shared by every robot of that model in the process (each robot's warm start is its
    own, in :class:`ExactDMPC`)."""

    def __init__(self, model: RobotModel, cfg: DMPCConfig) -> None:
        import casadi as ca

        self.name, self.cfg = model.name, cfg   # (not the model: _PROBLEMS' entry dies with it)
        n, nx, nu = cfg.horizon, model.n_x, model.n_u
        opti = ca.Opti()
        x = opti.variable(nx, n + 1)
        u = opti.variable(nu, n)
        s_orca = opti.variable(cfg.max_orca)
        s_obs = opti.variable(cfg.max_obstacles, n)
        alt = model.capabilities.altitude_index
        s_alt = opti.variable(n) if alt is not None else None
        x0 = opti.parameter(nx)
        ref = opti.parameter(2, n)
        u_prev = opti.parameter(nu)
        orca_n = opti.parameter(cfg.max_orca, 2)
        orca_b = opti.parameter(cfg.max_orca)
        obs_n = opti.parameter(cfg.max_obstacles, 2)
        obs_b = opti.parameter(cfg.max_obstacles)
        hover = ca.DM(model.hover_input())

        cost = 0
        for k in range(n):
            err = x[0:2, k + 1] - ref[:, k]
            cost += cfg.q_track * ca.sumsqr(err) + cfg.r_input * ca.sumsqr(u[:, k] - hover)
            if alt is not None:   # hold the flight altitude (planar waypoints)
                cost += cfg.q_altitude * (x[alt, k + 1] - model.altitude) ** 2
                # (the quadrotor: x[alt + 3] its vertical speed, u[0] its thrust)
                cost += cfg.q_climb * x[alt + 3, k + 1] ** 2
                before = u_prev[0] if k == 0 else u[0, k - 1]
                cost += cfg.r_thrust * ((u[0, k] - before) / hover[0]) ** 2
                opti.subject_to(opti.bounded(-cfg.altitude_band - s_alt[k],
                                             x[alt, k + 1] - model.altitude,
                                             cfg.altitude_band + s_alt[k]))
            cost += cfg.r_rate * ca.sumsqr(u[:, k] - (u_prev if k == 0 else u[:, k - 1]))
            opti.subject_to(x[:, k + 1] == model.step(x[:, k], u[:, k]))
            opti.subject_to(opti.bounded(model.input_lower, u[:, k], model.input_upper))
            if np.isfinite(model.speed_step):   # a_max: |v_k - v_{k-1}| <= a_max dt
                si = model.capabilities.speed_input_index
                before = u_prev[si] if k == 0 else u[si, k - 1]
                opti.subject_to(opti.bounded(-model.speed_step, u[si, k] - before,
                                             model.speed_step))
            lo, hi = model.state_lower, model.state_upper
            for i in range(nx):
                if np.isfinite(lo[i]):
                    opti.subject_to(x[i, k + 1] >= lo[i])
                if np.isfinite(hi[i]):
                    opti.subject_to(x[i, k + 1] <= hi[i])
            opti.subject_to(ca.mtimes(obs_n, x[0:2, k + 1]) <= obs_b + s_obs[:, k])
            vi = model.capabilities.velocity_index
            if vi is not None:   # |v| <= v_max for a velocity state (the same polygon rows)
                normals, bound = model.speed_rows()
                opti.subject_to(ca.mtimes(ca.DM(normals), x[vi:vi + 2, k + 1]) <= bound)
                # and the step's mean velocity too: the speed read from positions exceeded
                # v_max (0.308 m/s) in turns whose sampled velocities kept the polygon.
                chord = (x[0:2, k + 1] - x[0:2, k]) / model.dt
                opti.subject_to(ca.mtimes(ca.DM(normals), chord) <= bound)
        opti.subject_to(x[:, 0] == x0)
        velocity = (x[0:2, 1] - x[0:2, 0]) / model.dt
        opti.subject_to(ca.mtimes(orca_n, velocity) <= orca_b + s_orca)
        opti.subject_to(s_orca >= 0)
        opti.subject_to(ca.vec(s_obs) >= 0)
        cost += cfg.slack_weight * (ca.sum1(s_orca) + ca.sum1(ca.vec(s_obs)))
        if s_alt is not None:
            opti.subject_to(s_alt >= 0)
            cost += cfg.altitude_weight * ca.sum1(s_alt)
        opti.minimize(cost)
        self.hessian = cfg.hessian if cfg.hessian != "auto" else (
            "cost" if model.capabilities.gauss_newton_hessian else "exact")
        signature = ([x0, ref, u_prev, orca_n, orca_b, obs_n, obs_b, x, u, opti.lam_g],
                     [x, u, ca.mmax(ca.vertcat(s_orca, ca.vec(s_obs))), opti.lam_g])
        self.fn = self._compiled(opti, signature, self.hessian)
        self.ng = opti.ng
        self._opti, self._signature = opti, signature
        self._fn_exact = self.fn if self.hessian == "exact" else None
        if self._fn_exact is None and isinstance(self.fn, _OptiCall):
            # Compiled: the exact-Hessian re-solve of a failed Gauss-Newton solve is built
            # now, its compile set-up time, not inside the first solve that needs it.
            self._fn_exact = self._compiled(opti, signature, "exact")

    @property
    def fn_exact(self):
        """The exact-Hessian re-solve (interpreted: built when first needed, 0.5 s that
        most controllers never spend)."""
        if self._fn_exact is None:
            self._fn_exact = self._compiled(self._opti, self._signature, "exact")
        return self._fn_exact

    def _compiled(self, opti, signature, hessian: str):
        """The NLP as one function ``signature[0] -> signature[1]`` (Ipopt inside), with
        the exact Hessian of the Lagrangian or the cost's (:meth:`_cost_hessian`); its
        functions compiled to C when ``cfg.codegen`` (:mod:`.codegen`)."""
        cfg = self.cfg
        options = {"print_time": False, "error_on_fail": False, "expand": True}
        ipopt = {"print_level": 0, "sb": "yes", "tol": cfg.tol, "warm_start_init_point": "yes",
                 "mu_init": cfg.mu_init, "nlp_scaling_method": "none",
                 "max_iter": cfg.max_iter}
        if hessian == "cost":
            options["hess_lag"] = self._cost_hessian(opti)
            ipopt.update(hessian_constant="yes", max_iter=min(cfg.max_iter, cfg.max_iter_cost))
        if cfg.codegen:
            nlp = {"x": opti.x, "p": opti.p, "f": opti.f, "g": opti.g}
            solver = compiled_nlpsol(f"dmpc_{self.name}_{hessian}", nlp,
                                     {**options, "ipopt": ipopt},
                                     label=f"{self.name} DMPC ({hessian} Hessian)")
            if solver is not None:
                return _OptiCall(opti, signature, solver)
        opti.solver("ipopt", options, ipopt)
        return opti.to_function(f"dmpc_{hessian}", *signature)

    @staticmethod
    def _cost_hessian(opti):
        """Ipopt's ``hess_lag`` with the cost's Hessian only (the dynamics' curvature
        dropped: a Gauss-Newton Hessian, as acados and CasADi users do for tracking MPC).

        The cost of eq. (12) is quadratic, so the Hessian is a constant matrix; the
        solution is the same KKT point (the Hessian changes Ipopt's steps, not its
        optimality conditions), the iterations are far cheaper than the exact Hessian
        through RK4.
        """
        import casadi as ca

        hess = ca.evalf(ca.hessian(opti.f, opti.x)[0])
        x = ca.MX.sym("x", opti.nx)
        p = ca.MX.sym("p", opti.np)
        lam_f = ca.MX.sym("lam_f")
        lam_g = ca.MX.sym("lam_g", opti.ng)
        return ca.Function("cost_hessian", [x, p, lam_f, lam_g],
                           [lam_f * ca.triu(ca.sparsify(hess))])


class _OptiCall:
    """``Opti.to_function``'s call around an ``nlpsol`` built elsewhere (a compiled
    library): the parameters packed into ``p`` and the bounds (some depend on them), the
    guessed states and inputs into ``x0`` (the slacks from zero, as Opti starts them),
    the answer unpacked; :meth:`stats` is the solver's."""

    def __init__(self, opti, signature, solver) -> None:
        import casadi as ca

        inputs, outputs = signature
        *parameters, x_guess, u_guess, _ = inputs
        others = [v for v in ca.symvar(opti.x)
                  if not (ca.is_equal(v, x_guess) or ca.is_equal(v, u_guess))]
        zeros = [ca.MX.zeros(v.sparsity()) for v in others]
        self._pack = ca.Function("pack", parameters, [opti.p, opti.lbg, opti.ubg])
        self._start = ca.Function("start", [x_guess, u_guess],
                                  [ca.substitute([opti.x], others, zeros)[0]])
        self._unpack = ca.Function("unpack", [opti.x], outputs[:-1])
        self._solver = solver

    def __call__(self, *args):
        *parameters, x_guess, u_guess, lam_g = args
        p, lbg, ubg = self._pack(*parameters)
        result = self._solver(x0=self._start(x_guess, u_guess), p=p, lbg=lbg, ubg=ubg,
                              lam_g0=lam_g)
        return (*self._unpack(result["x"]), result["lam_g"])

    def stats(self) -> dict:
        return self._solver.stats()


# One problem per (model, configuration) in the process: the robots of a run share it.
# Kept while the model lives (the key's id is not reused while it does).
_PROBLEMS: dict[tuple[int, DMPCConfig], _Problem] = {}


def _problem(model: RobotModel, cfg: DMPCConfig) -> _Problem:
    key = (id(model), cfg)
    problem = _PROBLEMS.get(key)
    if problem is None:
        problem = _PROBLEMS[key] = _Problem(model, cfg)
        weakref.finalize(model, _PROBLEMS.pop, key, None)
    return problem


class ExactDMPC:
    """The nonlinear DMPC of one robot: the model's shared, compiled problem, and this
    robot's warm start between steps."""

    def __init__(self, model: RobotModel, config: DMPCConfig | None = None) -> None:
        cfg = config or DMPCConfig()
        if cfg.hessian not in ("auto", "exact", "cost"):
            raise ValueError(f"hessian must be 'auto', 'exact' or 'cost', got {cfg.hessian!r}")
        with CASADI_LOCK:       # CasADi's construction is not thread-safe (models.py)
            problem = _problem(model, cfg)
        self.model, self.cfg, self.hessian = model, cfg, problem.hessian
        self._problem, self._fn = problem, problem.fn
        self._guess_x: np.ndarray | None = None
        self._guess_u: np.ndarray | None = None
        self._no_multipliers = np.zeros(problem.ng)
        self._multipliers = self._no_multipliers
        self._u_prev = model.hover_input()

    def _pad(self, normal, offset, rows: int) -> tuple[np.ndarray, np.ndarray]:
        n_out = np.zeros((rows, 2))
        b_out = np.ones(rows)  # 0 . p <= 1: an inactive row
        if normal is not None and len(normal):
            k = min(rows, len(normal))
            # Keep the tightest rows when there are more than fit.
            order = np.argsort(np.asarray(offset))[:k]
            n_out[:k] = np.asarray(normal)[order]
            b_out[:k] = np.asarray(offset)[order]
        return n_out, b_out

    def applied(self, u) -> None:
        """The input the robot actually applied (after the safety filter): the next solve's
        rate term ``r_d |u_0 - u_prev|^2`` starts from it, not from this solve's answer."""
        self._u_prev = np.array(u, dtype=float)

    def solve(self, state, reference, *, orca=None, obstacles=None) -> DMPCSolution:
        """One DMPC solve.

        Parameters
        ----------
        state : (n_x,) current state
        reference : (N, 2) waypoints for the predicted positions 1..N
        orca : ``(normal (m, 2), offset (m,))`` velocity half-planes, or None
        obstacles : ``(normal (m, 2), offset (m,))`` position half-planes, or None
        """
        t0 = time.perf_counter()
        cfg, model = self.cfg, self.model
        x0 = np.asarray(state, dtype=float)
        ref = np.asarray(reference, dtype=float).reshape(cfg.horizon, 2).T
        on, ob = self._pad(*(orca or (None, None)), cfg.max_orca)
        pn, pb = self._pad(*(obstacles or (None, None)), cfg.max_obstacles)
        if self._guess_x is None:
            gx = np.tile(x0[:, None], (1, cfg.horizon + 1))
            gu = np.tile(model.hover_input()[:, None], (1, cfg.horizon))
        else:  # shift the previous solution one step
            gx = np.c_[x0[:, None], self._guess_x[:, 2:], self._guess_x[:, -1:]]
            gu = np.c_[self._guess_u[:, 1:], self._guess_u[:, -1:]]
        args = (x0, ref, self._u_prev, on, ob, pn, pb, gx, gu, self._multipliers)
        with CASADI_LOCK:   # a call from Python makes CasADi matrices (not thread-safe)
            xs, us, slack, lam = self._fn(*args)
            success = bool(self._fn.stats().get("success", False))
            if not success and self._multipliers is not self._no_multipliers:
                # The last solve's multipliers led Ipopt astray (ddr_lab: 133 failed solves
                # in a run against 44 without them): the same problem again from zero duals.
                args = (*args[:-1], self._no_multipliers)
                xs, us, slack, lam = self._fn(*args)
                success = bool(self._fn.stats().get("success", False))
            fallback = False
            if not success and self.hessian != "exact":
                # The Gauss-Newton steps did not converge (large tracking residuals make the
                # dropped curvature matter): the exact Hessian answers instead, counted.
                fn_exact = self._problem.fn_exact
                xs, us, slack, lam = fn_exact(*args)
                success = bool(fn_exact.stats().get("success", False))
                fallback = True
        xs, us, lam = np.asarray(xs), np.asarray(us), np.asarray(lam).ravel()
        if not np.all(np.isfinite(us)):
            # A failed solve: brake (hold position) and forget the guess.
            self._guess_x = self._guess_u = None
            self._multipliers = self._no_multipliers
            u_now = model.hover_input()
            return DMPCSolution(u_now, np.tile(x0, (cfg.horizon + 1, 1)),
                                np.tile(u_now, (cfg.horizon, 1)), np.inf, False,
                                time.perf_counter() - t0, fallback)
        self._guess_x, self._guess_u = xs, us
        self._multipliers = (lam if self.cfg.warm_multipliers and np.all(np.isfinite(lam))
                             else self._no_multipliers)
        u_now = np.clip(us[:, 0], model.input_lower, model.input_upper)
        self._u_prev = u_now
        return DMPCSolution(u_now, xs.T, us.T, max(0.0, float(slack)), success,
                            time.perf_counter() - t0, fallback)

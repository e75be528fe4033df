"""The linearised DMPC of eq. (12) for many robots at once (the ``fast`` solver).

Every robot's QP has the same shape; per robot the QP in the input correction ``du``
around a nominal input sequence is

    min 1/2 du^T H du + g^T du    s.t.   l <= C du <= u,

with the positions linearised along the nominal trajectory (``p = p_bar + P du``, the
sensitivities from the model's step Jacobians), ``C`` stacking the input box, the ORCA rows
on the first move and the obstacle half-planes at every predicted step.  The QPs are solved
exactly by the dual active-set method of :mod:`micro.active_set` (compiled, the robots over
the cores).  Robots whose rows are infeasible (a crowd) get the answer of a batched ADMM
(the OSQP iteration with fixed rho, ``H + sigma I + rho C^T C`` inverted for those robots,
at most ``iterations`` iterations, warm-started duals): the least-violating compromise,
never an exception.  ``qp="admm"`` gives the ADMM alone (for comparison: it stops before
convergence on many robots).

Every model is covered: differential drive with its compiled closed-form RK4 rollout,
Ackermann and the quadrotor through their CasADi steps and Jacobians (with their state
bounds linearised as rows, and the quadrotor's altitude tracked); it is compared against
the exact NLP in the tests.  A robot whose answer violates its rows by more than
``brake_residual`` brakes (and is counted).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from .active_set import OPTIMAL, admm_qps, serial_blas, solve_qps
from .dmpc import DMPCConfig
from .models import CASADI_LOCK, RobotModel, unicycle_rollout

__all__ = ["FastDMPC", "FastDMPCSolution", "SLACK_CURVATURE"]

# Curvature of a soft row's slack in the cost (the dual active-set method needs a
# positive-definite Hessian): small against the tracking weights, so that the slack's
# price is essentially the linear weight.
SLACK_CURVATURE = 1e-3



@dataclass(frozen=True)
class FastDMPCSolution:
    u: np.ndarray            # (R, n_u) inputs to apply now
    inputs: np.ndarray       # (R, N, n_u) planned inputs
    positions: np.ndarray    # (R, N, 2) linearised predicted positions 1..N
    primal_residual: np.ndarray  # (R,) max constraint violation of the QP answer
    braked: np.ndarray       # (R,) robots whose QP answer violated its rows: they brake

    @property
    def n_braked(self) -> int:
        return int(self.braked.sum())


class FastDMPC:
    """Batched linearised DMPC for ``R`` robots of one model."""

    def __init__(self, model: RobotModel, n_robots: int, config: DMPCConfig | None = None,
                 *, rho: float = 10.0, sigma: float = 1e-6, alpha: float = 1.6,
                 iterations: int = 30, brake_residual: float = 1e-2, check_every: int = 5,
                 eps_abs: float = 1e-4, eps_rel: float = 1e-3, move_blocks=(1, 1, 1, 1, 4),
                 qp: str = "active-set", soft_collision_weight: float | None = None) -> None:
        if qp not in ("active-set", "admm"):
            raise ValueError(f"qp must be 'active-set' or 'admm', got {qp!r}")
        self.qp = qp
        # Soft collision rows (the PC baseline): the ORCA rows may be violated by a slack
        # s_r >= 0 per robot (metres of the first move: the velocity slack is s_r / dt), the
        # obstacle rows by another, s_o >= 0 (metres of the predicted positions), each
        # priced s * weight + SLACK_CURVATURE s^2 / 2 in the cost.  None: the rows are hard
        # (C-ROVER).
        if soft_collision_weight is not None and not soft_collision_weight > 0:
            raise ValueError(f"soft_collision_weight must be > 0, got {soft_collision_weight}")
        self.soft_collision_weight = soft_collision_weight
        self.model, self.cfg = model, config or DMPCConfig()
        self.n_robots = n_robots
        self.rho, self.sigma, self.alpha, self.iterations = rho, sigma, alpha, iterations
        self.check_every, self.eps_abs, self.eps_rel = check_every, eps_abs, eps_rel
        self.last_iterations = 0
        self.last_admm_robots = 0
        self.last_active_set_failures = 0
        # A robot whose QP answer violates its rows by more than this brakes instead
        # (v = omega = 0: it stays where it is, the safe action of a crowded robot).
        self.brake_residual = brake_residual
        n, nu = self.cfg.horizon, model.n_u
        self.n_var = n * nu
        self._blocking = self._blocking_matrix(n, nu, move_blocks)
        self._block_of_step = np.argmax(self._blocking[::nu] > 0, axis=1) // nu
        self.hover = model.hover_input()
        self.u_nominal = np.tile(self.hover, (n_robots, n, 1))
        self.u_prev = np.tile(self.hover, (n_robots, 1))
        # Tracked outputs beyond the planar position: the quadrotor's altitude.
        self._altitude = model.altitude
        lo, hi = model.state_lower, model.state_upper
        self._bounded = np.nonzero(np.isfinite(lo) | np.isfinite(hi))[0]
        # Speed rows (state velocities): c_k . v <= bound (RobotModel.speed_rows).
        self._velocity = model.capabilities.velocity_index
        if self._velocity is not None:
            self._speed_normals, self._speed_bound = model.speed_rows()
        self._dual = None

    # --- linearisation -------------------------------------------------------------------
    def _rollout(self, x0: np.ndarray, u: np.ndarray):
        """Nominal states (R, N + 1, n_x) and their sensitivities to the input blocks,
        (R, N, n_x, n_blocks n_u) (the move blocking folded in as the inputs enter).

        Differential drive: the closed-form RK4 step compiled over the horizon
        (:func:`models.unicycle_rollout`); other models: the model's CasADi step and
        step Jacobians mapped over the robots.
        """
        model, n = self.model, self.cfg.horizon
        r, nx, nu = len(x0), model.n_x, model.n_u
        nb = self._blocking.shape[1]
        if model.capabilities.closed_form_rollout:
            substeps = int(model.params.get("substeps", 4))
            return unicycle_rollout(x0, u, model.dt, substeps, self._block_of_step, nb // nu)
        xs = np.empty((r, n + 1, nx))
        xs[:, 0] = x0
        sens = np.zeros((r, nx, nb))
        state_sens = np.empty((r, n, nx, nb))
        step, jac = self._mapped(r)
        for k in range(n):
            with CASADI_LOCK:   # calls from Python make CasADi matrices (models.py)
                a, b = jac(xs[:, k].T, u[:, k].T)
                a = np.asarray(a).reshape(nx, r, nx).transpose(1, 0, 2)
                b = np.asarray(b).reshape(nx, r, nu).transpose(1, 0, 2)
                xs[:, k + 1] = np.asarray(step(xs[:, k].T, u[:, k].T)).T
            sens = a @ sens
            col = self._block_of_step[k] * nu
            sens[:, :, col:col + nu] += b
            state_sens[:, k] = sens
        return xs, state_sens

    def _mapped(self, r: int):
        """The model's step and Jacobians mapped over ``r`` robots (built once per size)."""
        cache = self.__dict__.setdefault("_maps", {})
        if r not in cache:
            with CASADI_LOCK:
                cache[r] = (self.model.step.map(r), self.model.step_jacobians.map(r))
        return cache[r]

    def solve(self, states, references, *, orca=None, obstacles=None) -> FastDMPCSolution:
        """One control step for all robots.

        Parameters
        ----------
        states : (R, 3)
        references : (R, N, 2) waypoints for the predicted positions 1..N
        orca : ``(owner, normal, offset)`` velocity half-planes (rows of any robot), or None
        obstacles : ``(owner, normal, offset)`` position half-planes, or None
        """
        with serial_blas():     # small products between parallel kernels (micro/active_set)
            return self._solve(states, references, orca, obstacles)

    def _solve(self, states, references, orca, obstacles) -> FastDMPCSolution:
        cfg, model = self.cfg, self.model
        x0 = np.asarray(states, dtype=float)
        ref = np.asarray(references, dtype=float)
        r, n, nu, nv = len(x0), cfg.horizon, model.n_u, self.n_var
        u_nom = self.u_nominal
        xs, ssens = self._rollout(x0, u_nom)
        p_bar = xs[:, 1:, :2]                                   # (R, N, 2)
        # Move blocking: the QP's variables are the corrections of the input blocks,
        # du = E du_b (E copies each block's value to its steps).
        e = self._blocking
        nb = e.shape[1]
        psens_b = ssens[:, :, :2]                               # (R, N, 2, nb)
        # The tracked outputs (the planar position, and the quadrotor's altitude) and
        # their residuals along the nominal trajectory, (R, N, n_tracked).
        if self._altitude is None:
            tracked, resid = _PLANAR, p_bar - ref
        else:
            alt = self.model.capabilities.altitude_index
            tracked = np.array([0, 1, alt], dtype=np.int64)
            resid = np.concatenate([p_bar - ref, xs[:, 1:, alt, None] - self._altitude],
                                   axis=2)

        # Input-rate matrix D (shared): (D u)_k = u_k - u_{k-1}, u_{-1} = u_prev.
        d = np.eye(nv) - np.eye(nv, k=-nu)
        u_flat = u_nom.reshape(r, nv)
        d0 = np.zeros((r, nv))
        d0[:, :nu] = self.u_prev
        reg = e.T @ (2 * cfg.r_input * np.eye(nv) + 2 * cfg.r_rate * (d.T @ d)) @ e
        hover = np.tile(self.hover, n)[None]
        # H = 2 q P^T P + reg, g = 2 q P^T resid + the input terms, P the tracked outputs'
        # sensitivities (compiled: numpy's stacked products call BLAS per robot).
        h, g = _tracking_terms(ssens, tracked, np.ascontiguousarray(resid),
                               2.0 * cfg.q_track, np.ascontiguousarray(reg))
        g += (2 * cfg.r_input * (u_flat - hover)
              + 2 * cfg.r_rate * ((u_flat @ d.T) - d0) @ d) @ e

        # Constraint rows C = [I; G]: the input box (identity, never formed: each block's
        # bound is the tightest over its steps), then G with ORCA on the first move and the
        # obstacle half-planes.
        rows = [np.zeros((r, 0, nb))]
        # each row's coefficients of the two slacks (soft rows): robot-robot, obstacles
        slack = [np.zeros((0, 2))]
        lo_full = np.tile(model.input_lower, n)[None] - u_flat
        hi_full = np.tile(model.input_upper, n)[None] - u_flat
        member = e.astype(bool)
        lo = [np.stack([lo_full[:, member[:, b]].max(axis=1) for b in range(nb)], axis=1)]
        hi = [np.stack([hi_full[:, member[:, b]].min(axis=1) for b in range(nb)], axis=1)]
        if orca is not None and len(orca[0]):
            m = self._rows_needed(orca[0], r, cfg.max_orca)
            c, b = self._padded(orca, r, m)
            # n . (p_1 - p_0) / dt <= b  ->  n . P_0 du / dt <= b - n . (p_bar_1 - p_0) / dt
            rows.append(_plane_rows(c, psens_b[:, :1], model.dt,
                                    lambda: (c @ psens_b[:, 0]) / model.dt))
            slack.append(np.c_[np.full(m, -1.0 / model.dt), np.zeros(m)])
            lo.append(np.full((r, m), -np.inf))
            hi.append(b - (c @ (p_bar[:, 0] - x0[:, :2])[..., None])[..., 0] / model.dt)
        if obstacles is not None and len(obstacles[0]):
            m = self._rows_needed(obstacles[0], r, cfg.max_obstacles)
            c, b = self._padded(obstacles, r, m, at=x0[:, :2])
            rows.append(_plane_rows(c, psens_b, 1.0,    # (R, N, m, nb) as (R, N m, nb)
                                    lambda: (c[:, None] @ psens_b).reshape(r, n * m, nb)))
            slack.append(np.c_[np.zeros(n * m), np.full(n * m, -1.0)])
            lo.append(np.full((r, n * m), -np.inf))
            hi.append(_plane_bounds(b, c, p_bar))
        if np.isfinite(model.speed_step):   # a_max: |v_k - v_{k-1}| <= a_max dt, exactly
            si = model.capabilities.speed_input_index
            sel = (d @ e)[si::nu]                                # (N, nb): speed changes
            rows.append(np.broadcast_to(sel[None], (r, n, nb)))
            slack.append(np.zeros((n, 2)))
            speeds = u_flat[:, si::nu]
            change = speeds - np.c_[self.u_prev[:, si], speeds[:, :-1]]
            lo.append(-model.speed_step - change)
            hi.append(model.speed_step - change)
        if len(self._bounded):   # state bounds at every predicted step, linearised
            idx = self._bounded
            rows.append(ssens[:, :, idx].reshape(r, n * len(idx), nb))
            slack.append(np.zeros((n * len(idx), 2)))     # state bounds stay hard
            lo.append((model.state_lower[idx][None, None] - xs[:, 1:, idx]).reshape(r, -1))
            hi.append((model.state_upper[idx][None, None] - xs[:, 1:, idx]).reshape(r, -1))
        if self._velocity is not None:   # |v| <= v_max as polygon rows, every step
            vi = self._velocity
            cn = self._speed_normals
            k_sides = len(cn)
            rows.append(np.einsum("ci,rkib->rkcb", cn, ssens[:, :, vi:vi + 2])
                        .reshape(r, n * k_sides, nb))
            slack.append(np.zeros((n * k_sides, 2)))      # speed bounds stay hard
            lo.append(np.full((r, n * k_sides), -np.inf))
            hi.append((self._speed_bound - xs[:, 1:, vi:vi + 2] @ cn.T).reshape(r, -1))
        gmat = _stacked(rows, r, nb)                           # (R, m_G, nb)
        lo = np.concatenate(lo, axis=1)
        hi = np.concatenate(hi, axis=1)
        if self.soft_collision_weight is not None:
            h, g, gmat, lo, hi = _with_slacks(h, g, gmat, lo, hi, np.concatenate(slack),
                                                    self.soft_collision_weight)
        nv = gmat.shape[2]   # from here on the QP is in the blocked variables (and slack)

        def c_times(v):   # C v for (R, nv) -> (R, nv + m_G)
            return np.concatenate([v, (gmat @ v[..., None])[..., 0]], axis=1)

        if self.qp == "active-set":
            # Exact answers by the dual active-set method (micro/active_set.py); the few
            # robots it finds infeasible (a crowd) or cannot finish go to ADMM below.
            x, y, status, _ = solve_qps(h, g, gmat, lo, hi)
            pending = status != OPTIMAL
            self.last_active_set_failures = int(pending.sum())
        else:
            # Robots whose unconstrained optimum -H^-1 g keeps every row are solved exactly
            # (most of a swarm in the open); only the others need ADMM.
            x = -np.linalg.solve(h, g[..., None])[..., 0]
            cx = c_times(x)
            pending = ~np.all((cx >= lo - 1e-9) & (cx <= hi + 1e-9), axis=1)
            y = np.zeros_like(cx)
        # ADMM (OSQP's iteration with fixed rho, compiled per robot), warm-started duals
        # when the shapes agree.
        self.last_iterations = 0
        self.last_admm_robots = int(pending.sum())
        if np.any(pending):
            bound = np.nonzero(pending)[0]
            y_b = y[bound]
            if self._dual is not None and self._dual.shape == y.shape:
                y_b = self._dual[bound]
            x_b, _, y_b, its = admm_qps(
                h[bound], g[bound], gmat[bound], lo[bound], hi[bound], y_b, rho=self.rho,
                sigma=self.sigma, alpha=self.alpha,
                iterations=self.iterations, check_every=self.check_every,
                eps_abs=self.eps_abs, eps_rel=self.eps_rel)
            x[bound], y[bound] = x_b, y_b
            self.last_iterations = int(its.max())
        self._dual = y
        cx = c_times(x)
        violation = np.maximum(np.maximum(lo - cx, cx - hi), 0.0).max(axis=1)
        x = x[:, :nb]   # the slack, if any, is not an input

        u_new = np.clip(u_flat + x @ e.T, np.tile(model.input_lower, n),
                        np.tile(model.input_upper, n))
        u_new = u_new.reshape(r, n, nu)
        positions = _predicted_positions(p_bar, ssens, np.ascontiguousarray(x))
        braked = violation > self.brake_residual
        if np.any(braked):
            u_new[braked] = self.hover
            positions[braked] = x0[braked, None, :2]
        steer = model.capabilities.steering_index
        if steer is not None:
            # delta' = delta_rate exactly, so the steering bound of the next state is a bound
            # on the rate applied now: kept exactly, whatever the QP's accuracy.
            room = model.state_upper[steer]
            delta = x0[:, steer]
            u_new[:, 0, 1] = np.clip(u_new[:, 0, 1], (-room - delta) / model.dt,
                                     (room - delta) / model.dt)
        if np.isfinite(model.speed_step):   # a_max on the move applied now, exactly
            si = model.capabilities.speed_input_index
            u_new[:, 0, si] = model.within_speed_step(u_new[:, 0, si], self.u_prev[:, si])
        now = u_new[:, 0].copy()
        # Next nominal: this plan shifted one step.
        self.u_nominal = np.concatenate([u_new[:, 1:], u_new[:, -1:]], axis=1)
        self.u_prev = now
        return FastDMPCSolution(now, u_new, positions, violation, braked)

    @staticmethod
    def _blocking_matrix(n: int, nu: int, move_blocks) -> np.ndarray:
        """E (n nu, n_blocks nu): block lengths ``move_blocks``, the last one repeated until
        the horizon is covered; ``None`` gives one block per step (no blocking)."""
        lengths, covered = [], 0
        pattern = list(move_blocks) if move_blocks else [1]
        while covered < n:
            size = pattern[len(lengths)] if len(lengths) < len(pattern) else pattern[-1]
            size = min(size, n - covered)
            lengths.append(size)
            covered += size
        e = np.zeros((n * nu, len(lengths) * nu))
        step = 0
        for b, size in enumerate(lengths):
            for k in range(step, step + size):
                e[k * nu:(k + 1) * nu, b * nu:(b + 1) * nu] = np.eye(nu)
            step += size
        return e

    @staticmethod
    def _rows_needed(owner, r: int, cap: int) -> int:
        """Rows per robot: the most any robot has, at most ``cap`` (padding costs time)."""
        return int(min(cap, np.bincount(np.asarray(owner), minlength=r).max()))

    @staticmethod
    def _padded(planes, r: int, m: int, at=None) -> tuple[np.ndarray, np.ndarray]:
        """Per-robot (R, m, 2) normals and (R, m) offsets of rows ``n . q <= b``, the
        tightest ``m`` kept (ties in the order given); unused entries are the padding row
        ``0 q <= 1``.  Tightest: the least room ``b - n . at[owner]`` at the robots' points
        ``at`` (R, 2) (their positions, for position rows), else at zero (velocity rows:
        ``b``).  Ranking position rows by ``b`` alone, as before session 35, kept the rows
        of whatever lay nearest the origin, not nearest the robot."""
        owner, normal, offset = planes
        owner = np.ascontiguousarray(owner, dtype=np.int64)
        normal = np.ascontiguousarray(normal, dtype=float)
        offset = np.ascontiguousarray(offset, dtype=float)
        room = offset if at is None else offset - np.einsum(
            "ki,ki->k", normal, np.asarray(at, dtype=float)[owner])
        c = np.zeros((r, m, 2))
        b = np.full((r, m), 1.0)
        _pad_tightest(owner, normal, offset, np.ascontiguousarray(room), c, b)
        return c, b


# --- the tracking terms and the predicted positions, compiled ---------------------------
_PLANAR = np.array([0, 1], dtype=np.int64)


@numba.njit(cache=True, parallel=True)
def _tracking_terms(sens, tracked, resid, weight, reg):
    """Per robot ``H = weight P^T P + reg`` and ``g = weight P^T resid``, where ``P``'s rows
    are ``sens[i, k, tracked[t]]`` (the outputs' sensitivities to the input blocks) and
    ``resid[i, k, t]`` the outputs' residuals, ``(R, nb, nb)`` and ``(R, nb)``."""
    r, n, _, nb = sens.shape
    h = np.zeros((r, nb, nb))
    g = np.zeros((r, nb))
    for i in numba.prange(r):
        for k in range(n):
            for t in range(tracked.shape[0]):
                o = tracked[t]
                res = resid[i, k, t]
                for a in range(nb):
                    ra = sens[i, k, o, a]
                    g[i, a] += ra * res
                    for b in range(nb):      # the full square: H exactly symmetric
                        h[i, a, b] += ra * sens[i, k, o, b]
        for a in range(nb):
            g[i, a] *= weight
            for b in range(nb):
                h[i, a, b] = weight * h[i, a, b] + reg[a, b]
    return h, g


@numba.njit(cache=True)
def _predicted_positions(p_bar, sens, x):
    """``p_bar + P x`` per robot and step, ``P = sens[:, :, :2]`` (R, N, 2)."""
    r, n = p_bar.shape[:2]
    out = np.empty((r, n, 2))
    for i in range(r):
        for k in range(n):
            for a in range(2):
                s = p_bar[i, k, a]
                for j in range(x.shape[1]):
                    s += sens[i, k, a, j] * x[i, j]
                out[i, k, a] = s
    return out


# --- the half-plane rows, compiled ------------------------------------------------------
# numpy's stacked products of the rows, ``c @ P`` with two terms, call BLAS once per small
# matrix (the crowd: R N of them per step).  OpenBLAS's dgemm sums the two terms as
# ``fma(c_1, P_1, c_0 P_0)``; with one row (m = 1) the rows' product is summed plainly,
# ``c_0 P_0 + c_1 P_1``, and the bounds' (a dgemv) as ``fma(p_0, c_0, p_1 c_1)``.  The
# kernels below do exactly that, and write the rows into the stacked row matrix directly,
# without the concatenation's copy.  Where neither applies (one column, or a horizon of
# one step) the numpy expression is kept.  (docs/perf_control_step.md, "The crowd": every output
# array of captured crowded steps equal; tests/unit/test_fast_dmpc.py.)
@intrinsic
def _fma(typingctx, a, b, c):
    """``a b + c`` rounded once (LLVM's fma: the FMA instruction)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        d = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d]))
        return builder.call(fn, args)

    return sig, codegen


class _PlaneRows:
    """Rows ``(c[:, None] @ psens) / scale`` (R, K m, nb), written where they go."""

    def __init__(self, c, psens, scale):
        self.c, self.psens, self.scale = c, psens, float(scale)
        self.shape = (len(c), psens.shape[1] * c.shape[1], psens.shape[3])

    def write(self, out):
        _plane_rows_into(self.c, self.psens, self.scale, out)


def _plane_rows(c, psens, scale, numpy_rows):
    """The rows of half-planes ``c`` (R, m, 2) on the position sensitivities ``psens``
    (R, K, 2, nb), divided by ``scale``: compiled where numpy's product is a dgemm,
    else ``numpy_rows()``."""
    if psens.shape[3] >= 2:
        return _PlaneRows(c, psens, scale)
    return numpy_rows()


def _plane_bounds(b, c, p_bar):
    """``(b[:, None, :] - p_bar @ c^T).reshape(R, N m)``: the obstacle rows' bounds."""
    r, n = p_bar.shape[:2]
    m = c.shape[1]
    if n < 2:
        return (b[:, None, :] - p_bar @ c.transpose(0, 2, 1)).reshape(r, n * m)
    out = np.empty((r, n * m))
    _plane_bounds_into(b, c, p_bar, out)
    return out


def _stacked(rows, r: int, nb: int) -> np.ndarray:
    """``np.concatenate(rows, axis=1)`` of arrays and :class:`_PlaneRows`."""
    total = sum(block.shape[1] for block in rows)
    out = np.empty((r, total, nb))
    at = 0
    for block in rows:
        k = block.shape[1]
        if isinstance(block, _PlaneRows):
            block.write(out[:, at:at + k])
        else:
            out[:, at:at + k] = block
        at += k
    return out


@numba.njit(cache=True)
def _plane_rows_into(c, psens, scale, out):
    r, kk, _, nb = psens.shape
    m = c.shape[1]
    for i in range(r):
        for k in range(kk):
            for a in range(m):
                c0, c1 = c[i, a, 0], c[i, a, 1]
                for j in range(nb):
                    if m == 1:
                        v = c0 * psens[i, k, 0, j] + c1 * psens[i, k, 1, j]
                    else:
                        v = _fma(c1, psens[i, k, 1, j], c0 * psens[i, k, 0, j])
                    out[i, k * m + a, j] = v / scale


@numba.njit(cache=True)
def _plane_bounds_into(b, c, p_bar, out):
    r, n = p_bar.shape[:2]
    m = c.shape[1]
    for i in range(r):
        for k in range(n):
            p0, p1 = p_bar[i, k, 0], p_bar[i, k, 1]
            for a in range(m):
                if m == 1:
                    v = _fma(p0, c[i, a, 0], p1 * c[i, a, 1])
                else:
                    v = _fma(p1, c[i, a, 1], p0 * c[i, a, 0])
                out[i, k * m + a] = b[i, a] - v


@numba.njit(cache=True)
def _pad_tightest(owner, normal, offset, key, c, b):
    """``c[i, :], b[i, :]`` = robot ``i``'s rows by increasing ``key``, the first ``m``
    kept: the order of ``np.lexsort((key, owner))`` (stable, NaN last), by a counting sort
    on the owner and an insertion sort of each robot's few rows."""
    r, m = b.shape
    count = np.zeros(r + 1, dtype=np.int64)
    for k in range(len(owner)):
        count[owner[k] + 1] += 1
    for i in range(r):
        count[i + 1] += count[i]
    order = np.empty(len(owner), dtype=np.int64)
    fill = count[:r].copy()
    for k in range(len(owner)):
        order[fill[owner[k]]] = k
        fill[owner[k]] += 1
    for i in range(r):
        lo, hi = count[i], count[i + 1]
        for a in range(lo + 1, hi):
            k = order[a]
            kk = key[k]
            j = a
            while j > lo and _before(kk, key[order[j - 1]]):
                order[j] = order[j - 1]
                j -= 1
            order[j] = k
        for a in range(lo, min(hi, lo + m)):
            k = order[a]
            c[i, a - lo, 0] = normal[k, 0]
            c[i, a - lo, 1] = normal[k, 1]
            b[i, a - lo] = offset[k]


@numba.njit(cache=True, inline="always")
def _before(x, y):
    """``x`` sorts strictly before ``y`` (numpy's order: NaN after every number)."""
    return x < y or (x == x and y != y)


def _with_slacks(h, g, gmat, lo, hi, columns, weight: float):
    """The QP with slacks ``s >= 0`` per robot, one per column of ``columns`` (m_G, k):
    ``row . du + columns[row] . s <= hi``, each priced ``weight * s + SLACK_CURVATURE s^2
    / 2``: soft rows that can always be met."""
    r, nb = g.shape
    k = columns.shape[1]
    h2 = np.zeros((r, nb + k, nb + k))
    h2[:, :nb, :nb] = h
    h2[:, np.arange(nb, nb + k), np.arange(nb, nb + k)] = SLACK_CURVATURE
    g2 = np.concatenate([g, np.full((r, k), weight)], axis=1)
    gmat2 = np.concatenate([gmat, np.broadcast_to(columns[None], (r, *columns.shape))],
                           axis=2)
    # the box of the variables comes first in lo / hi (C = [I; G]): the slacks' is [0, inf)
    lo2 = np.concatenate([lo[:, :nb], np.zeros((r, k)), lo[:, nb:]], axis=1)
    hi2 = np.concatenate([hi[:, :nb], np.full((r, k), np.inf), hi[:, nb:]], axis=1)
    return h2, g2, np.ascontiguousarray(gmat2), lo2, hi2

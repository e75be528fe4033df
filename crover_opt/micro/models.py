"""Robot models for the microscopic stage (section IV-C), as CasADi functions.

Each model is built by a small function returning a :class:`RobotModel` (acados style):
named states and inputs with units and limits, the continuous dynamics ``xdot = f(x, u)``,
its RK4 discretisation over the controller step and the Jacobians of that step (for the
linearised QP of the DMPC).  The planar position is always ``x[0:2]``.

* ``differential_drive``: ``(x, y, theta)``, inputs ``(v, omega)``;
* ``ackermann``: the kinematic bicycle about the rear axle, ``(x, y, theta, delta)``, inputs
  ``(v, delta_rate)``, wheelbase ``L``: ``theta' = v tan(delta) / L``;
* ``quadrotor``: translational rigid-body dynamics with attitude, ``(p, v, phi, theta,
  psi)``, inputs collective thrust ``T`` and body rates ``(p, q, r)``:
  ``v' = R(phi, theta, psi) [0, 0, T] / m - [0, 0, g]``, Euler rates from body rates.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numba
import numpy as np

__all__ = ["RobotModel", "Capabilities", "MODEL_NAMES", "differential_drive", "ackermann",
           "quadrotor", "model_for_robot",
           "unicycle_rollout", "unicycle_step"]


# A planar velocity that is a state (the quadrotor's) is kept inside the regular polygon
# of SPEED_SIDES sides inscribed in the circle |v| <= (1 - SPEED_MARGIN) v_max (vertices on
# the circle), at every predicted step: rows of the linearised velocities.  8 sides: the
# polygon keeps at least cos(pi/8) = 92 % of the bound in every direction.
SPEED_SIDES = 8
# Share of v_max the speed rows keep free for the linearisation error of the exact
# motion.  Measured on uav_lab (10 quadrotors, the whole run): with no margin the exact
# speeds reach 0.30001 m/s (v_max 0.3; 1 robot-step in 1890); without the rows at all
# 0.66 m/s and 5 % of robot-steps above v_max.  1 % is 300 times the measured excess.
SPEED_MARGIN = 0.01


# CasADi's symbolic layer and its matrices are not thread-safe (casadi/casadi#1355, #3518):
# two runs of one process (a Dask worker with two threads, or a sweep's in-process cluster)
# that built their NLPs at once crashed in ``Opti.to_function`` (a segmentation fault, make
# test at 861f77d). Every construction of CasADi expressions and functions, and every call
# from Python (which turns numpy arrays into CasADi matrices), holds this lock; uncontended
# (one run per process, the sweeps' default) it costs a lock's acquire.
CASADI_LOCK = threading.RLock()


# The quadrotor's braking law (RobotModel.braking_input), used by the first-move filter's
# braking continuation: a time constant of the velocity and of the (critically damped)
# altitude hold (s), the share of the tilt bound it may use (the rest is room for the
# attitude's lag), and the attitude's time constant (s; one control step: the body rates
# saturate at rate_max for tilts of 0.3 rad and more).
BRAKE_TIME = 0.3
BRAKE_TILT = 0.8
BRAKE_ATTITUDE_TIME = 0.1


@dataclass(frozen=True)
class Capabilities:
    """What the controller may rely on for a model (so that no other module compares
    model names).

    heading_index : index of the heading (yaw) in the state
    altitude_index : index of a tracked altitude (held at ``params["altitude"]``), or None
    steering_index : index of a steering angle whose rate is an input (``delta' = u[1]``:
        its bound on the next state is a bound on the rate applied now), or None
    first_move_filter : how the exact first move is made safe after the DMPC:
        ``"exact"`` (the move is linear in the forward speed: an interval of safe speeds,
        :func:`crover_opt.micro.safety.filter_first_move`), ``"speed_scaling"``
        (:func:`crover_opt.micro.safety.filter_by_speed_scaling`), ``"braking"`` (the
        move and a braking continuation checked, :func:`crover_opt.micro.safety.
        filter_by_braking`, with :meth:`RobotModel.braking_input`) or None
    closed_form_rollout : the fast DMPC's rollout has a compiled closed form
        (:func:`unicycle_rollout`)
    recovery : a car that can get stuck nose-first at a wall backs up
        (``ControlConfig.recovery``)
    gauss_newton_hessian : the exact DMPC's Ipopt uses the cost's Hessian (Gauss-Newton)
        by default
    velocity_index : index of the planar velocity ``(v_x, v_y)`` in the state (its norm
        is bounded by ``v_max``: rows of the fast DMPC), or None when the speed is an
        input (bounded by the input box)
    speed_input_index : index of the forward speed among the inputs, whose change per
        step the robot file's ``a_max`` bounds (``|v_k - v_{k-1}| <= a_max dt``), or None
    turns_on_the_spot : the heading changes at zero speed (``theta' = omega``): a robot at
        rest can turn toward its reference without moving (``ControlConfig.
        turn_on_the_spot``)
    """

    heading_index: int = 2
    altitude_index: int | None = None
    steering_index: int | None = None
    first_move_filter: str | None = None
    closed_form_rollout: bool = False
    recovery: bool = False
    gauss_newton_hessian: bool = False
    velocity_index: int | None = None
    speed_input_index: int | None = None
    turns_on_the_spot: bool = False

    @property
    def voronoi_rows_in_qp(self) -> bool:
        """Buffered-Voronoi rows join the DMPC's rows unless the exact first-move filter
        keeps them (see :mod:`crover_opt.micro.safety`)."""
        return self.first_move_filter != "exact"


@dataclass(frozen=True, eq=False)
class RobotModel:
    """A robot's kinematics, discretised for a controller step ``dt``.

    Attributes
    ----------
    name : model name
    state_names, state_units, input_names, input_units : tuples of str
    input_lower, input_upper : (n_u,) arrays, the input box
    state_lower, state_upper : (n_x,) arrays (``-inf``/``inf`` where unbounded)
    dynamics : casadi.Function ``(x, u) -> xdot``
    step : casadi.Function ``(x, u) -> x_next`` (RK4 with ``substeps`` substeps over ``dt``)
    step_jacobians : casadi.Function ``(x, u) -> (A, B)`` of ``step``
    dt : float, seconds
    radius, v_max : footprint radius (m) and planar speed bound (m/s)
    """

    name: str
    state_names: tuple
    state_units: tuple
    input_names: tuple
    input_units: tuple
    input_lower: np.ndarray
    input_upper: np.ndarray
    state_lower: np.ndarray
    state_upper: np.ndarray
    dynamics: object
    step: object
    step_jacobians: object
    dt: float
    radius: float
    v_max: float
    params: dict
    capabilities: Capabilities = Capabilities()

    @property
    def n_x(self) -> int:
        return len(self.state_names)

    @property
    def n_u(self) -> int:
        return len(self.input_names)

    def heading(self, states) -> np.ndarray:
        """The heading of each of ``states`` ``(R, n_x)``, ``(R,)``."""
        return np.asarray(states)[:, self.capabilities.heading_index]

    @property
    def altitude(self) -> float | None:
        """The flight altitude held by the controller (None for ground robots)."""
        return None if self.capabilities.altitude_index is None else self.params["altitude"]

    def initial_state(self, position, heading: float = 0.0) -> np.ndarray:
        """A state at rest at ``position`` (quadrotor: hovering at its altitude)."""
        x = np.zeros(self.n_x)
        x[0:2] = position
        if self.name == "quadrotor":
            x[2] = self.params["altitude"]
            x[8] = heading
        else:
            x[2] = heading
        return x

    def speed_rows(self) -> tuple[np.ndarray, float]:
        """Rows ``normals . v <= bound`` that keep a planar velocity state within
        ``v_max`` (the regular polygon of :data:`SPEED_SIDES` sides inscribed in the circle
        of radius ``(1 - SPEED_MARGIN) v_max``): ``(normals (K, 2), bound)``."""
        side = 2 * np.pi * np.arange(SPEED_SIDES) / SPEED_SIDES
        return (np.c_[np.cos(side), np.sin(side)],
                (1 - SPEED_MARGIN) * self.v_max * np.cos(np.pi / SPEED_SIDES))

    @property
    def speed_step(self) -> float:
        """The largest change of the forward-speed input per step, ``a_max dt`` (m/s;
        ``inf`` without a speed input or an ``a_max`` in the robot file)."""
        a_max = self.params.get("a_max")
        if self.capabilities.speed_input_index is None or a_max is None:
            return np.inf
        return float(a_max) * self.dt

    def within_speed_step(self, speed, previous):
        """``speed`` clipped to ``previous +- speed_step`` (a_max on the move applied now,
        from the speed applied last step); unchanged without an ``a_max``."""
        step = self.speed_step
        if not np.isfinite(step):
            return speed
        return np.clip(speed, np.asarray(previous) - step, np.asarray(previous) + step)

    def braking_input(self, states) -> np.ndarray:
        """A state feedback that brings a robot with a velocity state to rest where it is
        (``(R, n_x) -> (R, n_u)``): the quadrotor tilts against its horizontal velocity
        (deceleration ``|v| / BRAKE_TIME``, at most ``BRAKE_TILT`` of its tilt bound) at
        its body-rate bound, and holds its altitude, critically damped (time constant
        ``BRAKE_TIME``): damped at 0.5 the hold overshot, and a braking continuation
        that leaves the DMPC's altitude band is refused by the filter.  Small-angle
        attitude: the horizontal acceleration is ``g (theta, -phi)`` in the yaw frame."""
        if self.capabilities.velocity_index is None:
            raise NotImplementedError(f"{self.name} has no velocity state to brake")
        x = np.atleast_2d(np.asarray(states, dtype=float))
        prm = self.params
        g, mass, tilt = prm["gravity"], prm["mass"], prm["tilt_max"]
        vi, alt = self.capabilities.velocity_index, self.capabilities.altitude_index
        accel = -x[:, vi:vi + 2] / BRAKE_TIME
        most = g * np.tan(BRAKE_TILT * tilt)
        norm = np.linalg.norm(accel, axis=1, keepdims=True)
        accel *= np.minimum(1.0, most / np.maximum(norm, 1e-12))
        psi = x[:, 8]
        c, s = np.cos(psi), np.sin(psi)
        theta_d = (c * accel[:, 0] + s * accel[:, 1]) / g
        phi_d = -(-s * accel[:, 0] + c * accel[:, 1]) / g
        rate = prm["rate_max"]
        u = np.zeros((len(x), self.n_u))
        u[:, 1] = np.clip((phi_d - x[:, 6]) / BRAKE_ATTITUDE_TIME, -rate, rate)
        u[:, 2] = np.clip((theta_d - x[:, 7]) / BRAKE_ATTITUDE_TIME, -rate, rate)
        height, climb = x[:, alt] - prm["altitude"], x[:, alt + 3]
        lift = g - height / BRAKE_TIME ** 2 - 2.0 * climb / BRAKE_TIME
        u[:, 0] = np.clip(mass * lift / (np.cos(x[:, 6]) * np.cos(x[:, 7])), 0.0,
                          prm["thrust_max"])
        return u

    def hover_input(self) -> np.ndarray:
        """The input that keeps the robot at rest."""
        u = np.zeros(self.n_u)
        if self.name == "quadrotor":
            u[0] = self.params["mass"] * self.params["gravity"]
        return u

    def step_many(self, states, inputs, mapped=None) -> np.ndarray:
        """:attr:`step` applied to each robot, ``(R, n_x)`` from ``states (R, n_x)`` and
        ``inputs (R, n_u)``: the compiled closed form where the model has one
        (:func:`unicycle_step`), else ``mapped`` (``step.map(R)``, built by the caller
        once per size) or a map built here."""
        if self.capabilities.closed_form_rollout:
            return unicycle_step(states, inputs, self.dt, int(self.params.get("substeps", 4)))
        states, inputs = np.asarray(states, float), np.asarray(inputs, float)
        with CASADI_LOCK:     # the call makes CasADi matrices (not thread-safe)
            step = mapped if mapped is not None else self.step.map(len(states))
            return np.asarray(step(states.T, inputs.T)).T

    def simulate(self, x0, inputs) -> np.ndarray:
        """States after each input of ``inputs`` (``(T, n_u)``), ``(T + 1, n_x)``."""
        xs = [np.asarray(x0, dtype=float)]
        for u in np.atleast_2d(inputs):
            with CASADI_LOCK:
                xs.append(np.asarray(self.step(xs[-1], u)).ravel())
        return np.array(xs)


def _discretise(x, u, xdot, dt: float, substeps: int):
    import casadi as ca

    f = ca.Function("f", [x, u], [xdot])
    h = dt / substeps
    xk = x
    for _ in range(substeps):
        k1 = f(xk, u)
        k2 = f(xk + h / 2 * k1, u)
        k3 = f(xk + h / 2 * k2, u)
        k4 = f(xk + h * k3, u)
        xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    step = ca.Function("step", [x, u], [xk], ["x", "u"], ["x_next"])
    jac = ca.Function("step_jacobians", [x, u], [ca.jacobian(xk, x), ca.jacobian(xk, u)],
                      ["x", "u"], ["A", "B"])
    return f, step, jac


def differential_drive(*, radius: float, v_max: float, omega_max: float, dt: float = 0.1,
                       substeps: int = 4, **params) -> RobotModel:
    """Unicycle kinematics: ``x' = v cos(theta), y' = v sin(theta), theta' = omega``."""
    import casadi as ca

    x = ca.SX.sym("x", 3)
    u = ca.SX.sym("u", 2)
    xdot = ca.vertcat(u[0] * ca.cos(x[2]), u[0] * ca.sin(x[2]), u[1])
    f, step, jac = _discretise(x, u, xdot, dt, substeps)
    return RobotModel(
        name="differential_drive", state_names=("x", "y", "theta"),
        state_units=("m", "m", "rad"), input_names=("v", "omega"), input_units=("m/s", "rad/s"),
        input_lower=np.array([-v_max, -omega_max]), input_upper=np.array([v_max, omega_max]),
        state_lower=np.full(3, -np.inf), state_upper=np.full(3, np.inf),
        dynamics=f, step=step, step_jacobians=jac, dt=dt, radius=radius, v_max=v_max,
        params={"omega_max": omega_max, "substeps": substeps, **params},
        capabilities=Capabilities(first_move_filter="exact", closed_form_rollout=True,
                                  speed_input_index=0, turns_on_the_spot=True))


def unicycle_rollout(states, inputs, dt: float, substeps: int, block_of_step, n_blocks: int):
    """The differential-drive RK4 rollout over a horizon, for the fast DMPC, with the
    sensitivities of the states to the move-blocked inputs, in closed form.

    With ``theta' = omega`` constant over a step, RK4 integrates ``theta`` exactly and each
    substep's ``x, y`` increments are Simpson's rule on ``v cos(theta), v sin(theta)``:
    over ``S`` substeps of ``h = dt / S``,

        dx = v h / 6 sum_q c_q cos(theta + omega h q / 2),  q = 0..2S,  c = 1, 4, 2, 4, ..., 4, 1

    (``dy`` with ``sin``): the same map as :attr:`RobotModel.step` of
    :func:`differential_drive` (to rounding; tested with its Jacobians), whose step
    Jacobian is ``A = I + [0 0 -dy; 0 0 dx; 0 0 0]``.

    Parameters
    ----------
    states : (R, 3) initial states
    inputs : (R, N, 2) nominal inputs
    block_of_step : (N,) the input block each step belongs to
    n_blocks : number of input blocks

    Returns ``xs (R, N + 1, 3)`` and ``d x_{k+1} / d u_blocks`` as ``(R, N, 3, 2 n_blocks)``,
    built by ``S_{k+1} = A_k S_k + B_k E_k`` (one compiled loop per robot, the robots over
    the cores).
    """
    x0 = np.ascontiguousarray(states, dtype=float)
    u = np.ascontiguousarray(inputs, dtype=float)
    blocks = np.ascontiguousarray(block_of_step, dtype=np.int64)
    if x0.ndim != 2 or x0.shape[1] != 3 or u.shape != (len(x0), len(blocks), 2):
        raise ValueError(f"states (R, 3) and inputs (R, N, 2) expected, got {x0.shape} "
                         f"and {u.shape} for N = {len(blocks)}")
    return _unicycle_rollout(x0, u, float(dt), int(substeps), blocks, int(n_blocks))


@numba.njit(cache=True, inline="always")
def _simpson_weights(dt, substeps):
    """RK4's weights over ``2 S + 1`` half-substep nodes (``h / 6 * 1, 4, 2, ..., 4, 1``)
    and the nodes' times ``h q / 2``."""
    h = dt / substeps
    n_q = 2 * substeps + 1
    weight = np.empty(n_q)
    t_q = np.empty(n_q)
    for q in range(n_q):
        weight[q] = (1.0 if q == 0 or q == n_q - 1 else (4.0 if q % 2 == 1 else 2.0))
        weight[q] *= h / 6
        t_q[q] = h * q / 2
    return h, weight, t_q


@numba.njit(cache=True, inline="always")
def _simpson_sums(theta, omega, h, weight, t_q):
    """``sum_q w_q cos(theta + omega t_q)``, the same with ``sin``, and both weighted by
    ``t_q`` too (the sensitivities' terms): cos, sin of ``theta + omega t_q`` by rotations
    of ``omega h / 2`` (two sincos a step)."""
    cos_sum = sin_sum = cos_t = sin_t = 0.0
    cq, sq = np.cos(theta), np.sin(theta)
    c_step, s_step = np.cos(omega * h / 2), np.sin(omega * h / 2)
    for q in range(weight.shape[0]):
        if q > 0:
            cq, sq = cq * c_step - sq * s_step, sq * c_step + cq * s_step
        cos_sum += weight[q] * cq
        sin_sum += weight[q] * sq
        cos_t += weight[q] * t_q[q] * cq
        sin_t += weight[q] * t_q[q] * sq
    return cos_sum, sin_sum, cos_t, sin_t


@numba.njit(cache=True, parallel=True)
def _unicycle_rollout(x0, u, dt, substeps, blocks, n_blocks):
    r, n = u.shape[0], u.shape[1]
    h, weight, t_q = _simpson_weights(dt, substeps)
    cols = 2 * n_blocks
    xs = np.empty((r, n + 1, 3))
    sens_all = np.empty((r, n, 3, cols))
    for i in numba.prange(r):
        sens = np.zeros((3, cols))
        xs[i, 0] = x0[i]
        for k in range(n):
            theta, v, omega = xs[i, k, 2], u[i, k, 0], u[i, k, 1]
            cos_sum, sin_sum, cos_t, sin_t = _simpson_sums(theta, omega, h, weight, t_q)
            dx, dy = v * cos_sum, v * sin_sum
            xs[i, k + 1, 0] = xs[i, k, 0] + dx
            xs[i, k + 1, 1] = xs[i, k, 1] + dy
            xs[i, k + 1, 2] = theta + omega * dt
            for j in range(cols):          # A = I + [0 0 -dy; 0 0 dx; 0 0 0]
                sens[0, j] -= dy * sens[2, j]
                sens[1, j] += dx * sens[2, j]
            col = 2 * blocks[k]             # + B E_k
            sens[0, col] += cos_sum
            sens[1, col] += sin_sum
            sens[0, col + 1] -= v * sin_t
            sens[1, col + 1] += v * cos_t
            sens[2, col + 1] += dt
            sens_all[i, k] = sens
    return xs, sens_all


def unicycle_step(states, inputs, dt: float, substeps: int) -> np.ndarray:
    """One differential-drive RK4 step of every robot, ``(R, 3)``, in the closed form of
    :func:`unicycle_rollout` (the map of :attr:`RobotModel.step` of
    :func:`differential_drive`, to rounding), compiled: the simulator's motion and the
    first-move filter's moves without a CasADi call (which costs about 2 ms for a
    thousand robots, mostly converting the arrays)."""
    x = np.ascontiguousarray(states, dtype=float)
    u = np.ascontiguousarray(inputs, dtype=float)
    if x.ndim != 2 or x.shape[1] != 3 or u.shape != (len(x), 2):
        raise ValueError(f"states (R, 3) and inputs (R, 2) expected, got {x.shape} "
                         f"and {u.shape}")
    return _unicycle_step(x, u, float(dt), int(substeps))


@numba.njit(cache=True)
def _unicycle_step(x, u, dt, substeps):
    h, weight, t_q = _simpson_weights(dt, substeps)
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        theta, v, omega = x[i, 2], u[i, 0], u[i, 1]
        cos_sum, sin_sum, _, _ = _simpson_sums(theta, omega, h, weight, t_q)
        out[i, 0] = x[i, 0] + v * cos_sum
        out[i, 1] = x[i, 1] + v * sin_sum
        out[i, 2] = theta + omega * dt
    return out


def ackermann(*, radius: float, v_max: float, wheelbase: float, steering_max: float,
              steering_rate_max: float, dt: float = 0.1, substeps: int = 4,
              **params) -> RobotModel:
    """Kinematic bicycle about the rear axle, steering angle as a state."""
    import casadi as ca

    x = ca.SX.sym("x", 4)
    u = ca.SX.sym("u", 2)
    xdot = ca.vertcat(u[0] * ca.cos(x[2]), u[0] * ca.sin(x[2]),
                      u[0] * ca.tan(x[3]) / wheelbase, u[1])
    f, step, jac = _discretise(x, u, xdot, dt, substeps)
    inf = np.inf
    return RobotModel(
        name="ackermann", state_names=("x", "y", "theta", "delta"),
        state_units=("m", "m", "rad", "rad"), input_names=("v", "delta_rate"),
        input_units=("m/s", "rad/s"),
        input_lower=np.array([-v_max, -steering_rate_max]),
        input_upper=np.array([v_max, steering_rate_max]),
        state_lower=np.array([-inf, -inf, -inf, -steering_max]),
        state_upper=np.array([inf, inf, inf, steering_max]),
        dynamics=f, step=step, step_jacobians=jac, dt=dt, radius=radius, v_max=v_max,
        params={"wheelbase": wheelbase, "steering_max": steering_max,
                "steering_rate_max": steering_rate_max, **params},
        capabilities=Capabilities(steering_index=3, first_move_filter="speed_scaling",
                                  recovery=True, speed_input_index=0))


def quadrotor(*, radius: float, v_max: float, mass: float, gravity: float, thrust_max: float,
              tilt_max: float, rate_max: float, altitude: float, dt: float = 0.1,
              substeps: int = 4, **params) -> RobotModel:
    """Translational rigid-body dynamics with Z-Y-X Euler attitude, thrust + body rates in."""
    import casadi as ca

    x = ca.SX.sym("x", 9)
    u = ca.SX.sym("u", 4)
    phi, theta, psi = x[6], x[7], x[8]
    cphi, sphi = ca.cos(phi), ca.sin(phi)
    cth, sth = ca.cos(theta), ca.sin(theta)
    cpsi, spsi = ca.cos(psi), ca.sin(psi)
    # Third column of R = Rz(psi) Ry(theta) Rx(phi): the body z axis in the world frame.
    body_z = ca.vertcat(cpsi * sth * cphi + spsi * sphi, spsi * sth * cphi - cpsi * sphi,
                        cth * cphi)
    accel = body_z * u[0] / mass - ca.vertcat(0, 0, gravity)
    # Euler angle rates from body rates (p, q, r).
    rates = ca.vertcat(u[1] + sphi * ca.tan(theta) * u[2] + cphi * ca.tan(theta) * u[3],
                       cphi * u[2] - sphi * u[3],
                       (sphi * u[2] + cphi * u[3]) / cth)
    xdot = ca.vertcat(x[3:6], accel, rates)
    f, step, jac = _discretise(x, u, xdot, dt, substeps)
    inf = np.inf
    return RobotModel(
        name="quadrotor",
        state_names=("x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi"),
        state_units=("m", "m", "m", "m/s", "m/s", "m/s", "rad", "rad", "rad"),
        input_names=("thrust", "p", "q", "r"), input_units=("N", "rad/s", "rad/s", "rad/s"),
        input_lower=np.array([0.0, -rate_max, -rate_max, -rate_max]),
        input_upper=np.array([thrust_max, rate_max, rate_max, rate_max]),
        state_lower=np.array([-inf, -inf, 0.0, -inf, -inf, -inf, -tilt_max, -tilt_max, -inf]),
        state_upper=np.array([inf, inf, inf, inf, inf, inf, tilt_max, tilt_max, inf]),
        dynamics=f, step=step, step_jacobians=jac, dt=dt, radius=radius, v_max=v_max,
        params={"mass": mass, "gravity": gravity, "thrust_max": thrust_max,
                "tilt_max": tilt_max, "rate_max": rate_max, "altitude": altitude, **params},
        capabilities=Capabilities(heading_index=8, altitude_index=2,
                                  gauss_newton_hessian=True, velocity_index=3,
                                  first_move_filter="braking"))


# The one registry of kinematic models: a robot file's ``model`` names one of these.
_BUILDERS = {"differential_drive": differential_drive, "ackermann": ackermann,
             "quadrotor": quadrotor}
MODEL_NAMES = tuple(_BUILDERS)
_SKIP = {"length", "width", "a_max"}


def model_for_robot(robot, dt: float = 0.1) -> RobotModel:
    """The model of a :class:`~crover_opt.scenario.RobotSpec` (a ``models/robots`` file)."""
    params = {k: v for k, v in robot.params.items() if k not in _SKIP}
    extra = {k: v for k, v in robot.params.items() if k in _SKIP}
    with CASADI_LOCK:
        return _BUILDERS[robot.model](radius=robot.radius, v_max=robot.v_max, dt=dt,
                                      **params, **extra)

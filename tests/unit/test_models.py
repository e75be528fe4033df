"""Robot models: closed forms, a second integrator, finite-difference Jacobians, limits."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from crover_opt.micro.models import model_for_robot
from crover_opt.scenario import load_robot


@pytest.fixture(scope="module", params=["differential_drive", "ddr", "ackermann", "quadrotor"])
def model(request):
    return model_for_robot(load_robot(request.param), dt=0.1)


def test_named_states_inputs_and_limits(model):
    assert model.n_x == len(model.state_units) and model.n_u == len(model.input_units)
    assert model.state_names[:2] == ("x", "y")
    assert np.all(model.input_lower < model.input_upper)
    x0 = model.initial_state([1.0, 2.0])
    xs = model.simulate(x0, np.tile(model.hover_input(), (5, 1)))
    np.testing.assert_allclose(xs[-1], x0, atol=1e-12)  # at rest stays at rest


def test_rk4_against_cvodes(model):
    """The RK4 step against CasADi's adaptive CVODES integrator at tolerance 1e-12."""
    rng = np.random.default_rng(0)
    x = ca.SX.sym("x", model.n_x)
    u = ca.SX.sym("u", model.n_u)
    integ = ca.integrator("ref", "cvodes", {"x": x, "p": u, "ode": model.dynamics(x, u)},
                          0.0, model.dt, {"abstol": 1e-12, "reltol": 1e-12})
    for _ in range(5):
        x0 = model.initial_state(rng.uniform(-1, 1, 2), heading=rng.uniform(-3, 3))
        u0 = model.hover_input() + 0.5 * rng.uniform(model.input_lower, model.input_upper) \
            * (model.input_upper < np.inf)
        ref = np.asarray(integ(x0=x0, p=u0)["xf"]).ravel()
        got = np.asarray(model.step(x0, u0)).ravel()
        # RK4 with 4 substeps of 25 ms: local error O(h^5), about 1e-8 here.
        np.testing.assert_allclose(got, ref, atol=1e-7)


def test_differential_drive_arc_closed_form():
    m = model_for_robot(load_robot("differential_drive"), dt=0.1)
    v, w, th = 1.2, 0.8, 0.3
    got = np.asarray(m.step([0.0, 0.0, th], [v, w])).ravel()
    t = 0.1
    exact = [v / w * (np.sin(th + w * t) - np.sin(th)), -v / w * (np.cos(th + w * t) - np.cos(th)),
             th + w * t]
    np.testing.assert_allclose(got, exact, atol=1e-9)


def test_step_jacobians_against_finite_differences(model):
    rng = np.random.default_rng(1)
    x0 = model.initial_state([0.3, -0.2], heading=0.4)
    x0 = x0 + 0.05 * rng.normal(size=model.n_x)
    u0 = model.hover_input() + 0.05 * rng.normal(size=model.n_u)
    a, b = (np.asarray(j) for j in model.step_jacobians(x0, u0))
    h = 1e-6
    for i in range(model.n_x):
        e = np.zeros(model.n_x)
        e[i] = h
        col = (np.asarray(model.step(x0 + e, u0)) - np.asarray(model.step(x0 - e, u0))).ravel()
        np.testing.assert_allclose(a[:, i], col / (2 * h), atol=1e-7)
    for i in range(model.n_u):
        e = np.zeros(model.n_u)
        e[i] = h
        col = (np.asarray(model.step(x0, u0 + e)) - np.asarray(model.step(x0, u0 - e))).ravel()
        np.testing.assert_allclose(b[:, i], col / (2 * h), atol=1e-7)


def test_ackermann_turns_with_the_bicycle_rate():
    m = model_for_robot(load_robot("ackermann"), dt=0.1)
    delta = 0.3
    xs = m.simulate([0, 0, 0, delta], np.tile([0.1, 0.0], (50, 1)))
    # Constant speed and steering: yaw rate v tan(delta) / L, exactly.
    assert xs[-1, 2] == pytest.approx(5.0 * 0.1 * np.tan(delta) / 0.175, rel=1e-12)


def test_quadrotor_tilt_accelerates_sideways():
    m = model_for_robot(load_robot("quadrotor"), dt=0.1)
    x0 = m.initial_state([0, 0])
    x0[7] = 0.1  # pitch 0.1 rad
    hover = m.params["mass"] * m.params["gravity"] / np.cos(0.1)
    xs = m.simulate(x0, np.tile([hover, 0, 0, 0], (10, 1)))
    assert xs[-1, 2] == pytest.approx(0.6, abs=1e-9)          # altitude held
    assert xs[-1, 3] == pytest.approx(9.81 * np.tan(0.1) * 1.0, rel=1e-9)  # vx = g tan(theta) t


def test_unicycle_rollout_matches_the_casadi_step_and_jacobians():
    """The compiled differential-drive rollout of the fast DMPC against the model's own
    CasADi RK4 step and step Jacobians, chained by hand (S_{k+1} = A S_k + B E_k)."""
    from crover_opt.micro.models import unicycle_rollout

    m = model_for_robot(load_robot("differential_drive"), dt=0.1)
    rng = np.random.default_rng(3)
    r, n = 7, 9
    blocks = np.array([0, 1, 2, 2, 2, 3, 3, 3, 3])
    x0 = np.c_[rng.uniform(-5, 5, (r, 2)), rng.uniform(-np.pi, np.pi, r)]
    u = np.stack([rng.uniform(m.input_lower, m.input_upper) for _ in range(r * n)])
    u = u.reshape(r, n, 2)
    xs, sens = unicycle_rollout(x0, u, m.dt, int(m.params["substeps"]), blocks, 4)
    for i in range(r):
        x, s = x0[i], np.zeros((3, 8))
        for k in range(n):
            a, b = (np.asarray(v) for v in m.step_jacobians(x, u[i, k]))
            x = np.asarray(m.step(x, u[i, k])).ravel()
            s = a @ s
            s[:, 2 * blocks[k]:2 * blocks[k] + 2] += b
            np.testing.assert_allclose(xs[i, k + 1], x, atol=1e-12)
            np.testing.assert_allclose(sens[i, k], s, atol=1e-12)
    with pytest.raises(ValueError, match="expected"):
        unicycle_rollout(x0[:, :2], u, m.dt, 4, blocks, 4)


def test_step_many_matches_the_casadi_step_for_every_model():
    """RobotModel.step_many (the compiled closed form for differential drive, the mapped
    CasADi step otherwise) against the model's own CasADi RK4 step, robot by robot."""
    from crover_opt.micro.models import unicycle_step

    rng = np.random.default_rng(5)
    for name in ("differential_drive", "ackermann", "quadrotor"):
        m = model_for_robot(load_robot(name), dt=0.1)
        r = 9
        x0 = np.stack([m.initial_state(rng.uniform(-5, 5, 2), rng.uniform(-np.pi, np.pi))
                       for _ in range(r)])
        x0 += rng.normal(0.0, 0.05, x0.shape)
        u = rng.uniform(m.input_lower, m.input_upper, (r, m.n_u))
        moved = m.step_many(x0, u)
        for i in range(r):
            expected = np.asarray(m.step(x0[i], u[i])).ravel()
            np.testing.assert_allclose(moved[i], expected, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="expected"):
        unicycle_step(np.zeros((2, 2)), np.zeros((2, 2)), 0.1, 4)

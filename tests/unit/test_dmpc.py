"""Exact DMPC (eq. 12): each model follows a figure-eight; the collision rows hold."""

from __future__ import annotations

import numpy as np
import pytest

from crover_opt.micro.dmpc import DMPCConfig, ExactDMPC
from crover_opt.micro.models import model_for_robot
from crover_opt.scenario import load_robot


def figure_eight(amplitude, speed):
    """Gerono's lemniscate x = A sin(wt), y = A sin(wt) cos(wt), peak speed about 1.4 A w."""
    w = speed / amplitude

    def at(t):
        t = np.atleast_1d(t)
        return np.c_[amplitude * np.sin(w * t), amplitude * np.sin(w * t) * np.cos(w * t)]

    return at


def track(name, amplitude, speed, steps):
    model = model_for_robot(load_robot(name), dt=0.1)
    ref = figure_eight(amplitude, speed)
    x = model.initial_state([0.0, 0.0], heading=np.pi / 4)  # the curve's heading at t = 0
    ctl = ExactDMPC(model)
    errors, times, failures = [], [], 0
    for k in range(steps):
        t = k * model.dt
        sol = ctl.solve(x, ref(t + model.dt * np.arange(1, ctl.cfg.horizon + 1)))
        failures += not sol.success
        x = np.asarray(model.step(x, sol.u)).ravel()
        errors.append(np.linalg.norm(x[:2] - ref(t + model.dt)[0]))
        times.append(sol.time_s)
    return np.array(errors), np.array(times), failures


@pytest.mark.parametrize("name,amplitude,speed,steps,rms_tol", [
    # peak speeds 1.4 A w below each robot's v_max; tolerances are what the bounded inputs
    # allow at the lemniscate's tips, measured with margin
    ("differential_drive", 3.0, 0.8, 300, 0.01),
    ("ddr", 1.0, 0.1, 300, 0.01),
    ("ackermann", 1.5, 0.06, 300, 0.05),
    ("quadrotor", 1.0, 0.2, 100, 0.01),
])
def test_figure_eight_tracking(name, amplitude, speed, steps, rms_tol):
    errors, _, failures = track(name, amplitude, speed, steps)
    assert failures == 0
    assert np.sqrt(np.mean(errors[20:] ** 2)) < rms_tol


def test_obstacle_rows_hold_and_the_robot_stops_at_the_wall():
    model = model_for_robot(load_robot("differential_drive"), dt=0.1)
    ctl = ExactDMPC(model)
    x = model.initial_state([0.0, 0.0], heading=0.0)
    wall = (np.array([[1.0, 0.0]]), np.array([2.0 - model.radius]))  # x <= 1.88
    for _ in range(60):
        sol = ctl.solve(x, np.tile([5.0, 0.0], (16, 1)), obstacles=wall)
        assert sol.slack <= 1e-6
        assert np.all(sol.states[1:, 0] <= 2.0 - model.radius + 1e-6)
        x = np.asarray(model.step(x, sol.u)).ravel()
    assert 1.8 < x[0] <= 2.0 - model.radius + 1e-6


def test_orca_row_limits_the_first_velocity():
    model = model_for_robot(load_robot("differential_drive"), dt=0.1)
    ctl = ExactDMPC(model)
    x = model.initial_state([0.0, 0.0], heading=0.0)
    orca = (np.array([[1.0, 0.0]]), np.array([0.3]))  # v_x <= 0.3 m/s
    sol = ctl.solve(x, np.tile([5.0, 0.0], (16, 1)), orca=orca)
    first_velocity = (sol.states[1, :2] - sol.states[0, :2]) / model.dt
    assert first_velocity[0] <= 0.3 + 1e-6
    assert sol.slack <= 1e-6


@pytest.mark.parametrize("states", [15, pytest.param(30, marks=pytest.mark.slow)])
def test_gauss_newton_hessian_reaches_the_exact_hessians_answer(states):
    """The quadrotor's default (the cost's Hessian only) against the exact Hessian of the
    Lagrangian: the same KKT point at states along a figure-eight, with a wall row (both
    solved to a tight tolerance: at the default 1e-6 the weakly weighted last inputs of the
    horizon differ by up to 5e-4; at 1e-12, with the altitude terms of the flying robot,
    the weakly weighted yaw rate of the first input differs by up to 4e-6 rad/s)."""
    model = model_for_robot(load_robot("quadrotor"), dt=0.1)
    cost = ExactDMPC(model, DMPCConfig(tol=1e-12))
    exact = ExactDMPC(model, DMPCConfig(hessian="exact", tol=1e-12))
    assert cost.hessian == "cost" and exact.hessian == "exact"
    ref = figure_eight(1.0, 0.2)
    wall = (np.array([[0.0, 1.0]]), np.array([0.15]))          # y <= 0.15
    x = model.initial_state([0.0, 0.0])
    for k in range(states):     # the wall row binds within the first 15 (make test)
        r = ref(k * 0.1 + 0.1 * np.arange(1, 17))
        a, b = cost.solve(x, r, obstacles=wall), exact.solve(x, r, obstacles=wall)
        assert a.success and b.success and not a.fallback
        # thrust and the roll and pitch rates, which the cost and the dynamics weigh, as
        # before the altitude terms; the yaw rate r (input 3), which moves nothing but the
        # heading, is determined by the small input weights alone: to 1e-5 rad/s
        yaw = model.input_names.index("r")
        others = [i for i in range(model.n_u) if i != yaw]
        np.testing.assert_allclose(a.inputs[:, others], b.inputs[:, others], atol=1e-6)
        np.testing.assert_allclose(a.inputs[:, yaw], b.inputs[:, yaw], atol=1e-5)
        x = np.asarray(model.step(x, a.u)).ravel()


def test_a_failed_gauss_newton_solve_is_answered_by_the_exact_hessian():
    model = model_for_robot(load_robot("quadrotor"), dt=0.1)
    starved = ExactDMPC(model, DMPCConfig(hessian="cost", max_iter_cost=1))
    exact = ExactDMPC(model, DMPCConfig(hessian="exact"))
    x = model.initial_state([0.0, 0.0])
    ref = np.c_[np.linspace(0.05, 0.8, 16), np.zeros(16)]
    a, b = starved.solve(x, ref), exact.solve(x, ref)
    assert a.fallback and a.success
    np.testing.assert_allclose(a.inputs, b.inputs, atol=1e-9)
    with pytest.raises(ValueError, match="hessian"):
        ExactDMPC(model, DMPCConfig(hessian="bfgs"))


def test_warm_multipliers_reach_the_cold_answer_in_fewer_iterations():
    """The last solve's constraint multipliers as Ipopt's starting duals change its path,
    not its answer: the quadrotor along a figure-eight with a wall row, each state solved
    by a warm and a cold controller (to 1e-10), the same inputs; fewer iterations in all."""
    model = model_for_robot(load_robot("quadrotor"), dt=0.1)
    warm = ExactDMPC(model, DMPCConfig(tol=1e-10))
    cold = ExactDMPC(model, DMPCConfig(tol=1e-10, warm_multipliers=False))
    ref = figure_eight(1.0, 0.2)
    wall = (np.array([[0.0, 1.0]]), np.array([0.15]))          # y <= 0.15
    x = model.initial_state([0.0, 0.0])
    iterations = {"warm": 0, "cold": 0}
    for k in range(20):
        r = ref(k * 0.1 + 0.1 * np.arange(1, 17))
        a, b = warm.solve(x, r, obstacles=wall), cold.solve(x, r, obstacles=wall)
        assert a.success and b.success
        iterations["warm"] += warm._fn.stats()["iter_count"]
        iterations["cold"] += cold._fn.stats()["iter_count"]
        np.testing.assert_allclose(a.inputs, b.inputs, atol=1e-5)
        x = np.asarray(model.step(x, b.u)).ravel()
    assert not np.any(cold._multipliers) and np.any(warm._multipliers)
    assert iterations["warm"] < iterations["cold"], iterations


def test_a_solve_that_fails_from_warm_multipliers_is_solved_again_from_zero_duals():
    """The recovery path: Ipopt not converging from the last solve's multipliers gets the
    same problem once more from zero duals (before the exact-Hessian fall-back)."""
    model = model_for_robot(load_robot("differential_drive"), dt=0.1)
    ctl = ExactDMPC(model, DMPCConfig(tol=1e-10))
    x = model.initial_state([0.0, 0.0], heading=0.0)
    ref = np.tile([1.0, 0.0], (16, 1))
    first = ctl.solve(x, ref)
    assert first.success and np.any(ctl._multipliers)
    real, seen = ctl._fn, []

    class FailsWhenWarm:
        def __call__(self, *args):
            seen.append(np.array(args[-1]))
            self.ok = not np.any(args[-1])
            return real(*args)

        def stats(self):
            return {**real.stats(), "success": self.ok}

    ctl._fn = FailsWhenWarm()   # (the exact Hessian: no Gauss-Newton fall-back)
    again = ctl.solve(x, ref)
    assert len(seen) == 2 and np.any(seen[0]) and not np.any(seen[1])
    assert again.success and not again.fallback
    # the same problem (the rate term from the input applied last) solved by a cold
    # controller: the same optimum (both to 1e-10: at the default 1e-6 the weakly weighted
    # late inputs of the horizon differ by some 1e-5)
    cold = ExactDMPC(model, DMPCConfig(tol=1e-10, warm_multipliers=False))
    cold.applied(first.u)
    np.testing.assert_allclose(again.inputs, cold.solve(x, ref).inputs, atol=1e-5)

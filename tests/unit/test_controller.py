"""The whole control step of the swarm (micro/controller.py) on the classic ORCA tests."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pytest

from crover_opt.micro.controller import SwarmController
from crover_opt.micro.models import model_for_robot
from crover_opt.scenario import load_robot


class Exchange(NamedTuple):
    """What an antipodal exchange measured."""

    worst: float                # smallest clearance between two robots over the run (m)
    arrived: float              # share of robots within 0.5 m of their goal at the end
    failures: int               # solver failures
    accel_breaks: int           # robot-steps whose speed changed beyond a_max dt
    first_arrival: np.ndarray   # each robot's first time within 0.5 m of its goal (inf: never)
    driven: np.ndarray          # each robot's distance driven (m)


def exchange(n_robots, circle_radius, steps, bias=0.3, config=None, plan_every=None):
    """Differential-drive robots on a circle drive to their antipodes through the centre.

    The waypoints head for the goal turned ``bias`` radians to the right while the goal is
    more than 2 m away (the right-hand rule that breaks the perfect symmetry, the role of
    the random perturbation in RVO2's examples): without it every robot reaches the centre
    at once and all of them stop there, safely and for ever.  With ``plan_every`` = k the
    first waypoint sits on the robot every k steps, as at the start of each macro step of
    the closed loop (the APF waypoints start where the robots are).
    """
    model = model_for_robot(load_robot("differential_drive"), dt=0.1)
    angle = 2 * np.pi * np.arange(n_robots) / n_robots
    start = circle_radius * np.c_[np.cos(angle), np.sin(angle)]
    goal = -start
    x = np.c_[start, angle + np.pi]                     # facing the centre
    ctl = SwarmController(model, n_robots, [], config=config)
    v = np.zeros((n_robots, 2))
    worst, failures, breaks = np.inf, 0, 0
    first_arrival, driven = np.full(n_robots, np.inf), np.zeros(n_robots)
    step_all = model.step.map(n_robots)
    for step in range(steps):
        inside = np.linalg.norm(x[:, :2] - goal, axis=1) < 0.5
        first_arrival[inside & np.isinf(first_arrival)] = step * model.dt
        if inside.all():
            break                                        # all arrived: nothing moves now
        to_goal = goal - x[:, :2]
        dist = np.linalg.norm(to_goal, axis=1, keepdims=True)
        turn = np.where(dist[:, 0] > 2.0, -bias, 0.0)
        c, s = np.cos(turn), np.sin(turn)
        to_goal = np.c_[c * to_goal[:, 0] - s * to_goal[:, 1],
                        s * to_goal[:, 0] + c * to_goal[:, 1]]
        reach = np.minimum(dist, model.v_max * model.dt * np.arange(1, 17)[None, :])
        refs = x[:, None, :2] + (to_goal / np.maximum(dist, 1e-9))[:, None] * reach[..., None]
        if plan_every is not None and step % plan_every == 0:
            refs[:, 0] = x[:, :2]
        u, report = ctl.step(x, v, refs)
        failures += report.failures
        breaks += report.accel_breaks
        new = np.asarray(step_all(x.T, u.T)).T
        driven += np.linalg.norm(new[:, :2] - x[:, :2], axis=1)
        v = (new[:, :2] - x[:, :2]) / model.dt
        x = new
        d = np.linalg.norm(x[:, None, :2] - x[None, :, :2], axis=2)
        d[np.diag_indices(n_robots)] = np.inf
        worst = min(worst, d.min() - 2 * model.radius)
    arrived = np.linalg.norm(x[:, :2] - goal, axis=1) < 0.5
    first_arrival[arrived & np.isinf(first_arrival)] = steps * model.dt   # on the last move
    return Exchange(worst, float(arrived.mean()), failures, breaks, first_arrival, driven)


@pytest.mark.parametrize("n_robots,circle_radius,steps", [
    (2, 3.0, 80),       # head-on
    (4, 3.0, 80),       # four robots crossing
    (100, 12.0, 1200),  # the ORCA papers' 100-robot circle, 120 s
])
def test_antipodal_exchange_without_contact(n_robots, circle_radius, steps):
    worst, arrived, failures, *_ = exchange(n_robots, circle_radius, steps)
    assert worst >= 0.0                    # zero contact
    assert failures == 0
    # Issue 16's target: 90 % of the 100 within 120 s (measured: all of them by 50 s with
    # the right-hand rule of ControlConfig.detour_angle; without it, before a_max was kept,
    # 37 % and a ring standing still around the centre; with perfectly symmetric waypoints
    # 0 %: test_symmetric_exchange_jams_without_detours_and_not_with_them).
    assert arrived >= (0.9 if n_robots == 100 else 1.0)


def test_crowd_keeps_room_to_brake_before_neighbours():
    """ControlConfig.pair_braking_room: in the 100-robot exchange a robot keeps its move
    plus its braking distance on its side of every close neighbour's gap, so it seldom has
    to stop beyond a_max dt (measured: 2 such robot-steps with it, 38 without; all arrive
    in both, without contact; scripts/crowd_braking.py gives the table)."""
    from crover_opt.micro.controller import ControlConfig

    with_room = exchange(100, 12.0, 1200)
    without = exchange(100, 12.0, 1200, config=ControlConfig(pair_braking_room=False))
    for run in (with_room, without):
        assert run.worst >= 0.0 and run.failures == 0 and run.arrived == 1.0
    assert without.accel_breaks >= 20
    assert with_room.accel_breaks <= without.accel_breaks / 4


def test_crossing_jam_breaks_when_plans_come_faster_than_blocked_after():
    """Four robots crossing with straight waypoints (perfect symmetry) press at each other
    for good without the right-hand rule; with it they pass, also when a new plan puts the
    first waypoint on the robot every 1.4 s, under ``blocked_after`` (narrow_passages' macro
    step: the rule's timer was reset by each such plan and never fired, and 48 robots
    stood jammed at a passage mouth from 40 s to the 300 s bound)."""
    from crover_opt.micro.controller import ControlConfig

    _, arrived, *_ = exchange(4, 3.0, 400, bias=0.0, plan_every=14,
                             config=ControlConfig(detour_angle=None))
    assert arrived == 0.0
    worst, arrived, failures, *_ = exchange(4, 3.0, 400, bias=0.0, plan_every=14)
    assert worst >= 0.0 and failures == 0
    assert arrived == 1.0


@pytest.mark.slow
def test_symmetric_exchange_jams_without_detours_and_not_with_them():
    """The cause of the jam: with waypoints straight at the antipodes (no bias: perfect
    symmetry) the 100 robots press into a ring around the centre, each held still by its
    buffered-Voronoi rows in the first-move filter, for good (measured: 0 % arrive in
    120 s); with the right-hand rule (ControlConfig.detour_angle) all of them arrive.
    (With the 0.3 rad bias and a_max kept, 95 % arrive even without it.)"""
    from crover_opt.micro.controller import ControlConfig

    worst, arrived, *_ = exchange(100, 12.0, 1200, bias=0.0,
                                 config=ControlConfig(detour_angle=None))
    assert worst >= 0.0
    assert arrived < 0.1
    worst, arrived, failures, *_ = exchange(100, 12.0, 1200, bias=0.0)
    assert worst >= 0.0 and failures == 0
    assert arrived >= 0.9


def _car_facing_wall(recovery: bool, behind_wall: bool = False, solver: str = "auto"):
    from crover_opt.geometry import Polygon
    from crover_opt.micro.controller import ControlConfig

    model = model_for_robot(load_robot("ackermann"), dt=0.1)
    walls = [Polygon.from_vertices([[0.3, -2], [1.0, -2], [1.0, 2], [0.3, 2]])]
    if behind_wall:
        walls.append(Polygon.from_vertices([[-0.6, -2], [-0.3, -2], [-0.3, 2], [-0.6, 2]]))
    ctl = SwarmController(model, 1, walls,
                          config=ControlConfig(recovery=recovery, solver=solver))
    x = np.array([[0.0, 0.0, 0.0, 0.0]])             # facing +x, the wall 0.3 m ahead
    ref = np.tile([[1.5, 0.4]], (1, ctl.horizon, 1))  # a target beyond the wall, up-left
    return model, ctl, x, ref


def test_stuck_car_backs_up_with_wheels_turned_away():
    model, ctl, x, ref = _car_facing_wall(recovery=True)
    started, inputs = [], []
    for _ in range(40):
        u, report = ctl.step(x, np.zeros((1, 2)), ref)   # the car is held where it is
        started.append(report.recoveries)
        inputs.append(u[0].copy())
    assert sum(started) == 1
    k = started.index(1)
    assert abs(k + 1 - ctl.cfg.stuck_after / model.dt) <= 1   # after stuck_after seconds
    # reversing: the speed ramps down by at most a_max dt per step, then goes backwards
    speeds = [v[0] for v in inputs[k - 1:]]
    assert np.all(np.abs(np.diff(speeds)) <= model.speed_step + 1e-12)
    back = next(j for j in range(k, len(inputs)) if inputs[j][0] < 0)
    assert back - k <= int(np.ceil((speeds[0] + 0.6 * model.v_max) / model.speed_step))
    # the reference lies to the left (heading error > 0): backing up, the wheels turn right
    assert inputs[back][1] < 0


def test_exact_dmpc_car_keeps_a_max_after_reversing():
    """The exact DMPC's first move of a car keeps within a_max dt of the speed applied last
    step: after the reversing manoeuvre (-0.6 v_max) its first forward move is at most
    a_max dt faster.  (Its a_max row starts from its own last answer: agv_lab's cars
    jumped from -0.06 to +0.1 m/s in one step.)"""
    model, ctl, x, ref = _car_facing_wall(recovery=True, solver="exact")
    speeds = []
    for _ in range(80):
        u, report = ctl.step(x, np.zeros((1, 2)), ref)   # the car is held where it is
        speeds.append(u[0, 0])
    speeds = np.array(speeds)
    assert speeds.min() < -0.5 * model.v_max            # it reversed
    assert np.any(speeds[np.argmin(speeds):] > 0)       # and went forward again after
    assert np.abs(np.diff(speeds)).max() <= model.speed_step + 1e-12


def test_no_recovery_when_disabled_and_reversing_stays_safe():
    model, ctl, x, ref = _car_facing_wall(recovery=False)
    for _ in range(40):
        u, report = ctl.step(x, np.zeros((1, 2)), ref)
        assert report.recoveries == 0
    # with a wall right behind, the filter lets no reverse move through it
    model, ctl, x, ref = _car_facing_wall(recovery=True, behind_wall=True)
    for _ in range(80):
        u, _ = ctl.step(x, np.zeros((1, 2)), ref)
        x = np.asarray(model.step(x[0], u[0])).T
        assert -0.3 + model.radius <= x[0, 0] <= 0.3 - model.radius + 1e-9


def _quadrotor_answering(slack, answer, speed=0.2, pitch=0.3):
    """One quadrotor (exact DMPC), tilted ``pitch`` rad and moving at ``speed`` m/s along
    +x, whose DMPC answers ``answer`` with ``slack``; no neighbours or walls, so the
    braking filter has no rows but the speed bound."""
    from crover_opt.micro.controller import ControlConfig
    from crover_opt.micro.dmpc import DMPCSolution

    model = model_for_robot(load_robot("quadrotor"), dt=0.1)
    ctl = SwarmController(model, 1, [], config=ControlConfig(solver="exact"))
    x = model.initial_state([0.0, 0.0])
    x[3], x[7] = speed, pitch      # v_x, pitch: hover thrust accelerates it along +x
    n = ctl.horizon

    def solve(state, reference, **rows):
        return DMPCSolution(np.asarray(answer, float), np.tile(state, (n + 1, 1)),
                            np.tile(answer, (n, 1)), slack, True, 0.0)

    ctl._exact[0].solve = solve
    u, report = ctl.step(x[None], x[None, 3:5], np.zeros((1, n, 2)))
    return model, ctl, x, u[0], report


def test_exact_dmpc_quadrotor_is_not_given_hover_thrust_after_a_violated_row():
    """uav_lab with the exact DMPC: replacing a violated-row answer by hover thrust held
    the tilt, took quadrotors to 0.8 m/s and into contact (min d_ij -0.121 m).  The
    least-violating answer goes to the braking filter instead (as for the fast DMPC), and
    the next solve's rate term starts from the applied input.  (From rest at 0.1 rad, so
    that the answer keeps v_max: the filter blends an answer that would not toward the
    braking law, test_safety.)"""
    answer = np.array([0.2, 0.1, -1.0, 0.0])
    model, ctl, x, u, report = _quadrotor_answering(0.5, answer, speed=0.0, pitch=0.1)
    np.testing.assert_array_equal(u, answer)
    assert report.failures == 1                          # still counted
    np.testing.assert_array_equal(ctl._exact[0]._u_prev, u)


def test_exact_dmpc_quadrotor_brakes_after_a_failed_solve():
    model, ctl, x, u, report = _quadrotor_answering(np.inf, np.zeros(4))
    np.testing.assert_allclose(u, model.braking_input(x)[0])
    assert report.failures == 1
    # The braking law tilts back (hover thrust would hold the pitch and accelerate).
    braked, held = (np.asarray(model.step(x, v)).ravel() for v in (u, model.hover_input()))
    assert braked[7] < x[7] and braked[3] < held[3]


def test_exact_dmpc_car_slows_within_a_max_after_a_failed_solve():
    """A car at 0.1 m/s whose exact DMPC fails: the answer was hover (v = 0), a stop in one
    step where a_max dt = 0.05 m/s (agv_lab: 23 such steps in 8 macro steps).  It brakes by
    a_max dt per step instead, with no rows in the way, to rest in two steps."""
    from crover_opt.micro.controller import ControlConfig
    from crover_opt.micro.dmpc import DMPCSolution

    model = model_for_robot(load_robot("ackermann"), dt=0.1)
    ctl = SwarmController(model, 1, [], config=ControlConfig(solver="exact"))
    n, si = ctl.horizon, model.capabilities.speed_input_index
    step = model.speed_step
    assert step == pytest.approx(0.05)

    def failed(state, reference, **rows):
        return DMPCSolution(np.zeros(model.n_u), np.tile(state, (n + 1, 1)),
                            np.zeros((n, model.n_u)), np.inf, False, 0.0)

    ctl._exact[0].solve = failed
    ctl._speed[:] = 0.1                         # the speed applied last step
    x = model.initial_state([0.0, 0.0])[None]
    speeds = []
    for _ in range(3):
        u, report = ctl.step(x, np.zeros((1, 2)), np.zeros((1, n, 2)))
        speeds.append(u[0, si])
        assert report.failures == 1 and report.accel_breaks == 0
        x = np.asarray(model.step(x[0], u[0])).T
    np.testing.assert_allclose(speeds, [0.05, 0.0, 0.0], atol=1e-12)


def _robot_along_wall(turn_on_the_spot: bool, solver: str = "auto"):
    """scenario2's stuck robot (seed 1, alpha 0.3, 250 robots), alone: 0.01 m above a wall,
    facing along it (-x), its reference up and to the right (off the heading axis)."""
    from crover_opt.geometry import Polygon
    from crover_opt.micro.controller import ControlConfig

    model = model_for_robot(load_robot("differential_drive"), dt=0.1)
    wall = [Polygon.from_vertices([[-30, -40], [3, -40], [3, 0], [-30, 0]])]   # top y = 0
    ctl = SwarmController(model, 1, wall, config=ControlConfig(
        solver=solver, turn_on_the_spot=turn_on_the_spot))
    gap = ctl.obstacle_radius - 1e-4            # inside the margin: rows relaxed to "no closer"
    x = np.array([[0.0, gap, np.pi - 0.0146]])
    return model, ctl, x


def _drive(model, ctl, x, steps=60, speed_of_goal=1.1):
    """The robot follows a reference moving up-right at ``speed_of_goal``; its states."""
    from crover_opt.micro.safety import _moved

    direction = np.array([np.cos(0.56), np.sin(0.56)])
    times = model.dt * np.arange(1, ctl.horizon + 1)
    path, velocity, turns = [x[0].copy()], np.zeros((1, 2)), 0
    for j in range(steps):
        ref = ((2.0 + speed_of_goal * (j * model.dt + times))[:, None] * direction)[None] \
            + np.array([0.0, ctl.obstacle_radius])
        u, report = ctl.step(x, velocity, ref)
        turns += report.turns
        nxt = _moved(model, x, u)
        velocity = (nxt[:, :2] - x[:, :2]) / model.dt
        x = nxt
        path.append(x[0].copy())
    return np.array(path), turns


def test_lone_robot_at_rest_off_its_axis_turns_on_the_spot_and_leaves():
    """At rest, the positions predicted by the linearised DMPC do not depend on the turn
    rate: its QP keeps a robot whose reference lies off its axis where it is, for good
    (ControlConfig.turn_on_the_spot).  The turn keeps every row: the distance to the wall
    never shrinks while the robot stands within the margin, and no contact."""
    model, ctl, x = _robot_along_wall(turn_on_the_spot=True)
    path, turns = _drive(model, ctl, x)
    assert turns == 1
    assert np.linalg.norm(path[-1, :2] - path[0, :2]) > 2.0          # it left
    assert path[:, 1].min() >= x[0, 1] - 1e-9                        # never closer to the wall
    first = np.nonzero(np.abs(np.diff(path[:, 2])) > 1e-6)[0][0]
    # it stood for blocked_after seconds, then turned on the spot before it moved
    assert abs(first - ctl.cfg.blocked_after / model.dt) <= 2
    assert np.allclose(path[first + 1, :2], path[first, :2])


def test_lone_robot_at_rest_off_its_axis_stays_without_the_turn():
    """The fixed point itself: without the rule the fast DMPC's robot moves 7 mm forward,
    out of the margin, and then stands; the exact NLP (Ipopt, second-order) turns and
    backs away at once, without the rule (the reference this mechanism is checked
    against)."""
    model, ctl, x = _robot_along_wall(turn_on_the_spot=False)
    path, turns = _drive(model, ctl, x)
    assert turns == 0
    assert np.abs(path[5:] - path[5]).max() < 1e-6
    assert np.linalg.norm(path[-1, :2] - path[0, :2]) < 0.01
    model, ctl, x = _robot_along_wall(turn_on_the_spot=False, solver="exact")
    path, turns = _drive(model, ctl, x)
    assert np.linalg.norm(path[-1, :2] - path[0, :2]) > 2.0
    assert path[:, 1].min() >= x[0, 1] - 1e-9

"""The first-move filter: exact for differential drive, never an overlap when all keep it."""

from __future__ import annotations

import numpy as np
import pytest

from crover_opt.micro.models import model_for_robot
from crover_opt.micro.orca import neighbour_pairs
from crover_opt.micro.safety import filter_first_move
from crover_opt.scenario import load_robot


@pytest.fixture(scope="module")
def model():
    return model_for_robot(load_robot("differential_drive"), dt=0.1)


def _exact_move(model, x, u):
    return np.array([np.asarray(model.step(xi, ui)).ravel() for xi, ui in zip(x, u,
                                                                            strict=True)])


def test_filtered_moves_keep_every_polytope_row_exactly(model):
    """Random walls in front of robots: the exact RK4 move keeps n . p_1 <= b."""
    rng = np.random.default_rng(0)
    n = 200
    x = np.c_[rng.uniform(-5, 5, (n, 2)), rng.uniform(-np.pi, np.pi, n)]
    u = np.c_[rng.uniform(-1.5, 1.5, n), rng.uniform(-3, 3, n)]
    angle = rng.uniform(-np.pi, np.pi, n)
    normal = np.c_[np.cos(angle), np.sin(angle)]
    # each robot 0..10 cm inside its wall's free side: moving at full speed can cross it
    offset = np.einsum("ki,ki->k", normal, x[:, :2]) + rng.uniform(0.0, 0.1, n)
    owner = np.arange(n)
    out, changed, infeasible = filter_first_move(x, u, model, radius=model.radius,
                                                 obstacles=(owner, normal, offset))
    assert not infeasible.any()
    assert changed.any() and not changed.all()   # the test exercises both cases
    p1 = _exact_move(model, x, out)[:, :2]
    assert np.all(np.einsum("ki,ki->k", normal, p1) <= offset + 1e-12)
    np.testing.assert_array_equal(out[:, 1], u[:, 1])   # the turn rate is never touched
    # a kept speed is the planned one; a changed one is the nearest allowed (on the wall)
    np.testing.assert_allclose(out[~changed, 0], u[~changed, 0])
    np.testing.assert_allclose(np.einsum("ki,ki->k", normal, p1)[changed], offset[changed],
                               atol=1e-9)


def test_standing_still_is_always_allowed(model):
    """A robot already closer than the margin may not approach further, but may stay."""
    x = np.array([[0.0, 0.0, 0.0]])
    wall = (np.array([0]), np.array([[1.0, 0.0]]), np.array([-0.05]))  # x <= -0.05 violated
    out, _, infeasible = filter_first_move(x, np.array([[1.0, 0.0]]), model,
                                           radius=model.radius, obstacles=wall)
    assert not infeasible.any() and out[0, 0] <= 0.0


def _crowd_facing_centre(rng, n: int, disc_radius: float, min_gap: float) -> np.ndarray:
    """``n`` differential-drive states on a disc, centres more than ``min_gap`` apart
    (rejection sampling), each facing the disc's centre."""
    pts = []
    while len(pts) < n:
        p = rng.uniform(-disc_radius, disc_radius, 2)
        if np.linalg.norm(p) <= disc_radius and all(np.linalg.norm(p - q) > min_gap
                                                    for q in pts):
            pts.append(p)
    pts = np.array(pts)
    return np.c_[pts, np.arctan2(-pts[:, 1], -pts[:, 0])]


@pytest.mark.parametrize("seed", range(5))
def test_a_crowd_driven_at_each_other_never_overlaps(model, seed):
    """30 robots on a 3 m disc, every one driving full speed at the centre, turning at
    random: with the buffered-Voronoi rows alone no pair ever comes closer than 2 r."""
    rng = np.random.default_rng(seed)
    r = model.radius
    x = _crowd_facing_centre(rng, 30, 1.5, 2.05 * r)
    worst = np.inf
    for _ in range(60):
        u = np.c_[np.full(len(x), 1.5), rng.uniform(-3, 3, len(x))]
        pairs = neighbour_pairs(x[:, :2], 2 * r + 2.5 * 1.5 * model.dt)
        u, _, infeasible = filter_first_move(x, u, model, radius=r, pairs=pairs)
        assert not infeasible.any()
        x = _exact_move(model, x, u)
        d = np.linalg.norm(x[:, None, :2] - x[None, :, :2], axis=2)
        d[np.diag_indices(len(x))] = np.inf
        worst = min(worst, d.min() - 2 * r)
    assert worst >= -1e-12
    assert worst < 0.05   # they did press together: the rows were what kept them apart


def test_other_models_are_refused():
    quad = model_for_robot(load_robot("quadrotor"), dt=0.1)
    with pytest.raises(NotImplementedError, match="differential drive"):
        filter_first_move(np.zeros((1, 9)), np.zeros((1, 4)), quad, radius=0.1)


def test_speed_scaling_keeps_the_walls_of_ackermann_cars():
    """Ackermann: the exact move after the filter keeps every wall row; speeds only shrink."""
    from crover_opt.micro.safety import filter_by_speed_scaling

    car = model_for_robot(load_robot("ackermann"), dt=0.1)
    rng = np.random.default_rng(3)
    n = 100
    x = np.c_[rng.uniform(-2, 2, (n, 2)), rng.uniform(-np.pi, np.pi, n),
              rng.uniform(-0.4, 0.4, n)]
    u = np.c_[rng.uniform(-0.1, 0.1, n), rng.uniform(-0.7, 0.7, n)]
    angle = rng.uniform(-np.pi, np.pi, n)
    normal = np.c_[np.cos(angle), np.sin(angle)]
    offset = np.einsum("ki,ki->k", normal, x[:, :2]) + rng.uniform(0.0, 0.01, n)
    out, changed, infeasible = filter_by_speed_scaling(
        x, u, car, radius=car.radius, obstacles=(np.arange(n), normal, offset))
    assert not infeasible.any() and changed.any() and not changed.all()
    p1 = _exact_move(car, x, out)[:, :2]
    assert np.all(np.einsum("ki,ki->k", normal, p1) <= offset + 1e-12)
    assert np.all(np.abs(out[:, 0]) <= np.abs(u[:, 0]) + 1e-15)
    np.testing.assert_array_equal(out[:, 1], u[:, 1])


def test_stopping_distance_against_braking_step_by_step():
    from crover_opt.micro.safety import stopping_distance

    rng = np.random.default_rng(4)
    for v, step in zip(rng.uniform(-2, 2, 200), rng.uniform(0.01, 0.5, 200), strict=True):
        w, brute = abs(v), 0.0
        while w - step > 0:
            w -= step
            brute += w * 0.1
        assert stopping_distance(v, step, 0.1) == pytest.approx(brute, abs=1e-12)


def test_largest_extended_speed_is_the_largest_that_fits():
    """The closed-form inverse of "move plus braking path" against its definition: the
    speed fits (to the 1e-12 relative widening) and 1e-9 m/s more does not (unless at
    v_max), for reaches from behind the wall to beyond full speed, unit lengths from
    1e-6 to 1e15 moves, v_max a multiple of a_max dt, not, and below it, and against an
    80-step bisection of the same function."""
    from crover_opt.micro.safety import _largest_extended_speed

    rng = np.random.default_rng(7)
    n, step, dt = 20000, 0.05, 0.1
    length = dt * rng.uniform(0.5, 1.5, n) * rng.choice([1e-6, 1e-3, 1.0, 10.0, 1e6, 1e15], n)
    reach = np.r_[rng.uniform(-0.1, 3.0, n - 4), 0.0, 1e-15, np.inf, -np.inf]
    for v_max in (1.5, 1.37, 0.03):            # a multiple of the step, not, below it
        _check_largest_extended_speed(reach, length, v_max, step, dt)
    nan = _largest_extended_speed(np.array([np.nan]), np.array([dt]), 1.5, step, dt)
    assert nan[0] == 0.0                          # a NaN row: no move toward it


def _check_largest_extended_speed(reach, length, v_max, step, dt):
    from crover_opt.micro.safety import _largest_extended_speed, stopping_distance

    n = len(reach)

    def extended(v):
        return v + stopping_distance(v, step, dt) / length

    v = _largest_extended_speed(reach, length, v_max, step, dt)
    assert np.all((v >= 0) & (v <= v_max))
    finite = np.isfinite(reach)
    widened = reach + 1e-12 * (1 + np.abs(np.where(finite, reach, 0.0)))
    assert np.all((extended(v) <= widened) | ((reach < 0) & (v == 0)))
    inner = (v < v_max) & (reach >= 0)
    assert np.all(extended(np.minimum(v + 1e-9, v_max))[inner] > reach[inner])
    assert v[-2] == v_max and v[-1] == 0.0
    lo, hi = np.zeros(n), np.full(n, v_max)           # bisection, the old way
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        fits = extended(mid) <= widened
        lo, hi = np.where(fits, mid, lo), np.where(fits, hi, mid)
    np.testing.assert_allclose(v[finite], lo[finite], atol=1e-11)


@pytest.mark.parametrize("gap", [0.02, 0.05, 0.3])
def test_speed_scaling_brakes_within_a_max_before_a_wall(gap):
    """An Ackermann car at full speed toward a wall, its plan always 'full speed ahead':
    the filter (previous speed, a_max dt) slows it by at most a_max dt per step and it
    never crosses the wall, from any gap that leaves its stopping distance."""
    from crover_opt.micro.safety import filter_by_speed_scaling, stopping_distance

    car = model_for_robot(load_robot("ackermann"), dt=0.1)
    step = car.speed_step
    start_room = gap + car.v_max * car.dt + stopping_distance(car.v_max, step, car.dt)
    x = np.array([[-start_room, 0.0, 0.0, 0.0]])          # wall x <= 0 (the row's side)
    wall = (np.array([0]), np.array([[1.0, 0.0]]), np.array([0.0]))
    previous = np.array([car.v_max])
    speeds = []
    for _ in range(int(start_room / (car.v_max * car.dt)) + 10):   # until it stands
        out, _, infeasible = filter_by_speed_scaling(
            x, np.array([[car.v_max, 0.0]]), car, radius=car.radius, obstacles=wall,
            previous=previous, speed_step=step)
        assert not infeasible.any()
        assert abs(out[0, 0] - previous[0]) <= step + 1e-12
        x = np.asarray(car.step(x[0], out[0])).T
        assert x[0, 0] <= 1e-12
        previous = out[:, 0]
        speeds.append(out[0, 0])
    assert speeds[-1] == 0.0 and max(speeds) == car.v_max   # it drove, and braked


@pytest.mark.parametrize("gap", [0.0, 0.05, 0.2])
def test_quadrotor_braking_filter_never_crosses_a_wall(gap):
    """A quadrotor at v_max toward a wall, its plan always 'tilt further toward it': the
    braking filter's moves keep the wall row on the exact motion, from any gap that
    leaves the braking law's stopping distance (checked by the filter itself at the
    first step: a gap of 0 beyond it)."""
    from crover_opt.micro.safety import filter_by_braking

    quad = model_for_robot(load_robot("quadrotor"), dt=0.1)
    x = quad.initial_state([0.0, 0.0])
    x[3] = quad.v_max
    # where the filter's continuation (10 braking steps) ends from here, and how much
    # farther the braking law still drifts after it: the guarantee's stated residual
    probe = [x.copy()]
    for _ in range(40):
        probe.append(np.asarray(quad.step(probe[-1],
                                          quad.braking_input(probe[-1][None])[0])).ravel())
    wall_x = probe[10][0] + gap
    residual = probe[-1][0] - probe[10][0]
    assert 0 <= residual < 1e-3
    wall = (np.array([0]), np.array([[1.0, 0.0]]), np.array([wall_x]))
    push = quad.hover_input()
    push[2] = quad.params["rate_max"]           # pitch on, toward +x
    first_ok = None
    for _ in range(60):
        out, _, infeasible = filter_by_braking(x[None], push[None], quad, radius=quad.radius,
                                               obstacles=wall)
        first_ok = not infeasible[0] if first_ok is None else first_ok
        x = np.asarray(quad.step(x, out[0])).ravel()
        assert x[0] <= wall_x + residual + 1e-9
    assert first_ok
    assert np.linalg.norm(x[3:5]) < 0.05       # it was brought (nearly) to rest


@pytest.mark.parametrize("walls", [False, True])
def test_quadrotor_braking_filter_keeps_v_max(walls):
    """A quadrotor at v_max, its plan always 'pitch further along the velocity': with or
    without a hard row in reach, every move the filter lets through keeps the horizontal
    speed, read from the exact positions and from the velocity state, at most v_max
    (before, a plan passed unfiltered where no row was near, and a blend could overshoot
    the bound: 0.3005 m/s on uav_lab)."""
    from crover_opt.micro.safety import filter_by_braking

    quad = model_for_robot(load_robot("quadrotor"), dt=0.1)
    x = quad.initial_state([0.0, 0.0])
    x[3] = quad.v_max
    push = quad.hover_input()
    push[2] = quad.params["rate_max"]           # pitch on, toward +x: speeds up
    wall = (np.array([0]), np.array([[0.0, 1.0]]), np.array([quad.radius + 0.05])) \
        if walls else None                      # a wall beside the path (y <= r + 5 cm)
    unfiltered = np.asarray(quad.step(x, push)).ravel()
    assert np.linalg.norm(unfiltered[3:5]) > quad.v_max     # the plan alone breaks it
    for _ in range(30):
        out, _, _ = filter_by_braking(x[None], push[None], quad, radius=quad.radius,
                                      obstacles=wall)
        nxt = np.asarray(quad.step(x, out[0])).ravel()
        assert np.linalg.norm(nxt[:2] - x[:2]) <= quad.v_max * quad.dt + 1e-12
        assert np.linalg.norm(nxt[3:5]) <= quad.v_max + 1e-12
        x = nxt
    assert x[0] > 0.5 * quad.v_max * 30 * quad.dt        # it kept flying, not hovering


def test_quadrotor_braking_filter_keeps_the_altitude_band():
    """A quadrotor whose plan is 'full thrust' (climbs out of the DMPC's altitude band):
    with the band given, every state the filter lets it reach stays within the band of
    the flight altitude, on the exact motion; without it the same plan leaves the band
    (the check is what keeps it, not the plan)."""
    from crover_opt.micro.dmpc import DMPCConfig
    from crover_opt.micro.safety import filter_by_braking

    quad = model_for_robot(load_robot("quadrotor"), dt=0.1)
    band = DMPCConfig().altitude_band
    climb = quad.hover_input()
    climb[0] = quad.params["thrust_max"]
    heights = {}
    for keep in (True, False):
        x = quad.initial_state([0.0, 0.0])
        worst = 0.0
        for _ in range(40):
            out, _, _ = filter_by_braking(x[None], climb[None], quad, radius=quad.radius,
                                          altitude_band=band if keep else None)
            x = np.asarray(quad.step(x, out[0])).ravel()
            worst = max(worst, abs(x[2] - quad.altitude))
        heights[keep] = worst
    assert heights[False] > band                    # the plan alone leaves the band
    assert heights[True] <= band + 1e-12


def test_quadrotor_braking_law_holds_the_altitude_without_overshoot():
    """The braking law's altitude hold is critically damped: from a climb rate at the
    flight altitude the height rises once and returns without crossing below it (damped
    at 0.5, it overshot)."""
    quad = model_for_robot(load_robot("quadrotor"), dt=0.1)
    x = quad.initial_state([0.0, 0.0])
    x[5] = 0.2                                      # climbing at 0.2 m/s
    heights = []
    for _ in range(60):
        x = np.asarray(quad.step(x, quad.braking_input(x[None])[0])).ravel()
        heights.append(x[2] - quad.altitude)
    heights = np.array(heights)
    assert heights.max() > 0.0
    assert heights.min() >= -1e-3 * heights.max()   # no swing through the altitude
    assert abs(heights[-1]) < 0.1 * heights.max()   # and it settles


def test_quadrotor_braking_filter_band_for_a_robot_outside_it():
    """Two quadrotors in one call: one at the flight altitude, one above the band and
    climbing, both planning full thrust.  The batch answers as each robot alone (the
    candidates' layout), the robot outside the band is not left infeasible by the band
    (the full brake always passes it), and its move goes no farther from the flight
    altitude than the full brake's continuation would."""
    from crover_opt.micro.dmpc import DMPCConfig
    from crover_opt.micro.safety import filter_by_braking

    quad = model_for_robot(load_robot("quadrotor"), dt=0.1)
    band = DMPCConfig().altitude_band
    inside = quad.initial_state([0.0, 0.0])
    outside = quad.initial_state([3.0, 0.0])
    outside[2] += band + 0.03
    outside[5] = 0.3
    x = np.stack([inside, outside])
    climb = np.tile(quad.hover_input(), (2, 1))
    climb[:, 0] = quad.params["thrust_max"]
    out, _, infeasible = filter_by_braking(x, climb, quad, radius=quad.radius,
                                           altitude_band=band)
    for i in range(2):
        alone, _, alone_infeasible = filter_by_braking(x[i:i + 1], climb[i:i + 1], quad,
                                                       radius=quad.radius,
                                                       altitude_band=band)
        np.testing.assert_array_equal(out[i], alone[0])
        assert infeasible[i] == alone_infeasible[0]
    assert not infeasible.any()
    brake_peak, b = 0.0, outside.copy()
    for _ in range(10):
        b = np.asarray(quad.step(b, quad.braking_input(b[None])[0])).ravel()
        brake_peak = max(brake_peak, abs(b[2] - quad.altitude))
    assert brake_peak > band                        # the brake itself cannot keep the band
    moved = np.asarray(quad.step(outside, out[1])).ravel()
    assert abs(moved[2] - quad.altitude) <= brake_peak + 1e-12
    assert not np.array_equal(out[1], climb[1])     # the climb was not let through


@pytest.mark.parametrize("backwards", [False, True])
@pytest.mark.parametrize("gap", [0.0, 0.02, 0.3])
def test_first_move_filter_brakes_within_a_max_before_a_wall(model, gap, backwards):
    """A differential-drive robot at full speed toward a wall (forward, or reversing as on
    ddr_lab), its plan always 'full speed on': the filter (previous speed, a_max dt) slows
    it by at most a_max dt per step, it never crosses the wall, and it comes to rest,
    from any gap that leaves its move and stopping distance.  Without the stopping room
    it drove on at full speed to the last step and then had to jump (the old filter)."""
    from crover_opt.micro.safety import stopping_distance

    dmodel = model_for_robot(load_robot("ddr"), dt=0.1)               # ddr_lab's robot
    step = dmodel.speed_step
    v_max = dmodel.input_upper[0]
    sign = -1.0 if backwards else 1.0
    start_room = gap + v_max * dmodel.dt + stopping_distance(v_max, step, dmodel.dt)
    x = np.array([[-start_room, 0.0, 0.0]])                # wall x <= 0, heading +x
    wall = (np.array([0]), np.array([[sign, 0.0]]), np.array([0.0]))
    if backwards:
        x[0, 0] = start_room                               # wall -x <= 0 behind it
    previous = np.array([sign * v_max])
    speeds = []
    for _ in range(int(start_room / (v_max * dmodel.dt)) + 15):
        out, _, infeasible = filter_first_move(
            x, np.array([[sign * v_max, 0.0]]), dmodel, radius=dmodel.radius,
            obstacles=wall, previous=previous, speed_step=step)
        assert not infeasible.any()
        # to the rounding of positions and speeds (test_bounds' ROUNDING)
        assert abs(out[0, 0] - previous[0]) <= step + 1e-9
        x = _exact_move(dmodel, x, out)
        assert sign * x[0, 0] <= 1e-12                    # on the wall's side
        previous = out[:, 0]
        speeds.append(out[0, 0])
    assert abs(speeds[-1]) < 1e-9 and max(np.abs(speeds)) == pytest.approx(v_max)


def _head_on(model, braking: bool, steps: int = 40):
    """Two paper robots 3 m apart driving full speed at each other (their plans always
    'full speed on'): (a_max breaks, smallest gap less 2 r, final speeds)."""
    from crover_opt.micro.safety import stopping_distance

    s, v, r = model.speed_step, model.input_upper[0], model.radius
    contact = 2 * r + 2.5 * v * model.dt
    reach = 2 * r + 2 * (v * model.dt + stopping_distance(v, s, model.dt)) + 1e-9
    x = np.array([[-1.5, 0.0, 0.0], [1.5, 0.0, np.pi]])
    previous, breaks, worst = np.full(2, v), 0, np.inf
    for _ in range(steps):
        u, _, infeasible = filter_first_move(
            x, np.c_[np.full(2, v), np.zeros(2)], model, radius=r,
            pairs=neighbour_pairs(x[:, :2], contact), previous=previous, speed_step=s,
            braking_pairs=neighbour_pairs(x[:, :2], reach) if braking else None)
        assert not infeasible.any()
        breaks += int(np.sum(np.abs(u[:, 0] - previous) > s + 1e-9))
        previous = u[:, 0]
        x = _exact_move(model, x, u)
        worst = min(worst, np.linalg.norm(x[0, :2] - x[1, :2]) - 2 * r)
    return breaks, worst, previous


def test_pair_braking_room_brakes_within_a_max_head_on():
    """With the room to stop on each robot's side of the gap, two robots meeting head on
    slow down by at most a_max dt a step and come to rest touching at most; without it
    they drive on at full speed until the buffered-Voronoi row stops them in one step."""
    paper = model_for_robot(load_robot("differential_drive"), dt=0.1)  # a_max dt 0.3 m/s
    breaks, worst, final = _head_on(paper, braking=True)
    assert breaks == 0 and worst >= -1e-12 and np.all(np.abs(final) < 1e-9)
    breaks_old, worst_old, _ = _head_on(paper, braking=False)
    assert breaks_old == 2 and worst_old >= -1e-12          # the old filter's jump


@pytest.mark.parametrize("seed", range(3))
def test_pair_braking_room_keeps_the_crowd_apart(seed):
    """The crowd of test_a_crowd_driven_at_each_other_never_overlaps with a_max (the
    paper's robot, 3 m/s^2): the room to stop before neighbours never costs the hard
    rows' guarantee (no overlap), and it leaves fewer a_max breaks than without it."""
    paper = model_for_robot(load_robot("differential_drive"), dt=0.1)
    from crover_opt.micro.safety import stopping_distance

    s, v, r = paper.speed_step, paper.input_upper[0], paper.radius
    reach = 2 * r + 2 * (v * paper.dt + stopping_distance(v, s, paper.dt)) + 1e-9
    counts = []
    for braking in (False, True):
        rng = np.random.default_rng(seed)
        x = _crowd_facing_centre(rng, 30, 2.5, 3 * r)
        previous, breaks, worst = np.full(len(x), v), 0, np.inf
        for _ in range(60):
            u = np.c_[np.full(len(x), v), rng.uniform(-3, 3, len(x))]
            u, _, infeasible = filter_first_move(
                x, u, paper, radius=r, pairs=neighbour_pairs(x[:, :2], 2 * r + 2.5 * v * 0.1),
                previous=previous, speed_step=s,
                braking_pairs=neighbour_pairs(x[:, :2], reach) if braking else None)
            assert not infeasible.any()
            breaks += int(np.sum(np.abs(u[:, 0] - previous) > s + 1e-9))
            previous = u[:, 0]
            x = _exact_move(paper, x, u)
            d = np.linalg.norm(x[:, None, :2] - x[None, :, :2], axis=2)
            d[np.diag_indices(len(x))] = np.inf
            worst = min(worst, d.min() - 2 * r)
        assert worst >= -1e-12
        counts.append(breaks)
    assert counts[1] < counts[0]


def test_pair_braking_room_never_costs_the_room_before_a_wall():
    """A robot braking for a wall while a neighbour just ahead drives away at full speed
    (the pair's room to stop cannot be kept within a_max): the wall's room still is, and
    the robot brakes by a_max dt a step to rest at the wall, as without braking_pairs.
    (Review of f156b42: the pair rows once switched the wall's room off, two breaks.)"""
    from crover_opt.micro.safety import stopping_distance

    paper = model_for_robot(load_robot("differential_drive"), dt=0.1)
    s, v, r, dt = paper.speed_step, paper.input_upper[0], paper.radius, paper.dt
    wall_room = (v - s / 2) * dt + stopping_distance(v - s / 2, s, dt)
    wall = (np.array([0]), np.array([[1.0, 0.0]]), np.array([wall_room]))
    contact = 2 * r + 2.5 * v * dt
    reach = 2 * r + 2 * (v * dt + stopping_distance(v, s, dt)) + 1e-9
    runs = []
    for braking in (False, True):
        x = np.array([[0.0, 0.0, 0.0], [2 * r + 2 * (v * dt + 0.01), 0.0, 0.0]])
        previous, speeds = np.full(2, v), []
        for _ in range(30):
            u, _, _ = filter_first_move(
                x, np.c_[np.full(2, v), np.zeros(2)], paper, radius=r, obstacles=wall,
                pairs=neighbour_pairs(x[:, :2], contact), previous=previous, speed_step=s,
                braking_pairs=neighbour_pairs(x[:, :2], reach) if braking else None)
            speeds.append(u[0, 0])
            previous = u[:, 0]
            x = _exact_move(paper, x, u)
            assert x[0, 0] <= wall_room + 1e-12
        runs.append(np.array(speeds))
    for speeds in runs:
        assert np.all(np.abs(np.diff(np.r_[v, speeds])) <= s + 1e-9)
        assert abs(speeds[-1]) < 1e-9
    np.testing.assert_allclose(runs[1], runs[0], atol=1e-12)

"""The batched linearised DMPC prototype against the exact NLP."""

from __future__ import annotations

import numpy as np
import pytest

from crover_opt.micro.dmpc import ExactDMPC
from crover_opt.micro.fast_dmpc import FastDMPC
from crover_opt.micro.models import model_for_robot
from crover_opt.scenario import load_robot
from tests.unit.test_dmpc import figure_eight


@pytest.fixture(scope="module")
def model():
    return model_for_robot(load_robot("differential_drive"), dt=0.1)


def test_fast_and_exact_closed_loops_agree_on_a_figure_eight(model):
    ref = figure_eight(3.0, 0.8)
    exact, fast = ExactDMPC(model), FastDMPC(model, 1)
    xe = xf = model.initial_state([0.0, 0.0], heading=np.pi / 4)
    gap = 0.0
    for k in range(200):
        r = ref(k * 0.1 + 0.1 * np.arange(1, 17))
        xe = np.asarray(model.step(xe, exact.solve(xe, r).u)).ravel()
        xf = np.asarray(model.step(xf, fast.solve(xf[None], r[None]).u[0])).ravel()
        gap = max(gap, np.linalg.norm(xe[:2] - xf[:2]))
    assert gap < 5e-3  # metres, over 20 s of tracking


def test_batched_robots_are_independent(model):
    rng = np.random.default_rng(0)
    states = np.c_[rng.uniform(0, 10, (5, 2)), rng.uniform(-3, 3, 5)]
    refs = states[:, None, :2] + np.linspace(0.1, 1.2, 16)[None, :, None] * [1.0, 0.5]
    together = FastDMPC(model, 5).solve(states, refs).u
    alone = np.array([FastDMPC(model, 1).solve(states[i:i + 1], refs[i:i + 1]).u[0]
                      for i in range(5)])
    np.testing.assert_allclose(together, alone, atol=1e-9)


def test_input_box_holds(model):
    rng = np.random.default_rng(1)
    states = np.c_[rng.uniform(0, 10, (20, 2)), rng.uniform(-3, 3, 20)]
    refs = states[:, None, :2] + np.linspace(1, 30, 16)[None, :, None] * [1.0, 0.0]  # too fast
    sol = FastDMPC(model, 20).solve(states, refs)
    assert np.all(np.abs(sol.inputs[..., 0]) <= model.v_max + 1e-12)
    assert np.all(np.abs(sol.inputs[..., 1]) <= model.params["omega_max"] + 1e-12)


@pytest.mark.parametrize("name,amplitude,speed,steps,tol", [
    # measured gaps 0.65 mm and 3.2 mm over the long runs (make test-slow); the tolerances
    # leave a factor of about 3, and are the same for the first third of each run
    ("ackermann", 1.5, 0.06, 100, 2e-3),
    ("quadrotor", 1.0, 0.2, 50, 1e-2),
    pytest.param("ackermann", 1.5, 0.06, 300, 2e-3, marks=pytest.mark.slow),
    pytest.param("quadrotor", 1.0, 0.2, 150, 1e-2, marks=pytest.mark.slow),
])
def test_fast_and_exact_agree_for_the_other_models(name, amplitude, speed, steps, tol):
    model = model_for_robot(load_robot(name), dt=0.1)
    ref = figure_eight(amplitude, speed)
    exact, fast = ExactDMPC(model), FastDMPC(model, 1)
    xe = xf = model.initial_state([0.0, 0.0], heading=np.pi / 4)
    gap = 0.0
    for k in range(steps):
        r = ref(k * 0.1 + 0.1 * np.arange(1, 17))
        xe = np.asarray(model.step(xe, exact.solve(xe, r).u)).ravel()
        xf = np.asarray(model.step(xf, fast.solve(xf[None], r[None]).u[0])).ravel()
        gap = max(gap, np.linalg.norm(xe[:2] - xf[:2]))
    assert gap < tol
    if name == "quadrotor":
        assert abs(xf[2] - model.params["altitude"]) < 1e-3   # it holds its altitude


def test_ackermann_steering_bound_holds_on_a_sharp_turn():
    model = model_for_robot(load_robot("ackermann"), dt=0.1)
    fast = FastDMPC(model, 1)
    x = model.initial_state([0.0, 0.0], heading=0.0)
    worst = 0.0
    for _ in range(80):   # a waypoint behind and to the left: full lock wanted
        u = fast.solve(x[None], np.tile([-0.5, 1.0], (1, 16, 1))).u[0]
        x = np.asarray(model.step(x, u)).ravel()
        worst = max(worst, abs(x[3]))
    assert 0.9 * model.params["steering_max"] < worst   # the bound is reached ...
    assert worst <= model.params["steering_max"] + 1e-3  # ... and kept


def test_a_robot_with_contradictory_rows_brakes_and_is_counted(model):
    states = np.array([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]])
    refs = states[:, None, :2] + np.linspace(0.1, 1.6, 16)[None, :, None] * [1.0, 0.0]
    # Robot 0 must have v_x >= 1 and v_x <= -1 at once; robot 1 has no rows.
    orca = (np.array([0, 0]), np.array([[-1.0, 0.0], [1.0, 0.0]]), np.array([-1.0, -1.0]))
    sol = FastDMPC(model, 2).solve(states, refs, orca=orca)
    assert list(sol.braked) == [True, False] and sol.n_braked == 1
    np.testing.assert_array_equal(sol.u[0], [0.0, 0.0])
    # the free robot still drives toward its waypoints, as fast as a_max lets it from rest
    assert sol.u[1, 0] == pytest.approx(model.speed_step)


def test_soft_rows_trade_violation_against_their_price(model):
    """A wall x <= 0.5 between a robot and its reference: hard rows keep it out; soft rows
    let it through when violation is cheap and approach the hard answer when it is dear."""
    x0 = model.initial_state([0.0, 0.0], heading=0.0)[None]
    ref = np.c_[np.linspace(0.15, 2.4, 16), np.zeros(16)][None]
    wall = (np.array([0]), np.array([[1.0, 0.0]]), np.array([0.5]))

    def planned(weight):
        dmpc = FastDMPC(model, 1, soft_collision_weight=weight)
        return dmpc.solve(x0, ref, obstacles=wall).positions[0]

    hard = FastDMPC(model, 1).solve(x0, ref, obstacles=wall).positions[0]
    assert hard[:, 0].max() <= 0.5 + 1e-6
    assert planned(1e-3)[:, 0].max() > 1.0          # cheap violation: straight through
    dear = planned(1e6)
    assert dear[:, 0].max() <= 0.5 + 1e-3
    np.testing.assert_allclose(dear, hard, atol=5e-3)


def test_soft_rows_refuse_a_bad_price(model):
    with pytest.raises(ValueError, match="soft_collision_weight"):
        FastDMPC(model, 1, soft_collision_weight=0.0)


def _lexsort_padded(planes, r, m, key=None):
    """The rows per robot as the fast DMPC padded them before its compiled kernel: numpy's
    ``lexsort`` by owner, then ``key`` (default the offset; stable, NaN last), the first
    ``m`` kept."""
    owner, normal, offset = (np.asarray(a) for a in planes)
    c, b = np.zeros((r, m, 2)), np.full((r, m), 1.0)
    order = np.lexsort((offset if key is None else key, owner))
    owner, normal, offset = owner[order], normal[order], offset[order]
    rank = np.arange(len(owner)) - np.searchsorted(owner, np.arange(r))[owner]
    keep = rank < m
    c[owner[keep], rank[keep]] = normal[keep]
    b[owner[keep], rank[keep]] = offset[keep]
    return c, b


@pytest.mark.parametrize("ties", [False, True])
def test_padded_rows_keep_numpys_order(ties):
    """The compiled padding picks the same rows in the same order as numpy's lexsort,
    ties (kept in the order given) and NaN offsets included."""
    rng = np.random.default_rng(7)
    for _ in range(200):
        r, k, m = int(rng.integers(1, 30)), int(rng.integers(0, 200)), int(rng.integers(1, 12))
        owner = rng.integers(0, r, k)
        normal = rng.normal(size=(k, 2))
        offset = (rng.choice([0.0, 1.0, -1.0, np.nan, np.inf, 0.5], k) if ties
                  else rng.normal(size=k))
        want_c, want_b = _lexsort_padded((owner, normal, offset), r, m)
        got_c, got_b = FastDMPC._padded((owner, normal, offset), r, m)
        np.testing.assert_array_equal(got_c, want_c)
        np.testing.assert_array_equal(got_b, want_b)
        # Position rows: ranked by the room at the robots' points.
        at = rng.normal(scale=5.0, size=(r, 2))
        room = offset - np.einsum("ki,ki->k", normal, at[owner]) if k else offset
        want_c, want_b = _lexsort_padded((owner, normal, offset), r, m, key=room)
        got_c, got_b = FastDMPC._padded((owner, normal, offset), r, m, at=at)
        np.testing.assert_array_equal(got_c, want_c)
        np.testing.assert_array_equal(got_b, want_b)


def test_capped_position_rows_are_those_nearest_the_robot():
    """A robot at (199, 159) with more rows than the cap keeps the map's right and top
    edges (0.9 m of room) over far obstacles' rows whose raw offsets are smaller."""
    p = np.array([[199.0, 159.0]])
    normal = np.array([[1.0, 0.0], [0.0, 1.0]] + [[-1.0, 0.0]] * 6)
    offset = np.array([199.9, 159.9] + [-189.0 + j for j in range(6)])   # x >= 189 - j
    c, b = FastDMPC._padded((np.zeros(8, dtype=int), normal, offset), 1, 3, at=p)
    np.testing.assert_array_equal(b[0, :2], [199.9, 159.9])      # 0.9 m each: first
    assert b[0, 2] == -189.0              # then the nearest obstacle's row (10 m of room)
    np.testing.assert_array_equal(c[0], normal[[0, 1, 2]])


@pytest.mark.parametrize("m", [1, 2, 3, 8, 10])
def test_compiled_plane_rows_equal_numpys_products(m):
    """The compiled half-plane rows and bounds against numpy's stacked products, within
    the rounding of a two-term sum (one ulp of each term and of the sum: fused or not).
    On this project's machine they agree bit for bit (the kernels follow OpenBLAS's dgemm
    and dgemv, docs/perf_control_step.md); another BLAS may round the other way."""
    from crover_opt.micro.fast_dmpc import _plane_bounds, _plane_rows, _stacked

    rng = np.random.default_rng(m)
    r, n, nb = 300, 16, 10
    ssens = rng.standard_normal((r, n, 3, nb))
    psens = ssens[:, :, :2]
    p_bar = rng.standard_normal((r, n + 1, 3))[:, 1:, :2]
    c = rng.standard_normal((r, m, 2))
    b = rng.standard_normal((r, m))
    dt = 0.1
    head = rng.standard_normal((r, 3, nb))
    blocks = [head,
              _plane_rows(c, psens[:, :1], dt, lambda: (c @ psens[:, 0]) / dt),
              _plane_rows(c, psens, 1.0, lambda: (c[:, None] @ psens).reshape(r, n * m, nb))]
    expected = np.concatenate([head, (c @ psens[:, 0]) / dt,
                               (c[:, None] @ psens).reshape(r, n * m, nb)], axis=1)
    scale = np.concatenate([np.abs(head), (np.abs(c) @ np.abs(psens[:, 0])) / dt,
                            (np.abs(c)[:, None] @ np.abs(psens)).reshape(r, n * m, nb)], axis=1)
    eps = np.finfo(float).eps
    got = _stacked(blocks, r, nb)
    assert np.all(np.abs(got - expected) <= 4 * eps * scale)
    assert np.array_equal(got[:, :3], head)
    bounds = (b[:, None, :] - p_bar @ c.transpose(0, 2, 1)).reshape(r, n * m)
    bound_scale = (np.abs(b)[:, None, :] + np.abs(p_bar) @ np.abs(c).transpose(0, 2, 1)
                   ).reshape(r, n * m)
    assert np.all(np.abs(_plane_bounds(b, c, p_bar) - bounds) <= 4 * eps * bound_scale)


def test_tracking_terms_and_predicted_positions_against_numpy():
    """The compiled H = w P^T P + reg, g = w P^T resid and p_bar + P x against numpy's
    products of the same arrays, with the planar outputs and with an altitude row."""
    from crover_opt.micro.fast_dmpc import _predicted_positions, _tracking_terms

    rng = np.random.default_rng(11)
    r, n, nx, nb = 5, 7, 12, 10
    sens = rng.normal(size=(r, n, nx, nb))
    reg = rng.normal(size=(nb, nb))
    reg = reg @ reg.T
    for tracked in ([0, 1], [0, 1, 2]):
        idx = np.array(tracked, dtype=np.int64)
        resid = rng.normal(size=(r, n, len(idx)))
        h, g = _tracking_terms(sens, idx, resid, 3.0, reg)
        p = sens[:, :, idx].reshape(r, n * len(idx), nb)
        np.testing.assert_allclose(h, 3.0 * p.transpose(0, 2, 1) @ p + reg, rtol=1e-12,
                                   atol=1e-12)
        np.testing.assert_allclose(g, 3.0 * np.einsum("rki,rk->ri", p, resid.reshape(r, -1)),
                                   rtol=1e-12, atol=1e-12)
    x = rng.normal(size=(r, nb))
    p_bar = rng.normal(size=(r, n + 1, 3))[:, 1:, :2]
    np.testing.assert_allclose(_predicted_positions(p_bar, sens, x),
                               p_bar + np.einsum("rkaj,rj->rka", sens[:, :, :2], x),
                               rtol=1e-12, atol=1e-12)

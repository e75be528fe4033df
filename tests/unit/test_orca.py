"""ORCA: half-plane geometry and collision-free motion of holonomic robots."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import pdist

from crover_opt.micro.orca import (
    neighbour_pairs,
    orca_half_planes,
    orca_velocity,
    simulate_holonomic,
)


def min_clearance(history, radius):
    return min(pdist(frame).min() - 2 * radius for frame in history)


def test_half_plane_of_a_head_on_pair():
    """Two robots closing head-on: each must give up half the relative velocity's excess."""
    p = np.array([[0.0, 0.0], [4.0, 0.0]])
    v = np.array([[1.0, 0.0], [-1.0, 0.0]])
    planes = orca_half_planes(p, v, 0.5, tau=4.0, dt=0.1, pairs=neighbour_pairs(p, 10.0))
    np.testing.assert_allclose(np.linalg.norm(planes.normal, axis=1), 1.0)
    # The current velocities are not permitted (they collide within tau) ...
    assert np.all(np.einsum("ij,ij->i", planes.normal, v[planes.owner]) > planes.offset)
    # ... the reciprocal point (v + u/2) is on each boundary, and the two are symmetric.
    np.testing.assert_allclose(np.einsum("ij,ij->i", planes.normal, planes.point),
                               planes.offset, atol=1e-12)
    np.testing.assert_allclose(planes.point[0], -planes.point[1], atol=1e-12)


def test_velocity_respects_every_half_plane():
    rng = np.random.default_rng(0)
    p = rng.uniform(-3, 3, (8, 2))
    v = rng.uniform(-1, 1, (8, 2))
    planes = orca_half_planes(p, v, 0.2, tau=2.0, dt=0.1, pairs=neighbour_pairs(p, 20.0))
    for i in range(8):
        pts, dirs = planes.for_robot(i)
        vel, ok = orca_velocity(pts, dirs, np.array([1.0, 0.5]), 1.5)
        if ok:
            normal = np.c_[dirs[:, 1], -dirs[:, 0]]
            assert np.all(normal @ vel <= np.einsum("ij,ij->i", normal, pts) + 1e-9)
            assert np.linalg.norm(vel) <= 1.5 + 1e-12


def test_unconstrained_velocity_is_the_preferred_one():
    vel, ok = orca_velocity(np.zeros((0, 2)), np.zeros((0, 2)), np.array([3.0, 4.0]), 2.0)
    assert ok
    np.testing.assert_allclose(vel, [1.2, 1.6])


def test_two_robots_head_on():
    start = [[-5.0, 0.0], [5.0, 0.0]]
    hist, _ = simulate_holonomic(start, start[::-1], radius=0.5, v_max=1.0, steps=400)
    assert min_clearance(hist, 0.5) >= 0.0
    np.testing.assert_allclose(hist[-1], start[::-1], atol=1e-2)


def test_four_robots_crossing():
    start = [[-5.0, 0.0], [5.0, 0.0], [0.0, -5.0], [0.0, 5.0]]
    goals = [[5.0, 0.0], [-5.0, 0.0], [0.0, 5.0], [0.0, -5.0]]
    hist, _ = simulate_holonomic(start, goals, radius=0.5, v_max=1.0, steps=600)
    assert min_clearance(hist, 0.5) >= 0.0
    np.testing.assert_allclose(hist[-1], goals, atol=1e-2)


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=(
    "plain ORCA cannot keep this one: all 100 robots meet in the centre, a quarter of the "
    "linear programs are infeasible and the least-violation fallback lets discs overlap by "
    "~0.2 m. The reference C++ RVO2 library (pyrvo 0.4.3, checked by hand, not a test "
    "dependency) overlaps by 0.20-0.24 m on the same setups (circle radius 15-40 m); ours "
    "by 0.22-0.28 m. The DMPC's obstacle and ORCA rows, not ORCA alone, must give zero "
    "contact."))
def test_100_robots_antipodal_circle():
    angles = np.linspace(0, 2 * np.pi, 100, endpoint=False)
    start = 15.0 * np.c_[np.cos(angles), np.sin(angles)]
    hist, infeasible = simulate_holonomic(start, -start, radius=0.3, v_max=1.5, steps=1500)
    assert min_clearance(hist, 0.3) >= 0.0
    np.testing.assert_allclose(hist[-1], -start, atol=5e-2)


def test_half_planes_are_collision_free_pairwise():
    """ORCA's defining property: velocities in both half-planes keep the pair apart for tau."""
    rng = np.random.default_rng(1)
    tau, r = 2.0, 0.4
    checked = 0
    for _ in range(500):
        p = rng.uniform(-3, 3, (2, 2))
        if np.linalg.norm(p[0] - p[1]) <= 2 * r:
            continue
        v = rng.uniform(-1.5, 1.5, (2, 2))
        planes = orca_half_planes(p, v, r, tau=tau, dt=0.1,
                                  pairs=(np.array([0, 1]), np.array([1, 0])))
        for _ in range(5):
            va, vb = rng.uniform(-2, 2, 2), rng.uniform(-2, 2, 2)
            in_a = planes.normal[0] @ va <= planes.offset[0]
            if in_a and planes.normal[1] @ vb <= planes.offset[1]:
                checked += 1
                t = np.linspace(0, tau, 400)[:, None]
                gap = np.linalg.norm((p[1] - p[0]) + t * (vb - va), axis=1).min()
                assert gap >= 2 * r - 1e-6
    assert checked > 200


def test_least_violation_fallback_against_a_grid():
    rng = np.random.default_rng(0)
    grid = np.stack(np.meshgrid(np.linspace(-1.5, 1.5, 301), np.linspace(-1.5, 1.5, 301)),
                    -1).reshape(-1, 2)
    grid = grid[np.linalg.norm(grid, axis=1) <= 1.5]
    infeasible = 0
    for _ in range(10):
        p = rng.uniform(-2, 2, (25, 2))
        v = rng.uniform(-1, 1, (25, 2))
        planes = orca_half_planes(p, v, 0.2, tau=2.0, dt=0.1, pairs=neighbour_pairs(p, 6.6, 10))
        for i in range(25):
            pts, dirs = planes.for_robot(i)
            vel, ok = orca_velocity(pts, dirs, v[i], 1.5)
            normal = np.c_[dirs[:, 1], -dirs[:, 0]]
            offset = np.einsum("ij,ij->i", normal, pts)
            best = np.max(grid @ normal.T - offset, axis=1).min()
            if ok:
                assert best <= 1e-9 + 3e-2  # the grid sees the feasible set too
            else:
                infeasible += 1
                # Grid spacing 0.01: the fallback is within a grid cell of the best.
                assert np.max(normal @ vel - offset) <= best + 2e-2
    assert infeasible > 0


def test_neighbour_pairs_and_pairs_within_against_brute_force():
    """Both give exactly the ordered pairs within the radius that every pair's distance
    gives (a crowd with many pairs near the radius); one tree serves both searches."""
    from scipy.spatial import cKDTree

    from crover_opt.micro.orca import pairs_within

    rng = np.random.default_rng(3)
    p = rng.uniform(0.0, 6.0, size=(300, 2))
    dist = np.linalg.norm(p[:, None] - p[None], axis=2)

    def brute(radius):
        i, j = np.nonzero((dist <= radius) & ~np.eye(len(p), dtype=bool))
        return set(zip(i.tolist(), j.tolist(), strict=True))

    tree = cKDTree(p)
    wide = neighbour_pairs(p, 0.9, tree=tree)
    assert set(zip(*(a.tolist() for a in wide), strict=True)) == brute(0.9)
    for radius in (0.0, 0.3, 0.55, 0.9):
        near = pairs_within(p, wide, radius)
        assert set(zip(*(a.tolist() for a in near), strict=True)) == brute(radius)
        alone = neighbour_pairs(p, radius)
        assert set(zip(*(a.tolist() for a in alone), strict=True)) == brute(radius)

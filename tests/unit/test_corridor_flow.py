"""scripts/corridor_flow.py against a closed form: queues of robots in lanes, moving at one
speed, cross a cut at ``lanes * v / spacing`` robots per second, robot i of a lane at
``(x_cut - x_i) / v``."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from scripts.corridor_flow import Cut, cut_flow, first_crossings


def _lanes(ys, per_lane: int, spacing: float, speed: float, steps: int, dt: float):
    """Robots queued at x = -spacing * (i + 1) on each lane y, all moving at ``speed``."""
    start = np.array([(-spacing * (i + 1), y) for y in ys for i in range(per_lane)], float)
    t = np.arange(steps + 1)[:, None, None] * dt
    return start[None] + t * np.array([speed, 0.0])[None, None]


def test_flow_and_times_of_queued_lanes():
    dt, speed, spacing = 0.1, 0.5, 1.0
    lower, upper = [1.0, 2.0, 3.0], [12.0]
    per_lane = 100                        # the last robot crosses at 200 s
    x = _lanes(lower + upper, per_lane, spacing, speed, steps=2100, dt=dt)
    rows = cut_flow(x, dt, [Cut(0.0, 0.0, 10.0), Cut(0.0, 10.0, 20.0)], window=20.0)
    low, up, never = rows
    assert (low["robots"], up["robots"], never["robots"]) == (300, 100, 0)
    crossing = spacing * np.arange(1, per_lane + 1) / speed          # per lane, seconds
    # Rows are dt apart: a crossing is seen at the first row at or past it.
    for r in (low, up):
        assert r["t50"] == pytest.approx(np.median(crossing), abs=dt)
        assert r["t95"] == pytest.approx(np.percentile(crossing, 95), abs=dt)
    # A full window holds window * v / spacing crossings per lane.
    assert low["peak_flow"] == pytest.approx(3 * speed / spacing, abs=3 / 20)
    assert up["busy_flow"] == pytest.approx(speed / spacing, abs=1 / 20)
    assert (low["y5"], low["y95"]) == (1.0, 3.0)


def test_robots_that_never_reach_the_cut():
    x = _lanes([5.0], 10, 1.0, 0.5, steps=100, dt=0.1)     # 10 s: robots 1-5 cross
    row, y = first_crossings(x, 0.0)
    assert (row >= 0).sum() == 5 and np.isnan(y[row < 0]).all()
    *_, never = cut_flow(x, 0.1, [Cut(0.0, 0.0, 10.0)])
    assert never["robots"] == 5


@pytest.mark.parametrize("text", ["126:50", "a:0:1", "126:50:50", "126:60:50"])
def test_bad_cuts_are_refused(text):
    with pytest.raises(argparse.ArgumentTypeError):
        Cut.parse(text)


def test_region_crowd_of_a_moving_lattice():
    """A square lattice at spacing a moving at v: n robots in a box, packing
    n pi r^2 / area, speed |v| and vx v_x."""
    from scripts.corridor_flow import Region, region_crowd

    gx, gy = np.meshgrid(np.arange(0.5, 10, 1.0), np.arange(0.5, 4, 1.0), indexing="ij")
    start = np.c_[gx.ravel(), gy.ravel()]                       # 40 robots, 10 x 4 m
    t = np.arange(51)[:, None, None] * 0.1
    x = start[None] + t * np.array([0.3, 0.4])[None, None]
    (row,) = region_crowd(x, 0.1, 0.12, Region(-1.0, 20.0, -1.0, 20.0), [2.0])
    assert row["robots"] == 40 and row["t"] == pytest.approx(2.0)
    assert row["packing"] == pytest.approx(40 * np.pi * 0.12**2 / 21**2)
    assert (row["speed"], row["vx"]) == (pytest.approx(0.5), pytest.approx(0.3))
    waiting = np.zeros(x.shape[:2], bool)
    waiting[:, :10] = True
    assert region_crowd(x, 0.1, 0.12, Region(-1.0, 20.0, -1.0, 20.0), [2.0],
                        waiting)[0]["robots"] == 10


@pytest.mark.parametrize("text", ["1:2:3", "1:2:3:4:5", "0:1:a:2", "1:0:0:1", "0:1:1:0"])
def test_bad_regions_are_refused(text):
    from scripts.corridor_flow import Region

    with pytest.raises(argparse.ArgumentTypeError):
        Region.parse(text)

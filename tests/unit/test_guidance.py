"""C-ROVER's guidance step (macro.guidance): which robots are led along the graph."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from crover_opt.macro.guidance import (
    STRAGGLER_SPEED_SHARE,
    GMMGuidance,
    GuidanceConfig,
    apf_config_for,
    first_transport,
    into_target_area,
)
from crover_opt.macro.planner import MacroPlanner
from crover_opt.macro.transport import segments_clear, straggler_paths
from crover_opt.micro.apf import transport_targets
from crover_opt.micro.models import model_for_robot
from crover_opt.scenario import load_scenario


def _legs_crossing(waypoints, obstacles) -> np.ndarray:
    """Whether any leg of each robot's waypoint polyline crosses an obstacle."""
    crossing = np.zeros(waypoints.shape[1], dtype=bool)
    for a, b in zip(waypoints[:-1], waypoints[1:], strict=True):
        crossing |= ~segments_clear(a, b, obstacles)
    return crossing


@pytest.fixture(scope="module")
def blocked_step():
    """scenario1, 1000 robots, the macro steps open loop (each step's positions the last
    waypoints), with the APF switched off (waypoints = carrier), up to the first step at
    which some robot's straight transport crosses an obstacle."""
    sc = load_scenario("scenario1", robots=1000)
    model = model_for_robot(sc.swarm.robot, dt=sc.controller.dt)
    apf = dataclasses.replace(apf_config_for(sc.planner.grid_spacing, model.radius),
                              step=0.0, repulsion=0.0, obstacle_repulsion=0.0)
    guidance = GMMGuidance(MacroPlanner(sc), model, GuidanceConfig(apf=apf))
    p = sc.start_positions[:, :2].copy()
    guidance.start(p)
    for k in range(6):
        state = guidance.state
        step = guidance.step(p, k)
        if step.record["blocked"]:
            return guidance, state, p, step
        p = step.waypoints[-1]
        guidance.observe(p)
    pytest.fail("no robot's transport crossed an obstacle in 6 macro steps")


def test_robots_whose_transport_crosses_an_obstacle_are_routed(blocked_step):
    guidance, state, p, step = blocked_step
    planner = guidance.planner
    obstacles = planner.graph.obstacles
    problem, result = planner.plan(state)
    coupling, planned = first_transport(problem, result)
    ends = transport_targets(p, state, planned, coupling)
    stray = state.mahalanobis(p).min(axis=1) > guidance.config.straggler_mahalanobis
    blocked = ~stray & ~segments_clear(p, ends, obstacles)
    assert step.record["blocked"] == blocked.sum() > 0
    assert step.record["stragglers"] == (stray | blocked).sum()
    # Their waypoints are the graph's paths, not the straight transport.
    model = guidance.model
    steps = step.steps
    n_apf = len(step.waypoints) - 1
    budget = STRAGGLER_SPEED_SHARE * model.v_max * steps * model.dt
    routed = straggler_paths(p[stray | blocked], planner.graph, budget, n_apf)
    np.testing.assert_allclose(step.waypoints[:, stray | blocked], routed, atol=1e-9)
    # Every straight transport crosses; of the graph's paths, fewer do.
    assert _legs_crossing(step.waypoints[:, blocked], obstacles).sum() < blocked.sum()


def test_routing_can_be_switched_off(blocked_step):
    guidance, state, p, _ = blocked_step
    plain = dataclasses.replace(guidance.config, route_blocked=False)
    other = GMMGuidance(guidance.planner, guidance.model, plain)
    other.state = state
    step = other.step(p, 0)
    assert step.record["blocked"] == 0
    assert step.record["stragglers"] == (state.mahalanobis(p).min(axis=1) > 3.0).sum()


def _round_target(means, sigma=10.0):
    from crover_opt.gmm import GaussianMixture

    means = np.asarray(means, dtype=float)
    k = len(means)
    return GaussianMixture(np.full(k, 1 / k), means, np.tile(sigma**2 * np.eye(2), (k, 1, 1)))


def test_rim_end_points_are_moved_into_the_target_area():
    """Closed form on round components: a robot at Mahalanobis 3.4 whose end point is at
    3.3 from the nearer of two components gets the end point on that component's ray, at
    Mahalanobis reach - depth; robots inside, beyond the band, or with an end point inside
    keep theirs."""
    target = _round_target([[0.0, 0.0], [100.0, 0.0]])
    reach, band, depth = 3.0, 1.0, 0.5
    direction = np.array([0.6, 0.8])
    positions = np.array([
        34.0 * direction,                       # rim, end outside: moved
        [100.0 - 34.0, 0.0],                    # rim of the second component: moved
        25.0 * direction,                       # inside: kept
        45.0 * direction,                       # beyond the band (4.5): kept
        34.0 * direction,                       # rim, end inside (2.9): kept
    ])
    ends = np.array([33.0 * direction, [100.0 - 36.0, 5.0], 26.0 * direction,
                     44.0 * direction, 29.0 * direction])
    moved, pulled = into_target_area(positions, ends, target, reach, band, depth)
    assert pulled.tolist() == [True, True, False, False, False]
    np.testing.assert_allclose(moved[0], (reach - depth) * 10.0 * direction, atol=1e-12)
    ray = np.array([-36.0, 5.0]) / np.hypot(36.0, 5.0)
    np.testing.assert_allclose(moved[1], [100.0, 0.0] + (reach - depth) * 10.0 * ray,
                               atol=1e-12)
    np.testing.assert_array_equal(moved[2:], ends[2:])
    maha = target.mahalanobis(moved[pulled]).min(axis=1)
    np.testing.assert_allclose(maha, reach - depth, atol=1e-12)
    # band 0 switches it off
    off, none = into_target_area(positions, ends, target, reach, 0.0, depth)
    assert not none.any()
    np.testing.assert_array_equal(off, ends)


def test_the_arrival_band_is_read_and_checked():
    from crover_opt.errors import ScenarioError

    assert load_scenario("scenario1").planner.arrival_band == 1.0
    sc = load_scenario({**_scenario_dict("scenario1"), "planner": {"arrival_band": 0.0}})
    assert sc.planner.arrival_band == 0.0
    for bad in (-0.5, float("nan"), float("inf")):
        with pytest.raises(ScenarioError, match="arrival_band"):
            load_scenario({**_scenario_dict("scenario1"), "planner": {"arrival_band": bad}})


def _scenario_dict(name):
    import tomllib
    from importlib import resources

    path = resources.files("crover_opt") / "models" / "scenarios" / f"{name}.toml"
    return tomllib.loads(path.read_text())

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
    clearance = guidance.config.path_clearance * guidance.model.radius
    blocked = ~stray & ~segments_clear(p, ends, obstacles, clearance=clearance)
    assert step.record["blocked"] == blocked.sum() > 0
    assert step.record["stragglers"] == (stray | blocked).sum()
    # Their waypoints are the graph's paths, not the straight transport.
    model = guidance.model
    steps = step.steps
    n_apf = len(step.waypoints) - 1
    budget = STRAGGLER_SPEED_SHARE * model.v_max * steps * model.dt
    routed = straggler_paths(p[stray | blocked], planner.graph, budget, n_apf,
                             clearance=clearance)
    np.testing.assert_allclose(step.waypoints[:, stray | blocked], routed, atol=1e-9)
    # Every straight transport crosses; of the graph's paths, fewer do.
    assert _legs_crossing(step.waypoints[:, blocked], obstacles).sum() < blocked.sum()


def test_path_clearance_is_checked():
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="path_clearance"):
            GuidanceConfig(path_clearance=bad)


def test_routing_can_be_switched_off(blocked_step):
    guidance, state, p, _ = blocked_step
    plain = dataclasses.replace(guidance.config, route_blocked=False)
    other = GMMGuidance(guidance.planner, guidance.model, plain)
    other.state = state
    step = other.step(p, 0)
    assert step.record["blocked"] == 0
    assert step.record["stragglers"] == (state.mahalanobis(p).min(axis=1) > 3.0).sum()


def test_assignment_fallbacks_reach_the_record_and_the_failures(monkeypatch):
    """A split among transport pairs made by quota_assignment's fallback (forced: the
    exact path search returns 'not closed') is counted in the step's plan.json entry and
    in its recovered failures; a normal step counts none."""
    from crover_opt.micro import apf

    sc = load_scenario("scenario1", robots=50)
    model = model_for_robot(sc.swarm.robot, dt=sc.controller.dt)
    guidance = GMMGuidance(MacroPlanner(sc), model, GuidanceConfig())
    p = sc.start_positions[:, :2].copy()
    guidance.start(p)
    state = guidance.state
    normal = guidance.step(p, 0)
    assert normal.record["assignment_fallbacks"] == 0
    guidance.state = state
    splits = []

    def failing(cost, *args):
        splits.append(len(cost))
        return np.full(len(cost), -1, dtype=np.int64)

    monkeypatch.setattr(apf, "_successive_shortest_paths", failing)
    forced = guidance.step(p, 0)
    assert forced.record["assignment_fallbacks"] == len(splits) > 0
    assert forced.failures == normal.failures + len(splits)
    np.testing.assert_allclose(forced.waypoints, normal.waypoints, atol=1e-9)


def test_a_plan_record_is_completed_for_planners_without_a_gmm():
    """complete_plan_record: no record (PC) gets the robots at the step's start as its
    estimate and its waypoints at the step's end (steps * dt in, not the last waypoint,
    which lies a horizon beyond) as its plan; a record's own keys are kept."""
    from crover_opt.guidance import GuidedStep, complete_plan_record

    s = np.arange(9, dtype=float)                       # waypoints every 0.5 s, 4 s
    waypoints = np.stack([np.c_[s, s + 1.0], np.c_[s + 2.0, s + 5.0]], axis=1)  # (9, 2, 2)
    step = GuidedStep(waypoints, steps=10, period=0.5, record=None, failures=0,
                      t_plan=0.0, t_waypoints=0.0)
    record = complete_plan_record(step, 3, dt=0.1)       # the step ends 1 s in: s = 2
    assert record["macro_step"] == 3 and record["binding_cvar_rows"] == 0
    np.testing.assert_allclose(record["estimated"]["means"], [[1.0, 3.0]])
    np.testing.assert_allclose(record["planned"]["means"], [[3.0, 5.0]])
    own = GuidedStep(waypoints, 10, 0.5, {"macro_step": 3, "planned": "mine"}, 0, 0.0, 0.0)
    assert complete_plan_record(own, 3, dt=0.1)["planned"] == "mine"

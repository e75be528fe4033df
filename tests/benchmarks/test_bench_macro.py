"""Speed of the macroscopic stage (issue 3): C per map, and one macro step.

A macro step is EstGMM from the robots' positions plus OptiGMM to convergence, the paper's
t_p.  The states are those of a macro rollout of scenario1 (each plan taken as the next
state), so the sizes are the ones a run meets.
"""

from __future__ import annotations

import numpy as np
import pytest

from crover_opt.macro import discretization as disc
from crover_opt.macro.planner import MacroPlanner, macro_rollout
from crover_opt.scenario import load_scenario


@pytest.fixture(scope="module")
def rollout():
    scenario = load_scenario("scenario1")
    planner = MacroPlanner(scenario)
    return scenario, planner, macro_rollout(scenario, planner=planner)


def test_gc_set_scenario1(benchmark):
    scenario = load_scenario("scenario1")
    gcs = benchmark.pedantic(
        lambda: disc.build_gc_set(scenario.workspace.bounds, scenario.convex_obstacles,
                                  spacing=10.0, kappa=5.0, cache=False), rounds=3)
    benchmark.extra_info.update(gcs=gcs.size)


def macro_step(planner, planned, positions):
    return planner.plan(planner.estimate(positions, planned).gmm)


@pytest.mark.parametrize("step", [0, 4, 8, 12])
def test_macro_step_scenario1(benchmark, rollout, step):
    scenario, planner, steps = rollout
    planned = steps[min(step, len(steps) - 1)].state
    positions = planned.sample(50, seed=step)
    problem, result = benchmark.pedantic(macro_step, args=(planner, planned, positions),
                                         rounds=5, warmup_rounds=1)
    benchmark.extra_info.update(n_flows=problem.flows.n_flows, iterations=result.iterations,
                                status=result.status, rows=problem.n_rows)


@pytest.mark.parametrize("n_robots", [25, 1000])
def test_macro_step_vs_swarm_size(benchmark, rollout, n_robots):
    """The same planned state behind 25 or 1000 robots: t_p must not grow with N_r."""
    scenario, planner, steps = rollout
    planned = steps[len(steps) // 2].state
    positions = planned.sample(n_robots, seed=1)
    problem, result = benchmark.pedantic(macro_step, args=(planner, planned, positions),
                                         rounds=7, warmup_rounds=1)
    benchmark.extra_info.update(n_flows=problem.flows.n_flows, iterations=result.iterations)


def test_whole_macro_rollout_scenario1(benchmark):
    scenario = load_scenario("scenario1")
    planner = MacroPlanner(scenario)
    steps = benchmark.pedantic(macro_rollout, args=(scenario,), kwargs={"planner": planner},
                               rounds=2)
    benchmark.extra_info.update(macro_steps=len(steps),
                                planning_s=float(sum(s.result.time_s for s in steps)),
                                max_flows=int(max(s.problem.flows.n_flows for s in steps)),
                                median_iterations=float(np.median([s.result.iterations
                                                                   for s in steps])))

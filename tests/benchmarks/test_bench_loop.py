"""The closed loop's cost per step against swarm size (issue 5: t_p flat in N_r).

Two macro steps of scenario1 for 25 and 1000 robots; ``extra_info`` has t_p per macro step
(EstGMM + OptiGMM) and t_c per control step (APF + DMPC).  Compare the ratio, not the
absolute times: the machine is shared.
"""

from __future__ import annotations

import pytest

from crover_opt.scenario import load_scenario
from crover_opt.sim.loop import LoopConfig, run_closed_loop


@pytest.mark.parametrize("n_robots", [25, 1000])
def test_closed_loop_two_macro_steps(benchmark, n_robots):
    scenario = load_scenario("scenario1", robots=n_robots)
    run = benchmark.pedantic(run_closed_loop, args=(scenario, LoopConfig(max_macro_steps=2)),
                             rounds=1, warmup_rounds=0)
    m = run.metrics
    benchmark.extra_info.update(robots=n_robots, t_p_per_macro_step_s=m["t_p_per_macro_step_s"],
                                t_c_per_control_step_s=m["t_c_per_control_step_s"],
                                shares=m["control_time_shares"])

"""Per-robot cost of the exact DMPC (issue 4: under 20 ms for one robot's solve)."""

from __future__ import annotations

import numpy as np
import pytest

from crover_opt.micro.dmpc import ExactDMPC
from crover_opt.micro.models import model_for_robot
from crover_opt.scenario import load_robot


@pytest.mark.parametrize("name", ["differential_drive", "ddr", "ackermann", "quadrotor"])
def test_exact_dmpc_solve(benchmark, name):
    model = model_for_robot(load_robot(name), dt=0.1)
    ctl = ExactDMPC(model)
    x = model.initial_state([0.0, 0.0])
    ref = np.c_[np.linspace(0.05, 0.8, 16) * model.v_max / 1.5 * 1.5, np.zeros(16)]
    ctl.solve(x, ref)  # warm the guess
    sol = benchmark.pedantic(ctl.solve, args=(x, ref), rounds=20, warmup_rounds=2)
    benchmark.extra_info.update(states=model.n_x, inputs=model.n_u, success=sol.success)

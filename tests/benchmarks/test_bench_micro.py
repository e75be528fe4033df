"""Per-robot cost of the exact DMPC (issue 4: under 20 ms for one robot's solve)."""

from __future__ import annotations

import numpy as np
import pytest

from crover_opt.micro.dmpc import ExactDMPC
from crover_opt.micro.models import model_for_robot
from crover_opt.scenario import load_robot


@pytest.mark.parametrize("name,hessian", [
    ("differential_drive", "auto"), ("ddr", "auto"), ("ackermann", "auto"),
    ("quadrotor", "auto"),     # the cost's Hessian (Gauss-Newton)
    ("quadrotor", "exact"),    # the exact Hessian of the Lagrangian: the ratio of the two
])
def test_exact_dmpc_solve(benchmark, name, hessian):
    from crover_opt.micro.dmpc import DMPCConfig

    model = model_for_robot(load_robot(name), dt=0.1)
    ctl = ExactDMPC(model, DMPCConfig(hessian=hessian))
    x = model.initial_state([0.0, 0.0])
    ref = np.c_[np.linspace(0.05, 0.8, 16) * model.v_max / 1.5 * 1.5, np.zeros(16)]
    ctl.solve(x, ref)  # warm the guess
    sol = benchmark.pedantic(ctl.solve, args=(x, ref), rounds=20, warmup_rounds=2)
    benchmark.extra_info.update(states=model.n_x, inputs=model.n_u, success=sol.success,
                                hessian=ctl.hessian, fallback=sol.fallback)


def _crowd(n_robots):
    """Differential-drive robots at about 4 m^2 each around a square obstacle, random
    headings, waypoints straight along +x: the state both swarm benchmarks time."""
    from crover_opt.geometry import Polygon

    model = model_for_robot(load_robot("differential_drive"), dt=0.1)
    rng = np.random.default_rng(0)
    side = 2.0 * np.sqrt(n_robots)  # about 4 m^2 per robot
    obstacle = [Polygon.from_vertices([[0.4 * side, 0.4 * side], [0.6 * side, 0.4 * side],
                                       [0.6 * side, 0.6 * side], [0.4 * side, 0.6 * side]])]
    x = np.c_[rng.uniform(0, side, (3 * n_robots, 2)), rng.uniform(-3, 3, 3 * n_robots)]
    x = x[obstacle[0].signed_distance(x[:, :2])[0] > 0.5][:n_robots]
    refs = x[:, None, :2] + np.linspace(0.1, 1.6, 16)[None, :, None] * [1.0, 0.0]
    return model, obstacle, x, refs


@pytest.mark.parametrize("n_robots", [25, 250, 1000])
@pytest.mark.parametrize("with_rows", [False, True])
@pytest.mark.parametrize("qp", ["active-set", "admm"])
def test_fast_dmpc_control_step(benchmark, n_robots, with_rows, qp):
    """One control step of the batched DMPC: ORCA + obstacle rows + QPs for all, by the
    dual active-set solver (the default) or the batched ADMM alone (the ratio of the two)."""
    from crover_opt.micro.fast_dmpc import FastDMPC
    from crover_opt.micro.orca import neighbour_pairs, orca_half_planes
    from crover_opt.micro.polytopes import obstacle_half_planes

    model, obstacle, x, refs = _crowd(n_robots)
    fast = FastDMPC(model, len(x), qp=qp)

    def step():
        kwargs = {}
        if with_rows:
            v = np.c_[np.cos(x[:, 2]), np.sin(x[:, 2])] * 0.5
            orca = orca_half_planes(x[:, :2], v, model.radius, tau=2.0, dt=0.1,
                                    pairs=neighbour_pairs(x[:, :2], 3.24, 10))
            poly = obstacle_half_planes(x[:, :2], model.radius, obstacle, reach=3.0)
            kwargs = {"orca": (orca.owner, orca.normal, orca.offset),
                      "obstacles": (poly.owner, poly.normal, poly.offset)}
        return fast.solve(x, refs, **kwargs)

    sol = benchmark.pedantic(step, rounds=3, warmup_rounds=1)
    benchmark.extra_info.update(robots=len(x), max_residual=float(sol.primal_residual.max()),
                                admm_robots=fast.last_admm_robots)


@pytest.mark.parametrize("n_robots", [25, 100, 250, 1000])
def test_swarm_control_step(benchmark, n_robots):
    """Issues 4 and 16: one whole control step (neighbour search, ORCA, polytopes, the
    batched QPs, the first-move filter) for N differential-drive robots, with the share of
    each part and the time per robot-step (``us_per_robot_step``, the run metric
    t_c_per_robot_step_us without the APF waypoints) in extra_info: issue 16 asks for at
    most 30 us, and no more at 1000 robots than at 100."""
    from crover_opt.micro.controller import SwarmController
    from crover_opt.micro.warmup import warm_up

    model, obstacle, x, refs = _crowd(n_robots)
    v = np.c_[np.cos(x[:, 2]), np.sin(x[:, 2])] * 0.5
    ctl = SwarmController(model, len(x), obstacle)
    warm_up(model)       # as run_closed_loop does: compiling is set-up, not a step
    reports = []

    def step():
        u, report = ctl.step(x, v, refs)
        reports.append(report)
        return u

    step()               # the first step's ADMM duals and nominal inputs start cold
    reports.clear()
    benchmark.pedantic(step, rounds=5, warmup_rounds=0)
    total = {k: float(np.mean([r.times[k] for r in reports])) for k in reports[0].times}
    whole = sum(total.values())
    benchmark.extra_info.update(
        robots=len(x), ms_per_robot=1e3 * whole / len(x),
        us_per_robot_step=1e6 * whole / len(x),
        shares={k: round(v / whole, 3) for k, v in total.items()},
        failures=int(sum(r.failures for r in reports)))


@pytest.mark.parametrize("method", ["quota_assignment", "slot_assignment"])
def test_transport_split_3000_robots(benchmark, method):
    """transport_targets' split of one component's robots among its pairs: 3000 robots,
    6 pairs (the 10,000-robot start's largest component). The slot assignment is scipy's
    linear_sum_assignment on the 3000 x 3000 matrix (the code before session 17)."""
    from scipy.optimize import linear_sum_assignment

    from crover_opt.micro.apf import quota_assignment

    rng = np.random.default_rng(0)
    x = rng.normal(size=(3000, 2)) * 3
    # transport_targets' ends: each pair's mean plus its affine map of the offset
    scale = rng.uniform(0.5, 1.5, size=(6, 1, 1))
    ends = rng.normal(size=(6, 1, 2)) * 5 + scale * x[None]
    cost = np.sum((ends - x[None]) ** 2, axis=2).T
    quota = rng.multinomial(3000, rng.dirichlet(np.ones(6)))

    def slot_assignment():
        slot_group = np.repeat(np.arange(6), quota)
        return linear_sum_assignment(cost[:, slot_group].T)

    fn = {"quota_assignment": lambda: quota_assignment(cost, quota),
          "slot_assignment": slot_assignment}[method]
    quick = method == "quota_assignment"
    benchmark.pedantic(fn, rounds=3 if quick else 1, warmup_rounds=1 if quick else 0)
    benchmark.extra_info.update(robots=3000, pairs=6)

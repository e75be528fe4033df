"""OptiGMM against Ipopt on the exact (P), and both against brute force on tiny instances."""

from __future__ import annotations

import json

import numpy as np
import pytest

from crover_opt.cli import main
from crover_opt.geometry import Polygon
from crover_opt.gmm import GaussianMixture
from crover_opt.macro.crosscheck import (
    brute_force_edges,
    default_starts,
    pick_states,
    random_flows,
    relative_gap,
    solve_ipopt,
)
from crover_opt.macro.discretization import GCSet
from crover_opt.macro.optigmm import solve_optigmm
from crover_opt.macro.problem import build_macro_problem
from crover_opt.macro.transport import build_transport_graph

# Beside the straight route from (0, 0) to the target at (12, 0): the cheapest GC, (6.5, 0),
# is 1 m from it with a 1 m standard deviation, too risky on its own (CVaR_0.05 = 1.06 m).
OBSTACLE = Polygon.from_vertices([[5, 1], [8, 1], [8, 4], [5, 4]])


def tiny_problem(gc_means, alpha, std=1.0):
    """One source, a few GCs beside an obstacle, one target, horizon 1: a simplex of flows."""
    means = np.asarray(gc_means, dtype=float)
    gcs = GCSet(means, np.broadcast_to(np.eye(2) * std**2, (len(means), 2, 2)).copy(), 1.0, 0.0,
                np.zeros((0, 2)))
    target = GaussianMixture([1.0], [[12.0, 0.0]], [np.eye(2)])
    graph = build_transport_graph(gcs, target, 30.0, (OBSTACLE,))
    source = GaussianMixture([1.0], [[0.0, 0.0]], [np.eye(2)])
    return build_macro_problem(source, graph, (OBSTACLE,), alpha=alpha, epsilon=0.0, horizon=1,
                               lambda_stage=1.0, lambda_terminal=3.0)


TINY = [
    ([[6.5, 0.0], [6.5, -3.0], [3.0, -2.0]], 0.05),
    ([[6.5, 0.0], [6.5, -3.0], [3.0, -2.0]], 0.2),
    ([[6.5, 0.0], [6.5, -3.0], [3.0, -2.0], [9.0, -1.5]], 0.05),
    ([[6.0, 0.2], [6.5, -2.5], [3.0, -2.0], [2.0, -4.0]], 0.1),
]


@pytest.mark.parametrize("gc_means,alpha", TINY)
def test_tiny_instances_agree_three_ways(gc_means, alpha):
    problem = tiny_problem(gc_means, alpha)
    assert problem.flows.n_flows == len(gc_means)
    brute_obj, brute = brute_force_edges(problem)
    # The instance is built so that the risk constraint binds at the optimum.
    assert np.max(problem.cvar(brute)) > -1e-6
    optigmm = solve_optigmm(problem, eta=1e-9, objective_tol=0.0, max_iterations=500)
    ipopt = solve_ipopt(problem, starts=4, optigmm_flows=optigmm.flows)
    assert optigmm.max_cvar_violation == 0.0
    assert ipopt.flows is not None
    # 1e-4 relative, the agreement target.
    assert optigmm.objective == pytest.approx(brute_obj, rel=1e-4)
    assert ipopt.objective == pytest.approx(brute_obj, rel=1e-4)


@pytest.mark.parametrize("gc_means,alpha", TINY[:2])
def test_ipopt_alone_finds_the_global_optimum(gc_means, alpha):
    """Ipopt from starts that owe nothing to OptiGMM (stay, phase-one and random flows)."""
    problem = tiny_problem(gc_means, alpha)
    brute_obj, _ = brute_force_edges(problem)
    ipopt = solve_ipopt(problem, starts=4, seed=3)
    assert ipopt.flows is not None
    assert ipopt.objective == pytest.approx(brute_obj, rel=1e-4)


def test_independent_starts_hold_the_marginals_and_phase_one_points_are_feasible():
    problem = tiny_problem([[6.5, 0.0], [6.5, -3.0], [3.0, -2.0], [9.0, -1.5]], 0.05)
    a, b = problem.flows.marginal_constraints()
    rng = np.random.default_rng(0)
    for _ in range(5):
        f = random_flows(problem, rng)
        assert np.all(f >= 0) and np.max(np.abs(a @ f - b)) < 1e-12
    starts = default_starts(problem, 6, seed=1)
    assert len(starts) == 6
    for k, f in enumerate(starts):
        assert np.max(np.abs(a @ f - b)) < 1e-9
        if k % 2 == 1:  # a phase-one point: feasible for the exact CVaR
            assert problem.max_cvar_violation(f) == 0.0
    # Different seeds, different random starts: none is a fixed point handed in.
    other = default_starts(problem, 6, seed=2)
    assert not np.allclose(starts[2], other[2])


def test_relative_gap_is_the_interface_formula():
    assert relative_gap(101.0, 100.0) == pytest.approx(0.01)
    assert relative_gap(0.5, 0.25) == pytest.approx(0.25)   # max(1, |ipopt|) = 1
    assert relative_gap(1.0, None) is None


class _Step:
    def __init__(self, binding):
        self._binding = binding
        self.problem = self
        self.result = self
        self.flows = None

    def binding_rows(self, flows):
        return self._binding


def test_pick_states_prefers_binding_steps():
    steps = [_Step(b) for b in [0, 0, 2, 0, 1, 0, 0, 3, 0, 0]]
    assert pick_states(steps, 2) == [2, 7]
    assert pick_states(steps, 3) == [2, 4, 7]
    picks = pick_states(steps, 5)  # the three binding steps and two spread over the rest
    assert {2, 4, 7} <= set(picks) and len(picks) == 5
    assert pick_states(steps, 20) == list(range(10))


def test_crosscheck_exits_3_without_a_feasible_ipopt_start(monkeypatch, capsys):
    import crover_opt.macro.crosscheck as cc

    def no_answer(problem, **kwargs):
        return cc.IpoptResult(objective=np.inf, flows=None, max_cvar_violation=np.nan,
                              starts=2, feasible_starts=0, time_s=0.0, objectives=(),
                              statuses=())

    monkeypatch.setattr(cc, "solve_ipopt", no_answer)
    status = main(["crosscheck", "scenario1", "--states", "1", "--starts", "2", "--json"])
    record = json.loads(capsys.readouterr().out.strip().splitlines()[0])
    assert status == 3
    assert record["relative_gap"] is None and record["ipopt"]["objective"] is None


def test_crosscheck_cli_json(tmp_path, capsys):
    status = main(["crosscheck", "scenario1", "--states", "1", "--starts", "2", "--json",
                   "--dump", str(tmp_path / "dump")])
    lines = capsys.readouterr().out.strip().splitlines()
    assert status == 0
    record = json.loads(lines[0])
    assert set(record) >= {"state", "n_flow_vars", "optigmm", "ipopt", "relative_gap",
                           "binding_cvar_rows"}
    assert set(record["optigmm"]) >= {"objective", "max_cvar_violation", "iterations", "time_s"}
    assert set(record["ipopt"]) >= {"objective", "max_cvar_violation", "starts", "time_s"}
    assert record["optigmm"]["max_cvar_violation"] == 0.0
    assert record["relative_gap"] <= 0.01
    ipopt = record["ipopt"]["objective"]
    assert record["relative_gap"] == pytest.approx(
        (record["optigmm"]["objective"] - ipopt) / max(1.0, abs(ipopt)), abs=1e-12)
    with np.load(tmp_path / "dump" / "state_0.npz") as dump:
        g = len(dump["gc_means"])
        assert dump["gc_covs"].shape == (g, 2, 2)
        assert dump["planned_weights"].shape == (2, g)
        np.testing.assert_allclose(dump["planned_weights"].sum(axis=1), 1.0, atol=1e-9)
        assert float(dump["alpha"]) == 0.05 and float(dump["epsilon"]) == 0.0


@pytest.mark.slow
@pytest.mark.parametrize("scenario,flags", [("scenario1", []), ("scenario2", ["--kappa", "0"])])
def test_crosscheck_states_within_one_percent(scenario, flags, capsys):
    status = main(["crosscheck", scenario, "--states", "3", "--starts", "4", "--json", *flags])
    records = [json.loads(line) for line in capsys.readouterr().out.strip().splitlines()]
    assert status == 0
    assert all(r["optigmm"]["max_cvar_violation"] == 0.0 for r in records)
    assert np.median([r["relative_gap"] for r in records]) <= 0.01


def test_dump_that_is_a_file_is_refused_naming_the_flag(tmp_path, capsys):
    from crover_opt.cli import main

    target = tmp_path / "taken"
    target.write_text("a file")
    assert main(["crosscheck", "scenario1", "--robots", "25", "--dump", str(target)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"error: {target}: --dump: exists and is not a directory"

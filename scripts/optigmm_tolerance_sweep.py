"""OptiGMM's objective-decrease stop (``solve_optigmm(objective_tol=...)``), swept.

Alg. 2 stops when ``||F* - F_hat|| < eta``.  Where flow costs nearly tie, the proximal
step (28a) keeps moving a few thousandths of the mass per iteration between tied paths
while the objective no longer changes in any digit that matters; those crawls (20-50
iterations against 2-4 otherwise) set most of t_p's spread between macro steps and swarm
sizes.  ``objective_tol`` ends an optimality phase once an iteration lowers the objective
by less than that fraction of the flow-cost range.

This script replays the macro states that finished runs recorded in ``plan.json`` (each
run's states in order, the warm start carried from step to step as in a run) and solves
them with every candidate tolerance and with a reference (``objective_tol = 0``, 300
iterations). Per candidate it reports the iterations and wall time per state (mean, max)
and the objective's excess over the reference, relative to the reference objective
(mean, max), and whether every answer is feasible for the exact CVaR.

    .venv/bin/python scripts/optigmm_tolerance_sweep.py RUN_FOLDER [RUN_FOLDER ...]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

CANDIDATES = (1e-9, 1e-8, 1e-7, 1e-6, 1e-5, 1e-4)


def load_run(run: Path):
    """A finished run's ``(metrics, macro steps of plan.json, MacroPlanner)``."""
    from crover_opt import load_scenario
    from crover_opt.macro.planner import MacroPlanner
    from crover_opt.reproduce.records import plan_steps

    metrics = json.loads((run / "metrics.json").read_text())
    steps = plan_steps(run)
    scenario = load_scenario(metrics["scenario"], robots=metrics["n_robots"],
                             alpha=metrics["alpha"], kappa=metrics["kappa"])
    return metrics, steps, MacroPlanner(scenario)


def replay_states(planner, steps, **solve_options) -> list[dict]:
    """OptiGMM on each recorded state in order, the warm start carried from step to step
    as in a run; ``solve_options`` override the planner's settings (tau, gamma, eta,
    max_iterations) and pass the rest (objective_tol) to :func:`solve_optigmm`."""
    from crover_opt.gmm import GaussianMixture
    from crover_opt.guidance import plan_estimate
    from crover_opt.macro.optigmm import solve_optigmm

    p = planner.settings
    options = {"tau": p.tau, "gamma": p.gamma, "eta": p.eta,
               "max_iterations": p.max_iterations, **solve_options}
    previous, rows = None, []
    for step in steps:
        state = GaussianMixture.from_dict(plan_estimate(step))
        problem = planner.problem(state)
        t0 = time.perf_counter()
        res = solve_optigmm(problem, warm_start=previous, **options)
        rows.append({"iterations": res.iterations, "time_s": time.perf_counter() - t0,
                     "objective": res.objective, "scale": problem.cost_scale,
                     "violation": res.max_cvar_violation,
                     "status": res.status})
        previous = (problem.flows, res.flows)
    return rows


def replay(run: Path, tols) -> dict:
    _, steps, planner = load_run(run)
    max_iterations = planner.settings.max_iterations
    return {tol: replay_states(planner, steps, objective_tol=tol, max_iterations=max_it)
            for tol, max_it in [*((t, max_iterations) for t in tols), (0.0, 300)]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    args = ap.parse_args(argv)
    per_tol: dict[float, list] = {t: [] for t in CANDIDATES}
    for run in args.runs:
        rows = replay(run, CANDIDATES)
        ref = rows.pop(0.0)
        for tol, got in rows.items():
            for g, r in zip(got, ref, strict=True):
                excess = g["objective"] - r["objective"]
                per_tol[tol].append({**g, "excess": excess / abs(r["objective"]),
                                     "excess_range": excess / r["scale"]})
    print(f"{sum(len(v) for v in per_tol.values()) // len(CANDIDATES)} macro states of "
          f"{len(args.runs)} runs ({', '.join(r.name for r in args.runs)})\n")
    print("| objective_tol | iterations mean / max | time per state mean / max (s) | "
          "objective excess over the reference, relative, mean / max | the same in units of "
          "the flow-cost range, max | CVaR violations | statuses |")
    print("|---|---|---|---|---|---|---|")
    for tol, rows in per_tol.items():
        it = np.array([r["iterations"] for r in rows])
        tm = np.array([r["time_s"] for r in rows])
        ex = np.array([r["excess"] for r in rows])
        ex_range = max(r["excess_range"] for r in rows)
        bad = sum(r["violation"] > 0 for r in rows)
        statuses = {s: sum(r["status"] == s for r in rows) for s in {r["status"] for r in rows}}
        print(f"| {tol:g} | {it.mean():.1f} / {it.max()} | {tm.mean():.3f} / {tm.max():.3f} | "
              f"{ex.mean():.2e} / {ex.max():.2e} | {ex_range:.2e} | {bad} | {statuses} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

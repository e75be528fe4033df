"""OptiGMM's proximal weight tau of (28a), swept over recorded macro states.

The paper leaves tau open ("tau > 0 is the regularization weight").  With the flow costs
normalised to [0, 1], an optimality step along nearly tied flow paths moves about
(cost difference) / tau of mass per iteration, so a large tau turns the last part of a
solve into a crawl of equal small steps (15 iterations at 2-3 macro steps of a 1000-robot
scenario1 run, against 2-6 elsewhere), and those crawls set t_p's spread across swarm
sizes.  A small tau takes longer steps, against a linearisation (27) used farther from
its point.

This script replays the macro states of finished runs (``plan.json``; the warm start
carried from step to step as in a run) with every candidate tau at the run's
``objective_tol`` and iteration cap, and with a reference per state (the best objective
of every candidate run with ``objective_tol = 0`` and 300 iterations).  Per candidate it
prints iterations and time per state, the objective's excess over the reference, the
CVaR violations, and per scenario t_p per macro step (the solves' mean) for every swarm
size with its max/min over the sizes.

    .venv/bin/python scripts/optigmm_tau_sweep.py RUN_FOLDER [RUN_FOLDER ...]
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

import numpy as np
from optigmm_tolerance_sweep import load_run, replay_states  # scripts/ is on sys.path

CANDIDATES = (1e-3, 3e-3, 1e-2, 3e-2)


def replay(run: Path, tau: float, objective_tol: float | None, max_iterations: int | None):
    """``(metrics, rows)`` of :func:`replay_states` at ``tau``; ``None``: the run's
    ``objective_tol`` (OptiGMM's default) and iteration cap."""
    from crover_opt.macro.optigmm import OBJECTIVE_TOL

    metrics, steps, planner = load_run(run)
    options = {"tau": tau,
               "objective_tol": OBJECTIVE_TOL if objective_tol is None else objective_tol}
    if max_iterations is not None:
        options["max_iterations"] = max_iterations
    return metrics, replay_states(planner, steps, **options)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--tau", type=float, nargs="+", default=list(CANDIDATES))
    args = ap.parse_args(argv)
    got: dict[float, list] = defaultdict(list)   # tau -> [(metrics, rows)]
    references = []
    for run in args.runs:
        per_run = {tau: replay(run, tau, None, None) for tau in args.tau}
        refs = [replay(run, tau, 0.0, 300)[1] for tau in args.tau]
        references.append([min(r[i]["objective"] for r in refs) for i in range(len(refs[0]))])
        for tau, result in per_run.items():
            got[tau].append(result)
    print(f"{sum(len(r) for r in references)} macro states of {len(args.runs)} runs "
          f"({', '.join(r.name for r in args.runs)})\n")
    print("| tau | iterations mean / max | time per state mean / max (s) | objective excess "
          "over the reference, relative, mean / max | CVaR violations | statuses | "
          "t_p per macro step by swarm size, max/min |")
    print("|---|---|---|---|---|---|---|")
    for tau in args.tau:
        rows = [r for _, run_rows in got[tau] for r in run_rows]
        excess = np.array([(r["objective"] - ref) / abs(ref)
                           for (_, run_rows), run_refs in zip(got[tau], references, strict=True)
                           for r, ref in zip(run_rows, run_refs, strict=True)])
        it = np.array([r["iterations"] for r in rows])
        tm = np.array([r["time_s"] for r in rows])
        statuses = {s: sum(r["status"] == s for r in rows) for s in {r["status"] for r in rows}}
        flat = []
        by_scenario = defaultdict(dict)
        for metrics, run_rows in got[tau]:
            by_scenario[metrics["scenario"]][metrics["n_robots"]] = float(
                np.mean([r["time_s"] for r in run_rows]))
        for name, sizes in sorted(by_scenario.items()):
            values = [sizes[n] for n in sorted(sizes)]
            flat.append(f"{name} " + "/".join(f"{v:.3f}" for v in values)
                        + f" ({max(values) / min(values):.2f}x)")
        print(f"| {tau:g} | {it.mean():.1f} / {it.max()} | {tm.mean():.3f} / {tm.max():.3f} | "
              f"{excess.mean():.2e} / {excess.max():.2e} | "
              f"{sum(r['violation'] > 0 for r in rows)} | {statuses} | {'; '.join(flat)} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

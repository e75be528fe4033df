"""Does EstGMM's component count follow the swarm's spread or its size?

For the C-ROVER runs of Tables II and III (``results/sweep/runs``) this reads each macro
step's starting mixture (``plan.json``'s ``estimated``, ``state`` in older records: EstGMM's
estimate from the robots) and
prints per scenario and swarm size, over the macro steps of the cell's runs: the mixture's
RMS spread ``sqrt(trace(Sigma_total))`` (the mixture's total covariance: within and between
components), the mean component count K, the share of macro steps with K >= 6, and where
the components come from: a component whose mean is one of the previous step's planned
means is a planned component that kept robots (Alg. 1's inliers), one on a GC mean that
is not is an outlier GC, anything else a merge.  Also the planned mixtures' mean
component count.  Nothing is run; only the records are read.

    .venv/bin/python scripts/component_spread.py [results/sweep/runs] [--per-step]

``--per-step`` adds, per scenario and size, the mean component count at each macro step
(over the cell's runs that reached that step): where in the transit the mixture divides.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from crover_opt.guidance import plan_estimate
from crover_opt.macro.discretization import gc_set_for_scenario
from crover_opt.reproduce.grid import FULL, Grid
from crover_opt.reproduce.records import plan_steps
from crover_opt.scenario import load_scenario

SIZES = (25, 50, 250, 500, 1000)


def rms_spread(state: dict) -> float:
    """sqrt(trace) of the mixture's total covariance (m)."""
    w = np.asarray(state["weights"], float)
    mu = np.asarray(state["means"], float)
    cov = np.asarray(state["covariances"], float)
    centre = w @ mu
    d = mu - centre
    total = np.einsum("k,kij->ij", w, cov + np.einsum("ki,kj->kij", d, d))
    return float(np.sqrt(np.trace(total)))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="?", type=Path, default=Path("results/sweep/runs"))
    ap.add_argument("--per-step", action="store_true")
    args = ap.parse_args(argv)
    per_step = []
    print("| scenario | N_r | runs | macro steps | RMS spread (m) | components K (mean) | "
          "steps with K >= 6 | per step: planned components kept / outlier GCs / merged | "
          "planned mixture's components (mean) |")
    print("|---|---|---|---|---|---|---|---|---|")
    grid = Grid(FULL)
    for scenario in ("scenario1", "scenario2"):
        gc_means = gc_set_for_scenario(load_scenario(scenario, robots=25)).means
        for n in SIZES:
            folders = [args.runs / s.run_id for s in grid.comparison_cell(scenario, "crover", n)]
            runs = [plan_steps(f) for f in folders]
            states = [plan_estimate(s) for steps in runs for s in steps]
            k = np.array([len(s["weights"]) for s in states])
            spread = np.mean([rms_spread(s) for s in states])
            origin = np.zeros(3)
            pairs = [(a, b) for steps in runs for a, b in zip(steps[:-1], steps[1:],
                                                             strict=True)]
            for prev, cur in pairs:
                planned = np.asarray(prev["planned"]["means"])
                for mean in np.asarray(plan_estimate(cur)["means"]):
                    if np.linalg.norm(planned - mean, axis=1).min() < 1e-6:
                        origin[0] += 1
                    elif np.linalg.norm(gc_means - mean, axis=1).min() < 1e-6:
                        origin[1] += 1
                    else:
                        origin[2] += 1
            origin /= max(len(pairs), 1)
            planned_k = np.mean([len(s["planned"]["weights"]) for steps in runs for s in steps])
            counts = [[len(plan_estimate(s)["weights"]) for s in steps] for steps in runs]
            longest = max(map(len, counts), default=0)
            per_step.append(f"{scenario}, {n} robots: " + " ".join(
                f"{np.mean([c[i] for c in counts if i < len(c)]):.1f}" for i in range(longest)))
            print(f"| {scenario} | {n} | {len(folders)} | {len(states)} | {spread:.1f} | "
                  f"{k.mean():.2f} | {100 * np.mean(k >= 6):.0f} % | {origin[0]:.2f} / "
                  f"{origin[1]:.2f} / {origin[2]:.2f} | {planned_k:.2f} |")
    if args.per_step:
        print("\nMean component count per macro step (0, 1, ...):\n")
        for line in per_step:
            print(f"- {line}")


if __name__ == "__main__":
    main()

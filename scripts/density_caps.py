"""Does the density bound (9h) act in the reproduction's C-ROVER runs?

For every C-ROVER run of Tables II and III in ``results/sweep/runs`` this reads the
planned mixture of each macro step (``plan.json``) and counts the macro steps at which some
planned weight reaches its (9h) cap, ``min(1, n_fit_j / N_r)`` with ``n_fit_j`` the robots
that fit in GC j at the scenario's packing fraction
(:meth:`~crover_opt.macro.discretization.GCSet.footprint_capacity`).  A planned component
is matched to the GC whose mean it sits on.  Nothing is run; only the records are read.

    .venv/bin/python scripts/density_caps.py [results/sweep/runs]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from crover_opt.macro.discretization import gc_set_for_scenario
from crover_opt.reproduce.grid import FULL, Grid
from crover_opt.scenario import load_scenario

SIZES = (25, 50, 250, 500, 1000)


def caps_reached(plan: dict, gc_means: np.ndarray, capacity: np.ndarray, n_robots: int,
                 tol: float = 1e-6) -> tuple[int, int]:
    """(macro steps with a planned weight at its cap, macro steps)."""
    at = 0
    for step in plan["macro_steps"]:
        weights = np.asarray(step["planned"]["weights"])
        means = np.asarray(step["planned"]["means"])
        gc = np.argmin(np.linalg.norm(gc_means[None] - means[:, None], axis=2), axis=1)
        caps = np.minimum(1.0, capacity[gc] / n_robots)
        at += bool(np.any(weights >= caps - tol))
    return at, len(plan["macro_steps"])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="?", type=Path, default=Path("results/sweep/runs"))
    args = ap.parse_args(argv)
    print("| scenario | robots per GC at the packing fraction (min / median) | N_r | runs | "
          "macro steps with a weight at its (9h) cap |")
    print("|---|---|---|---|---|")
    grid = Grid(FULL)
    for scenario in ("scenario1", "scenario2"):
        sc = load_scenario(scenario)
        gcs = gc_set_for_scenario(sc)
        capacity = gcs.footprint_capacity(sc.swarm.robot.radius, sc.planner.packing_fraction)
        for n in SIZES:
            at = total = runs = 0
            for spec in grid.comparison_cell(scenario, "crover", n):
                a, t = caps_reached(json.loads((args.runs / spec.run_id / "plan.json")
                                               .read_text()), gcs.means, capacity, n)
                at, total, runs = at + a, total + t, runs + 1
            print(f"| {scenario} | {capacity.min():.0f} / {np.median(capacity):.0f} | {n} | "
                  f"{runs} | {at} of {total} |")


if __name__ == "__main__":
    main()

"""Why Fig. 7's per-robot clearance does not follow alpha: diagnostics of the committed runs.

For each seed, the alpha 0.05 and alpha 0.3 runs of scenario2 (1000 robots, results/sweep)
start from the same positions.  This prints, per seed:

* the share of robots whose minimum obstacle clearance is the same in both runs, and the
  paired difference of the others (alpha 0.05 minus alpha 0.3);
* the first macro step at which the two plans differ, and by how much (weights, max abs);
* the planned mixtures' mass within 1 m of an obstacle (``reproduce.records.planned_mass_near``).

    .venv/bin/python scripts/fig7_diagnostics.py [results/sweep/runs]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from crover_opt.reproduce.records import RunRecord, plan_steps, planned_mass_near
from crover_opt.runspec import RunSpec
from crover_opt.scenario import load_scenario


def main(runs: Path) -> None:
    obstacles = load_scenario("scenario2", robots=25).convex_obstacles
    for seed in (None, 1, 2):
        specs = [RunSpec("scenario2", robots=1000, alpha=None if a == 0.05 else a, seed=seed)
                 for a in (0.05, 0.3)]
        folders = [runs / s.run_id for s in specs]
        if not all((f / "summary.json").is_file() for f in folders):
            print(f"seed {seed}: runs missing")
            continue
        lo, hi = (np.array(json.loads((f / "summary.json").read_text())
                           ["min_dio_per_robot_m"], float) for f in folders)
        same = lo == hi
        diff = (lo - hi)[~same]
        plans = [plan_steps(f) for f in folders]
        first = next((k for k, (a, b) in enumerate(zip(*plans, strict=False))
                      if a["planned"] != b["planned"]), None)
        gap = "different components"
        if first is not None:
            wa, wb = (np.array(p[first]["planned"]["weights"]) for p in plans)
            if wa.shape == wb.shape:
                gap = f"max weight difference {np.abs(wa - wb).max():.1e}"
        mass = [planned_mass_near(RunRecord(s, {}, None, None, f), obstacles)[0]
                for s, f in zip(specs, folders, strict=True)]
        print(f"seed {seed if seed is not None else 'file'}: same clearance for "
              f"{100 * same.mean():.0f} % of robots; the others: median paired difference "
              f"{np.median(diff):+.3f} m, mean {diff.mean():+.3f} m, lower at alpha 0.05 for "
              f"{100 * np.mean(diff < 0):.0f} %; plans first differ at macro step {first} "
              f"({gap}); planned mass within 1 m: {100 * mass[0]:.2f} % vs {100 * mass[1]:.2f} %")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("results/sweep/runs"))

"""Where (9i) binds at alpha 0.05, what would alpha 0.3 have planned from the same state?

Fig. 7's runs at the two alphas part from macro step 0 on, so their plans are never
compared at one state.  This takes every macro step of scenario2's alpha-0.05 C-ROVER runs
(the reproduction's Fig. 7 cell and the seed studies in ``results/alpha_seeds``) at which
a CVaR row binds, and solves (P) from that recorded state twice, cold (no warm start), at
alpha 0.05 and at alpha 0.3, all else the scenario's.  Per state it compares the planned
next mixtures: their mass within 1 m of an obstacle (Monte Carlo, the same draws for both)
and how many CVaR rows (9i) bind.
Prints one line per state and the paired summary.

    .venv/bin/python scripts/alpha_counterfactual.py [--robots 1000 250] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from crover_opt.gmm import GaussianMixture
from crover_opt.guidance import plan_estimate
from crover_opt.macro.guidance import first_transport
from crover_opt.macro.planner import MacroPlanner
from crover_opt.reproduce.grid import FULL, Grid
from crover_opt.reproduce.records import NEAR_OBSTACLE_M, near_obstacle_hits, plan_steps
from crover_opt.scenario import load_scenario
from crover_opt.sweep import load_sweep

ROOT = Path(__file__).resolve().parents[1]
STUDIES = {1000: ("alpha_seeds_1000.toml", "sweep1000"), 250: ("alpha_seeds.toml", "sweep")}


def alpha_runs(robots: int) -> list[Path]:
    """scenario2's C-ROVER runs at alpha 0.05 and ``robots`` robots: the reproduction's
    Fig. 7 cell (file seed, 1, 2) and the seed study's (``results/alpha_seeds``)."""
    runs = [ROOT / "results" / "sweep" / "runs" / s.run_id
            for s in Grid(FULL).alpha_cell(0.05, robots)]
    if robots in STUDIES:
        toml, folder = STUDIES[robots]
        study = ROOT / "results" / "alpha_seeds"
        runs += [study / folder / "runs" / s.run_id
                 for s in load_sweep(study / toml).runs if s.alpha == 0.05]
    return [r for r in runs if (r / "plan.json").is_file()]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, nargs="+", default=[1000, 250])
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    out = []
    for robots in args.robots:
        scenario = {a: load_scenario("scenario2", robots=robots, alpha=a) for a in (0.05, 0.3)}
        obstacles = scenario[0.05].convex_obstacles
        # Solved cold (warm=False), so one planner per alpha serves every state.
        planners = {a: MacroPlanner(sc) for a, sc in scenario.items()}
        rows = []
        for run in alpha_runs(robots):
            metrics = json.loads((run / "metrics.json").read_text())
            assert metrics["alpha"] == 0.05, run
            steps = plan_steps(run)
            for step in steps:
                if not step.get("binding_cvar_rows"):
                    continue
                state = GaussianMixture.from_dict(plan_estimate(step))
                near, binding = {}, {}
                for a, planner in planners.items():
                    problem, result = planner.plan(state, warm=False)
                    planned = first_transport(problem, result)[1]   # as the run draws it
                    rng = np.random.default_rng(step["macro_step"])  # the same for both
                    near[a] = float(near_obstacle_hits(planned, obstacles, rng).mean())
                    binding[a] = int(result.binding_rows)
                rows.append({"robots": robots, "run": run.name, "macro_step": step["macro_step"],
                             "near_005": near[0.05], "near_03": near[0.3],
                             "binding_005": binding[0.05], "binding_03": binding[0.3]})
                r = rows[-1]
                print(f"{run.name} step {r['macro_step']}: planned mass within "
                      f"{NEAR_OBSTACLE_M:g} m "
                      f"{100 * r['near_005']:.2f} % (alpha 0.05, {r['binding_005']} binding) vs "
                      f"{100 * r['near_03']:.2f} % (alpha 0.3, {r['binding_03']} binding)")
        diff = np.array([r["near_005"] - r["near_03"] for r in rows])
        if len(diff):
            print(f"{robots} robots: {len(diff)} binding states from {len(alpha_runs(robots))} "
                  f"runs; planned mass near obstacles, alpha 0.05 minus 0.3: mean "
                  f"{100 * diff.mean():+.3f} % (median {100 * np.median(diff):+.3f} %), "
                  f"smaller at 0.05 at {int((diff < 0).sum())}, equal at "
                  f"{int((diff == 0).sum())}, larger at {int((diff > 0).sum())}; mean "
                  f"{100 * np.mean([r['near_005'] for r in rows]):.2f} % against "
                  f"{100 * np.mean([r['near_03'] for r in rows]):.2f} %, standard error of "
                  f"the mean difference {100 * diff.std(ddof=1) / np.sqrt(len(diff)):.3f} %; "
                  f"re-solved, a CVaR row binds at alpha 0.05 in "
                  f"{sum(r['binding_005'] > 0 for r in rows)} and at alpha 0.3 in "
                  f"{sum(r['binding_03'] > 0 for r in rows)} of {len(rows)}")
        out += rows
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

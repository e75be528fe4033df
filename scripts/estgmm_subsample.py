"""Does EstGMM's component count follow the swarm's spatial structure or its sample size?

    python scripts/estgmm_subsample.py RUN_DIR [RUN_DIR ...] [--robots 1000] [--draws 5]

For each C-ROVER run (``crover run`` with its ``trajectories.npz`` and ``plan.json``),
at every macro step k >= 1, EstGMM (``MacroPlanner.estimate``: Alg. 1 with the weight
floor ``min_component_weight``) is evaluated on the robots' recorded positions at that
step, against the mixture planned for it (``next_state`` of step k - 1's plan, or the
target on the final approach), as the closed loop did:

* on all robots: this must give the recorded state's component count (checked, and the
  steps where it does not are counted);
* on ``--draws`` random subsets of ``--robots`` robots (the same spatial spread, a tenth of
  the sample at 10,000 robots): if their component count is the full swarm's, K follows
  the swarm's spread; if it is lower, K grows with the sample size.

Prints one row per run: macro steps, components of the recorded states (mean), of the
full re-estimate, of the subsets (mean, and the mean over steps of |K_sub - K_full|),
and the share of steps where the subsets' mean is within 0.5 of K_full.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from crover_opt.gmm import GaussianMixture
from crover_opt.guidance import plan_estimate
from crover_opt.macro.planner import MacroPlanner
from crover_opt.scenario import load_scenario
from crover_opt.sim.record import plan_steps, read_trajectories


def planned_for(planner: MacroPlanner, step: dict) -> GaussianMixture:
    """The mixture EstGMM compared the robots with after ``step`` (GMMGuidance.observe):
    the step's plan folded by ``next_state``'s rule, or the target on the final approach."""
    planned = GaussianMixture.from_dict(step["planned"])
    if planner.at_target(planned):
        return planner.swarm.target
    s = planner.settings
    return planned.merged_small(s.min_component_weight, s.max_components)


def study(run: Path, robots: int, draws: int, seed: int = 0) -> dict:
    metrics = json.loads((run / "metrics.json").read_text())
    scenario = load_scenario(metrics["scenario"], robots=int(metrics["n_robots"]),
                             seed=int(metrics["seed"]), alpha=metrics.get("alpha"),
                             kappa=metrics.get("kappa"))
    planner = MacroPlanner(scenario)
    positions = read_trajectories(run / "trajectories.npz")["positions"]
    steps = plan_steps(run)
    rng = np.random.default_rng(seed)
    recorded, full, sub, gap, agree, mismatch = [], [], [], [], 0, 0
    for before, step in zip(steps[:-1], steps[1:], strict=True):
        planned = planned_for(planner, before)
        x = positions[int(step["control_step"])]
        k_rec = len(plan_estimate(step)["weights"])
        k_full = planner.estimate(x, planned).gmm.n_components
        mismatch += k_full != k_rec
        picks = [rng.choice(len(x), size=min(robots, len(x)), replace=False)
                 for _ in range(draws)]
        k_sub = np.mean([planner.estimate(x[p], planned).gmm.n_components for p in picks])
        recorded.append(k_rec)
        full.append(k_full)
        sub.append(k_sub)
        gap.append(abs(k_sub - k_full))
        agree += abs(k_sub - k_full) <= 0.5
    n = len(full)
    return {"run": run.name, "robots": int(metrics["n_robots"]), "steps": n,
            "k_recorded": float(np.mean(recorded)), "k_full": float(np.mean(full)),
            "k_sub": float(np.mean(sub)), "gap": float(np.mean(gap)),
            "agree": agree / max(n, 1), "mismatch": mismatch}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, nargs="+")
    ap.add_argument("--robots", type=int, default=1000, help="robots per subset")
    ap.add_argument("--draws", type=int, default=5, help="subsets per macro step")
    args = ap.parse_args(argv)
    print(f"| run | N_r | macro steps | K recorded | K re-estimated (all robots) | steps "
          f"where it differs from the record | K of {args.robots}-robot subsets | mean "
          f"abs(K_sub - K_all) | steps within 0.5 |")
    print("|---|---|---|---|---|---|---|---|---|")
    for run in args.runs:
        r = study(run, args.robots, args.draws)
        print(f"| {r['run']} | {r['robots']} | {r['steps']} | {r['k_recorded']:.2f} | "
              f"{r['k_full']:.2f} | {r['mismatch']} | {r['k_sub']:.2f} | {r['gap']:.2f} | "
              f"{100 * r['agree']:.0f} % |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Where a run's planning time goes as the swarm grows: OptiGMM's time per SCP iteration
per Gaussian component, and EstGMM's time, from the runs' ``plan.json`` (docs/scaling.md)::

    python scripts/planning_by_components.py LABEL=RUN_DIR [LABEL=RUN_DIR ...]

For each run: macro steps, the mixture's components per macro step (mean, max), OptiGMM's
SCP iterations and time per macro step, its median time per iteration and per iteration
and component, and EstGMM's mean time (macro step 0's fit from the start positions left
out).  If the time per iteration and component is the same at every size, t_p per macro
step grows with the mixture the swarm spreads over, not with the number of robots.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from crover_opt.guidance import plan_estimate
from crover_opt.sim.record import plan_steps


def summary(folder: Path) -> dict:
    steps = plan_steps(folder)
    k = np.array([len(plan_estimate(s)["weights"]) for s in steps])
    iterations = np.array([max(int(s["optigmm"]["iterations"]), 1) for s in steps])
    optigmm = np.array([s["optigmm"]["time_s"] for s in steps])
    estimation = np.array([s["estimation_time_s"] for s in steps])
    return {"macro_steps": len(steps), "components_mean": float(k.mean()),
            "components_max": int(k.max()), "iterations_mean": float(iterations.mean()),
            "optigmm_s": float(optigmm.mean()),
            "per_iteration_ms": float(np.median(optigmm / iterations) * 1e3),
            "per_iteration_component_ms": float(np.median(optigmm / iterations / k) * 1e3),
            "estgmm_ms": float(estimation[1:].mean() * 1e3) if len(steps) > 1 else float("nan")}


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__)
        return 2
    print("| run | macro steps | components mean (max) | SCP iterations | OptiGMM per macro "
          "step (s) | per iteration (ms) | per iteration and component (ms) | EstGMM (ms) |")
    print("|---|---|---|---|---|---|---|---|")
    for arg in argv:
        label, _, folder = arg.partition("=")
        run = Path(folder or label)
        if not (run / "plan.json").is_file():
            print(f"error: no plan.json in {run}", file=sys.stderr)
            return 2
        s = summary(run)
        print(f"| {label} | {s['macro_steps']} | {s['components_mean']:.1f} "
              f"({s['components_max']}) | {s['iterations_mean']:.1f} | {s['optigmm_s']:.3f} | "
              f"{s['per_iteration_ms']:.1f} | {s['per_iteration_component_ms']:.2f} | "
              f"{s['estgmm_ms']:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""Macro rollouts of every bundled scenario over a few (kappa, alpha) pairs.

Usage: .venv/bin/python -m scripts.macro_sweep
Prints, per rollout, the macro steps, whether the plan reached the target, OptiGMM's
statuses, the largest exact CVaR violation of any answer and the planning time.
"""

from __future__ import annotations

import collections
import time

from crover_opt.macro.planner import MacroPlanner, macro_rollout
from crover_opt.scenario import bundled_scenarios, load_scenario

SETTINGS = [(5.0, 0.05), (0.0, 0.05), (5.0, 0.01), (10.0, 0.3)]


def main() -> None:
    for name in bundled_scenarios():
        for kappa, alpha in SETTINGS:
            scenario = load_scenario(name, kappa=kappa, alpha=alpha)
            planner = MacroPlanner(scenario)
            t0 = time.perf_counter()
            steps = macro_rollout(scenario, max_steps=80, planner=planner)
            wall = time.perf_counter() - t0
            statuses = dict(collections.Counter(s.result.status for s in steps))
            reached = planner.at_target(planner.next_state(steps[-1].result))
            violation = max(s.result.max_cvar_violation for s in steps)
            planning = sum(s.result.time_s for s in steps)
            print(f"{name:<16} kappa={kappa:<4} alpha={alpha:<5} steps={len(steps):<3} "
                  f"reached={reached!s:<5} statuses={statuses} max_violation={violation:g} "
                  f"planning={planning:.2f}s wall={wall:.1f}s", flush=True)


if __name__ == "__main__":
    main()

"""Where the exact DMPC's time goes: Ipopt's iterations and CasADi's function evaluations
per solve, over a closed-loop run of a lab (docs/perf_control_step.md, session 28)::

    python scripts/perf/exact_dmpc_stats.py [SCENARIO [MACRO_STEPS]]     # uav_lab 2

Prints the wall time of the run, the number of solves, and per solve the mean, median and
90th percentile of Ipopt's iterations, the solve's wall time, the Gauss-Newton fall-backs
and the wall time of each NLP function CasADi evaluated (``stats()`` of the compiled
solver).
"""

import collections
import sys
import time

import numpy as np

import crover_opt.micro.dmpc as dmpc
from crover_opt.micro.controller import ControlConfig
from crover_opt.scenario import load_scenario
from crover_opt.sim.loop import LoopConfig, run_closed_loop

FUNCTIONS = ("t_wall_nlp_f", "t_wall_nlp_g", "t_wall_nlp_grad_f", "t_wall_nlp_jac_g",
             "t_wall_nlp_hess_l")

stats = collections.defaultdict(list)
solve = dmpc.ExactDMPC.solve


def solve_and_count(self, *args, **kwargs):
    solution = solve(self, *args, **kwargs)
    st = self._fn.stats()
    stats["iterations"].append(st.get("iter_count", np.nan))
    stats["solve_s"].append(solution.time_s)
    stats["fallback"].append(solution.fallback)
    for key in FUNCTIONS:
        stats[key].append(st.get(key, np.nan))
    return solution


dmpc.ExactDMPC.solve = solve_and_count
scenario = load_scenario(sys.argv[1] if len(sys.argv) > 1 else "uav_lab")
steps = int(sys.argv[2]) if len(sys.argv) > 2 else 2
t0 = time.perf_counter()
run_closed_loop(scenario, LoopConfig(max_macro_steps=steps,
                                     control=ControlConfig(solver="exact")))
print(f"wall {time.perf_counter() - t0:.1f} s, {len(stats['iterations'])} solves")
for key, values in stats.items():
    v = np.asarray(values, dtype=float)
    if np.isfinite(v).any():
        print(f"{key}: mean {np.nanmean(v):.4g}, median {np.nanmedian(v):.4g}, "
              f"p90 {np.nanpercentile(v, 90):.4g}")

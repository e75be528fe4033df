"""Usage: admm_share.py SCENARIO ROBOTS MAX_MACRO_STEPS OUT_DIR (prints one JSON line).

How often the ADMM fall-back's answer is used (violation <= brake_residual) for robots
the active set proved infeasible vs stopped at its iteration limit; and its share of time."""
import json
import sys
import time

import numpy as np

from crover_opt.micro import fast_dmpc as fd
from crover_opt.micro.active_set import INFEASIBLE, ITERATION_LIMIT, OPTIMAL
from crover_opt.runspec import RunSpec, execute

stats = {"qps": 0, "infeasible": 0, "limit": 0, "infeasible_used": 0, "limit_used": 0,
         "t_active": 0.0, "t_admm": 0.0}
orig_solve, orig_admm = fd.solve_qps, fd.admm_qps
last = {}

def solve_qps(h, g, gmat, lo, hi, *a, **k):
    t0 = time.perf_counter()
    x, y, status, its = orig_solve(h, g, gmat, lo, hi, *a, **k)
    stats["t_active"] += time.perf_counter() - t0
    stats["qps"] += len(status)
    last["status"] = status.copy()
    stats["infeasible"] += int((status == INFEASIBLE).sum())
    stats["limit"] += int((status == ITERATION_LIMIT).sum())
    return x, y, status, its

def admm_qps(h, g, gmat, lo, hi, y, **k):
    t0 = time.perf_counter()
    x, z, y2, its = orig_admm(h, g, gmat, lo, hi, y, **k)
    stats["t_admm"] += time.perf_counter() - t0
    gmat.shape[2]
    cx = np.concatenate([x, (gmat @ x[..., None])[..., 0]], axis=1)
    viol = np.maximum(np.maximum(lo - cx, cx - hi), 0.0).max(axis=1)
    st = last["status"][last["status"] != OPTIMAL]
    used = viol <= 1e-2
    stats["infeasible_used"] += int((used & (st == INFEASIBLE)).sum())
    stats["limit_used"] += int((used & (st == ITERATION_LIMIT)).sum())
    return x, z, y2, its

fd.solve_qps, fd.admm_qps = solve_qps, admm_qps
spec = RunSpec(sys.argv[1], robots=int(sys.argv[2]), max_macro_steps=int(sys.argv[3]),
               picture=False)
run = execute(spec, sys.argv[4], command=["probe"])
m = run.metrics
stats.update(t_c=m["t_c_s"], us=m["t_c_per_robot_step_us"], reached=m["reached_fraction"])
print(json.dumps(stats))

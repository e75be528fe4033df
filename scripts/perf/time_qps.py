"""Time ``solve_qps`` on pickled QP data ``((h, g, gmat, lo, hi), kwargs)``, best of R::

    python scripts/perf/time_qps.py QP.pkl [R] [OUT.pkl]
"""

import pickle
import sys
import time

import numpy as np

from crover_opt.micro.active_set import solve_qps

with open(sys.argv[1], "rb") as f:
    args, kwargs = pickle.load(f)
reps = int(sys.argv[2]) if len(sys.argv) > 2 else 5
solve_qps(*[a[:10] for a in args], **kwargs)
best = np.inf
for _ in range(reps):
    t0 = time.perf_counter()
    res = solve_qps(*args, **kwargs)
    best = min(best, time.perf_counter() - t0)
r = len(args[1])
print(f"solve_qps: {best / r * 1e6:.2f} us per QP, rows {args[2].shape[1]}, "
      f"iterations mean {res[3].mean():.1f}, status {np.bincount(res[2]).tolist()}")
if len(sys.argv) > 3:
    with open(sys.argv[3], "wb") as f:
        pickle.dump(res, f)

"""The first EM's wall time with the machine's BLAS and OpenMP threads against one thread.

    .venv/bin/python scripts/em_threads.py [--rounds 7] [--scenarios scenario1 scenario2]

C-ROVER's first estimation (Alg. 3 line 2, ``GMMGuidance.start``) fits p_0 by EM with BIC
over 1-8 components (``macro.estimation.initial_gmm``, scikit-learn's GaussianMixture,
whose k-means start runs OpenMP threads and whose M-step calls BLAS and LAPACK on 2 x 2
matrices).  It is counted in t_p.  Since session 32 ``gmm.fit_gmm`` limits BLAS and
OpenMP to one thread for its fits.  This fits the start positions of every size and seed
of the reproduction's comparison cells, in rounds that alternate the two settings, as
``fit_gmm`` does (one thread) and with its limit lifted (the threads as loaded), and
reports per cell the minimum and median seconds of each and whether the two fits are the
same to the bit.  Run it alone on the machine: its times are the point.
"""

from __future__ import annotations

import argparse
import time
from contextlib import nullcontext
from unittest import mock

import numpy as np
import threadpoolctl

from crover_opt import gmm as gmm_module
from crover_opt.macro.estimation import initial_gmm
from crover_opt.reproduce.grid import COMPARISON_SCENARIOS, FULL, Grid


def as_loaded():
    """``fit_gmm``'s one-thread limit lifted: the pools as loaded."""
    return mock.patch.object(gmm_module, "one_thread", nullcontext)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--scenarios", nargs="+", default=list(COMPARISON_SCENARIOS.values()))
    args = ap.parse_args(argv)
    grid, fits, cells = Grid(FULL), {}, {}
    for scenario in args.scenarios:
        for n in FULL.sizes:
            cells[(scenario, n)] = []
            for spec in grid.comparison_cell(scenario, "crover", n):   # the cell's seeds
                loaded = spec.load_scenario()
                swarm = loaded.swarm       # as GMMGuidance.start reads it (planner.swarm)
                fits[spec.run_id] = (loaded.start_positions, swarm.seed,
                                     swarm.robot.radius ** 2)
                cells[(scenario, n)].append(spec.run_id)
    pools = [(i["user_api"], i["num_threads"]) for i in threadpoolctl.threadpool_info()]
    print(f"threads as loaded: {pools}")
    settings = {"as loaded": as_loaded, "one thread": nullcontext}
    times = {(key, name): [] for key in fits for name in settings}
    answers = {}
    for _ in range(args.rounds + 1):                        # the first round warms up
        for key, (x, seed, floor) in fits.items():
            for name, limit in settings.items():
                with limit():
                    t0 = time.perf_counter()
                    gmm = initial_gmm(x, seed=seed, min_variance=floor)
                    times[(key, name)].append(time.perf_counter() - t0)
                answers.setdefault((key, name), gmm)
    print("| scenario | N_r | as loaded: min / median (s) | one thread: min / median (s) "
          "| median ratio | fits the same |")
    print("|---|---|---|---|---|---|")
    for (scenario, n), run_ids in cells.items():
        summary = {}
        for name in settings:
            per = [np.asarray(times[(run_id, name)][1:]) for run_id in run_ids]
            summary[name] = (np.mean([p.min() for p in per]),
                             np.mean([np.median(p) for p in per]))
        identical = all(answers[(run_id, "as loaded")].to_dict()
                        == answers[(run_id, "one thread")].to_dict() for run_id in run_ids)
        a, b = summary["as loaded"], summary["one thread"]
        print(f"| {scenario} | {n} | {a[0]:.3f} / {a[1]:.3f} | {b[0]:.3f} / {b[1]:.3f} "
              f"| {a[1] / b[1]:.2f} | {'yes' if identical else 'NO'} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

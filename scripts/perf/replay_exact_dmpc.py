"""The exact DMPC's solves of a lab run, recorded once and replayed: solver variants timed on
the same calls, their answers compared (docs/perf_control_step.md, session 30)::

    python scripts/perf/replay_exact_dmpc.py record uav_lab 1 calls.pkl   # 1 macro step
    CROVER_CODEGEN=0 python scripts/perf/replay_exact_dmpc.py replay calls.pkl plain.npy
    python scripts/perf/replay_exact_dmpc.py replay calls.pkl compiled.npy
    python scripts/perf/replay_exact_dmpc.py compare plain.npy compiled.npy

``record`` runs the lab's closed loop with the exact DMPC and keeps every robot's calls in
order (``solve``'s state, waypoints, ORCA and obstacle rows; ``applied``'s input).
``replay`` gives each robot's calls to a controller of its own (its warm start then
evolves as in the run, from the solver's own answers), and prints the first controller's
build time and per solve the mean, median and 90th percentile of the wall time, and Ipopt's
iterations; it saves every applied input.  ``compare`` prints the largest difference.
"""

from __future__ import annotations

import pickle
import sys
import time

import numpy as np


def record(lab: str, macro_steps: int, out: str) -> None:
    import crover_opt.micro.dmpc as dmpc
    from crover_opt.micro.controller import ControlConfig
    from crover_opt.scenario import load_scenario
    from crover_opt.sim.loop import LoopConfig, run_closed_loop

    calls: dict[int, list] = {}
    solve, applied = dmpc.ExactDMPC.solve, dmpc.ExactDMPC.applied

    def copy(rows):
        return None if rows is None else tuple(np.array(a, copy=True) for a in rows)

    def recorded_solve(self, state, reference, *, orca=None, obstacles=None):
        calls.setdefault(id(self), []).append(
            ("solve", np.array(state, copy=True), np.array(reference, copy=True),
             copy(orca), copy(obstacles)))
        return solve(self, state, reference, orca=orca, obstacles=obstacles)

    def recorded_applied(self, u):
        calls.setdefault(id(self), []).append(("applied", np.array(u, copy=True)))
        return applied(self, u)

    dmpc.ExactDMPC.solve, dmpc.ExactDMPC.applied = recorded_solve, recorded_applied
    run_closed_loop(load_scenario(lab), LoopConfig(max_macro_steps=macro_steps,
                                                   control=ControlConfig(solver="exact")))
    with open(out, "wb") as f:
        pickle.dump({"lab": lab, "robots": list(calls.values())}, f)
    print(f"{sum(len(c) for c in calls.values())} calls of {len(calls)} robots -> {out}")


def replay(calls_file: str, out: str) -> None:
    from crover_opt.micro.dmpc import ExactDMPC
    from crover_opt.micro.models import model_for_robot
    from crover_opt.scenario import load_scenario

    with open(calls_file, "rb") as f:
        calls = pickle.load(f)
    scenario = load_scenario(calls["lab"])
    model = model_for_robot(scenario.swarm.robot, dt=scenario.controller.dt)
    t0 = time.perf_counter()
    ctl = ExactDMPC(model)
    build = time.perf_counter() - t0
    times, inputs, iterations = [], [], []
    for k, robot in enumerate(calls["robots"]):
        if k:
            ctl = ExactDMPC(model)    # a fresh robot: its warm start from nothing
        for call in robot:
            if call[0] == "applied":
                ctl.applied(call[1])
                continue
            _, state, reference, orca, obstacles = call
            sol = ctl.solve(state, reference, orca=orca, obstacles=obstacles)
            times.append(sol.time_s)
            inputs.append(sol.u)
            iterations.append(ctl._fn.stats().get("iter_count", np.nan))
    np.save(out, np.array(inputs))
    ms = 1e3 * np.array(times)
    print(f"{type(ctl._fn).__name__}: build {build:.2f} s, {len(ms)} solves, mean "
          f"{ms.mean():.2f} ms, median {np.median(ms):.2f}, p90 {np.percentile(ms, 90):.2f}, "
          f"iterations {np.nanmean(iterations):.2f}")


def compare(a: str, b: str) -> None:
    x, y = np.load(a), np.load(b)
    print(f"{len(x)} inputs, largest difference {np.abs(x - y).max():.3g}, "
          f"identical: {np.array_equal(x, y)}")


if __name__ == "__main__":
    command, *args = sys.argv[1:]
    if command == "record":
        record(args[0], int(args[1]), args[2])
    elif command == "replay":
        replay(*args)
    elif command == "compare":
        compare(*args)
    else:
        raise SystemExit(__doc__)

"""Fingerprints of short closed-loop runs, to show that a refactoring changes no answer.

Run it on two checkouts and compare the lines (issue 15's before/after check)::

    git worktree add /tmp/before HEAD~1
    PYTHONPATH=/tmp/before .venv/bin/python scripts/bit_identity.py > /tmp/before.txt
    .venv/bin/python scripts/bit_identity.py > /tmp/after.txt
    diff /tmp/before.txt /tmp/after.txt && echo bit-identical

Each line: the case, a SHA-256 of the trajectories (true positions and headings at every
controller step), and a SHA-256 of plan.json's planning records without their timings.
"""

from __future__ import annotations

import argparse
import hashlib
import json

import numpy as np

# (scenario, robots or None for the file's, method, macro steps)
CASES = (("scenario1", 250, "crover", 3), ("ddr_lab", None, "crover", 3),
         ("scenario1", 50, "fc", 3), ("scenario1", 25, "tube", 3),
         ("scenario1", 50, "cc-adoc", 2),
         ("scenario2", 50, "kappa0", 2),
         ("agv_lab", None, "crover", 2))   # Ackermann, the lab's exact DMPC
# Wall-clock entries of the planning records (they differ from run to run): OptiGMM's
# time_s and, since 66e3f31, each macro step's estimation_time_s.
TIMING_KEYS = ("time_s", "estimation_time_s")


def untimed(record):
    """The planning records (plan.json's, or a run's ``plans``) without their timings."""
    if isinstance(record, dict):
        return {k: untimed(v) for k, v in record.items() if k not in TIMING_KEYS}
    if isinstance(record, list):
        return [untimed(v) for v in record]
    return record


def fingerprint(scenario: str, robots, method: str, macro_steps: int) -> str:
    from crover_opt.baselines import run_method
    from crover_opt.scenario import load_scenario
    from crover_opt.sim.loop import LoopConfig

    run = run_method(load_scenario(scenario, robots=robots), method,
                     LoopConfig(max_macro_steps=macro_steps))
    motion = hashlib.sha256(np.ascontiguousarray(run.positions).tobytes()
                            + np.ascontiguousarray(run.headings).tobytes()).hexdigest()
    plans = hashlib.sha256(json.dumps(untimed(run.plans), sort_keys=True,
                                      default=str).encode()).hexdigest()
    return (f"{scenario} n={robots} {method} k={macro_steps}: steps {run.control_steps} "
            f"motion {motion[:16]} plans {plans[:16]}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", help="run only the cases whose scenario or method is this")
    args = parser.parse_args()
    for case in CASES:
        if args.only in (None, case[0], case[2]):
            print(fingerprint(*case), flush=True)


if __name__ == "__main__":
    main()

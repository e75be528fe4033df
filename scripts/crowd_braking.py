"""The 100-robot antipodal exchange with and without room to stop before neighbours.

The crowd of ``tests/unit/test_controller.py`` (differential drive, the whole controller:
ORCA, buffered-Voronoi rows, the first-move filter, the right-hand rule): 100 robots on a
circle of 12 m swap with their antipodes, waypoints at full speed toward the goal, turned
``--bias`` rad right while more than 2 m away (0 is perfect symmetry).  For
``ControlConfig.pair_braking_room`` off and on it prints the share of robots that arrived
(within 0.5 m of the goal) in ``--seconds``, the times by which 90 % and all had arrived and
their mean first-arrival time, the robot-steps whose forward speed changed by more than
a_max dt (``accel_breaks``: safety came first), the smallest clearance between two robots
(centre distance minus two radii) and the mean distance driven.  Nothing is random.

    .venv/bin/python scripts/crowd_braking.py [--robots 100] [--bias 0.3 0.0] [--seconds 120]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))   # the tests' exchange

from crover_opt.micro.controller import ControlConfig  # noqa: E402
from tests.unit.test_controller import exchange  # noqa: E402


def summary(n_robots: int, circle_radius: float, seconds: float, bias: float,
            config: ControlConfig) -> dict:
    """One exchange (``tests.unit.test_controller.exchange``, dt 0.1 s); the figures named
    in the module's docstring."""
    run = exchange(n_robots, circle_radius, int(round(seconds / 0.1)), bias=bias,
                   config=config)
    arrived = np.isfinite(run.first_arrival)
    ordered = np.sort(run.first_arrival)
    return {"arrived": float(arrived.mean()),
            "t90_s": float(ordered[int(np.ceil(0.9 * n_robots)) - 1]),
            "t_last_s": float(ordered[-1]),
            "t_mean_s": float(run.first_arrival[arrived].mean()) if arrived.any() else np.nan,
            "accel_breaks": int(run.accel_breaks), "min_dij_m": float(run.worst),
            "driven_m": float(run.driven.mean())}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=100)
    parser.add_argument("--radius", type=float, default=12.0, help="circle radius (m)")
    parser.add_argument("--bias", type=float, nargs="+", default=[0.3, 0.0])
    parser.add_argument("--seconds", type=float, default=120.0)
    args = parser.parse_args(argv)
    print("| bias (rad) | pair_braking_room | arrived | t 90 % (s) | t last (s) | "
          "t mean (s) | accel_breaks | min d_ij (m) | driven (m) |", flush=True)
    print("|---|---|---|---|---|---|---|---|---|")
    for bias in args.bias:
        for room in (False, True):
            r = summary(args.robots, args.radius, args.seconds, bias,
                        ControlConfig(pair_braking_room=room))
            print(f"| {bias:g} | {'on' if room else 'off'} | {r['arrived']:.0%} | "
                  f"{r['t90_s']:.1f} | {r['t_last_s']:.1f} | {r['t_mean_s']:.1f} | "
                  f"{r['accel_breaks']} | {r['min_dij_m']:.3f} | {r['driven_m']:.2f} |",
                  flush=True)


if __name__ == "__main__":
    main()

"""PC's soft-collision price (``baselines/pc.py``'s SOFT_COLLISION_WEIGHT), swept over seeds.

Each candidate price runs PC on a scenario for several start seeds (``--seeds``) to the
scenario's time bound (or ``--max-time``) and reports per price: runs that arrived, the
mean reached share, the worst min d_ij and min d_io (negative: contact, which PC's soft
constraints allow) and the mean simulated time of the runs that arrived.

    .venv/bin/python scripts/pc_weight_sweep.py --scenario scenario1 --robots 25 \\
        --weights 300 1000 3000 10000 --seeds 0 1 2
"""

from __future__ import annotations

import argparse

import numpy as np


def run(scenario_name: str, robots: int, seed: int, weight: float, max_time: float | None):
    from crover_opt import load_scenario
    from crover_opt.baselines.pc import TargetPointGuidance
    from crover_opt.micro.models import model_for_robot
    from crover_opt.sim.loop import LoopConfig, run_closed_loop

    scenario = load_scenario(scenario_name, robots=robots, seed=seed)
    model = model_for_robot(scenario.swarm.robot, dt=scenario.controller.dt)
    cfg = LoopConfig(max_time=max_time) if max_time else LoopConfig()
    guidance = TargetPointGuidance(scenario, model, soft_collision_weight=weight)
    return run_closed_loop(scenario, cfg, guidance=guidance, model=model).metrics


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="scenario1")
    ap.add_argument("--robots", type=int, default=25)
    ap.add_argument("--weights", type=float, nargs="+", default=[300, 1000, 3000, 10000])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--max-time", type=float, default=None)
    args = ap.parse_args(argv)
    print(f"PC on {args.scenario}, {args.robots} robots, seeds {args.seeds}\n")
    print("| price per metre | arrived | reached (mean) | min d_ij (m), worst | "
          "min d_io (m), worst | simulated time of arrived runs (s), mean |")
    print("|---|---|---|---|---|---|")
    for w in args.weights:
        ms = [run(args.scenario, args.robots, s, w, args.max_time) for s in args.seeds]
        arrived = [m for m in ms if m["stopped"] == "arrived"]
        t = np.mean([m["sim_time_s"] for m in arrived]) if arrived else float("nan")
        print(f"| {w:g} | {len(arrived)} of {len(ms)} | "
              f"{np.mean([m['reached_fraction'] for m in ms]):.2f} | "
              f"{min(m['min_dij_m'] for m in ms):.3f} | {min(m['min_dio_m'] for m in ms):.3f} | "
              f"{t:.1f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Replay the inputs captured by capture_crowd.py (docs/perf_control_step.md, "The crowd")::

    python scripts/perf/replay_crowd.py DIR [--out FILE] [--reps R]

For every ``step_<s>.pkl`` in DIR: one control step of a fresh controller put in the
captured state, per-part times (us per robot-step) as one JSON line; for every
``apf_<m>.pkl`` / ``transport_<m>.pkl``: ``apf_waypoints`` / ``transport_targets``.
With ``--out`` every output array is pickled too, to compare two trees array by array.
The best of ``--reps`` runs is reported (the machine is shared).
"""

import argparse
import copy
import glob
import json
import os
import pickle
import re
import time

import numpy as np

from crover_opt.macro.guidance import crover_guidance
from crover_opt.micro import apf
from crover_opt.micro.controller import ControlConfig, SwarmController
from crover_opt.micro.dmpc import DMPCConfig
from crover_opt.micro.models import model_for_robot
from crover_opt.micro.warmup import warm_up
from crover_opt.scenario import load_scenario
from crover_opt.sim.loop import LoopConfig

parser = argparse.ArgumentParser()
parser.add_argument("dir")
parser.add_argument("--out")
parser.add_argument("--reps", type=int, default=1)
parser.add_argument("--only", choices=("step", "apf", "transport"))
args = parser.parse_args()


def _load(path):
    with open(path, "rb") as f:
        return pickle.load(f)


def _index(path):
    return int(re.search(r"_(\d+)\.pkl$", path).group(1))


outputs = {}
steps = sorted(glob.glob(os.path.join(args.dir, "step_*.pkl")), key=_index)
if args.only in (None, "step") and steps:
    first = _load(steps[0])
    n = len(first["args"][0])
    scenario = load_scenario("scenario1", robots=n)
    model = model_for_robot(scenario.swarm.robot, dt=scenario.controller.dt)
    guidance = crover_guidance(scenario, model, LoopConfig())
    control = guidance.control or ControlConfig(
        solver=scenario.controller.dmpc,
        dmpc=DMPCConfig(horizon=scenario.controller.horizon))
    warm_up(model)
    for path in steps:
        cap = _load(path)
        best = None
        for _ in range(args.reps):
            ctl = SwarmController(model, n, guidance.obstacles, config=control,
                                  workspace=scenario.workspace.bounds)
            for k, v in cap["state"].items():
                setattr(ctl, k, copy.deepcopy(v))
            for k, v in cap["fast"].items():
                setattr(ctl._fast, k, copy.deepcopy(v))
            t0 = time.perf_counter()
            u, report = ctl.step(*cap["args"], active=cap["active"])
            total = time.perf_counter() - t0
            times = {k: v / n * 1e6 for k, v in report.times.items()}
            times["t_c"] = total / n * 1e6
            if best is None or times["t_c"] < best["t_c"]:
                best = times
        rows = ctl._fast.last_active_set_failures
        print(json.dumps({"case": os.path.basename(path), "n": n, "admm_robots": rows,
                          **{k: round(v, 2) for k, v in best.items()}}), flush=True)
        outputs[os.path.basename(path)] = {
            "u": u, "u_nominal": ctl._fast.u_nominal, "u_prev": ctl._fast.u_prev,
            "dual": ctl._fast._dual, "speed": ctl._speed, "failures": report.failures,
            "filtered": report.filtered}

for kind, fn in (("apf", apf.apf_waypoints), ("transport", apf.transport_targets)):
    if args.only not in (None, kind):
        continue
    for path in sorted(glob.glob(os.path.join(args.dir, f"{kind}_*.pkl")), key=_index):
        a, kw = _load(path)
        n = len(np.atleast_2d(a[0]))
        best = np.inf
        for _ in range(args.reps):
            t0 = time.perf_counter()
            res = fn(*a, **kw)
            best = min(best, time.perf_counter() - t0)
        print(json.dumps({"case": os.path.basename(path), "n": n,
                          "us_per_robot": round(best / n * 1e6, 2)}), flush=True)
        outputs[os.path.basename(path)] = {"out": res}

if args.out:
    with open(args.out, "wb") as f:
        pickle.dump(outputs, f, protocol=pickle.HIGHEST_PROTOCOL)

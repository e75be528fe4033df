"""cProfile of one captured control step (capture_crowd.py), after a warm-up run of it::

    python scripts/perf/profile_crowd.py DIR/step_<s>.pkl [N_LINES]
"""

import copy
import cProfile
import pickle
import pstats
import sys

from crover_opt.macro.guidance import crover_guidance
from crover_opt.micro.controller import ControlConfig, SwarmController
from crover_opt.micro.dmpc import DMPCConfig
from crover_opt.micro.models import model_for_robot
from crover_opt.micro.warmup import warm_up
from crover_opt.scenario import load_scenario
from crover_opt.sim.loop import LoopConfig

with open(sys.argv[1], "rb") as f:
    cap = pickle.load(f)
n = len(cap["args"][0])
scenario = load_scenario("scenario1", robots=n)
model = model_for_robot(scenario.swarm.robot, dt=scenario.controller.dt)
guidance = crover_guidance(scenario, model, LoopConfig())
control = guidance.control or ControlConfig(
    solver=scenario.controller.dmpc, dmpc=DMPCConfig(horizon=scenario.controller.horizon))
warm_up(model)


def fresh():
    ctl = SwarmController(model, n, guidance.obstacles, config=control,
                          workspace=scenario.workspace.bounds)
    for k, v in cap["state"].items():
        setattr(ctl, k, copy.deepcopy(v))
    for k, v in cap["fast"].items():
        setattr(ctl._fast, k, copy.deepcopy(v))
    return ctl


fresh().step(*cap["args"], active=cap["active"])
ctl = fresh()
profile = cProfile.Profile()
profile.enable()
ctl.step(*cap["args"], active=cap["active"])
profile.disable()
pstats.Stats(profile).sort_stats("tottime").print_stats(int(sys.argv[2]) if len(sys.argv) > 2
                                                       else 30)

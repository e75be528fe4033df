"""Capture the controller's and the APF's inputs of a crowded scenario1 run, for replay
(docs/perf_control_step.md, "The crowd")::

    python scripts/perf/capture_crowd.py N K OUT [EVERY [FROM]]

runs scenario1 with N robots for K macro steps and pickles into OUT/: the inputs of
``apf_waypoints`` and ``transport_targets`` at every macro step (``apf_<m>.pkl``,
``transport_<m>.pkl``), and from control step FROM on every EVERY-th step the inputs of
``SwarmController.step`` with the controller's state (``step_<s>.pkl``).
"""

import copy
import os
import pickle
import sys

import crover_opt.macro.guidance as guidance
from crover_opt.micro import apf
from crover_opt.micro.controller import SwarmController
from crover_opt.scenario import load_scenario
from crover_opt.sim.loop import LoopConfig, run_closed_loop

n, macro, out = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
every = int(sys.argv[4]) if len(sys.argv) > 4 else 72
first = int(sys.argv[5]) if len(sys.argv) > 5 else 0
os.makedirs(out, exist_ok=True)
count = {"apf": 0, "transport": 0, "step": 0}

# controller attributes that carry over from step to step
STATE = ("_still", "_blocked", "_detour", "_reverse", "_last_p", "_speed")
FAST = ("u_nominal", "u_prev", "_dual")


def _dump(name, obj):
    with open(os.path.join(out, name), "wb") as f:
        pickle.dump(obj, f, protocol=pickle.HIGHEST_PROTOCOL)


def _wrap(kind, fn):
    def wrapped(*args, **kwargs):
        _dump(f"{kind}_{count[kind]}.pkl", (args, kwargs))
        count[kind] += 1
        return fn(*args, **kwargs)
    return wrapped


guidance.apf_waypoints = _wrap("apf", apf.apf_waypoints)
guidance.transport_targets = _wrap("transport", apf.transport_targets)
step = SwarmController.step


def captured_step(self, states, velocities, references, *, active=None):
    s = count["step"]
    count["step"] += 1
    if s >= first and (s - first) % every == 0:
        state = {k: copy.deepcopy(getattr(self, k)) for k in STATE}
        fast = {k: copy.deepcopy(getattr(self._fast, k)) for k in FAST}
        _dump(f"step_{s}.pkl", {"args": (states, velocities, references), "active": active,
                                "state": state, "fast": fast})
    return step(self, states, velocities, references, active=active)


SwarmController.step = captured_step
run_closed_loop(load_scenario("scenario1", robots=20), LoopConfig(max_macro_steps=1))
count.update(apf=0, transport=0, step=0)
res = run_closed_loop(load_scenario("scenario1", robots=n), LoopConfig(max_macro_steps=macro))
print("control steps", res.control_steps, {k: v / (res.control_steps * n) * 1e6
                                           for k, v in res.tally.control_times.items()})

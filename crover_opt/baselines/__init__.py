"""The methods that ``crover run --method`` and the sweeps compare, all in the same loop.

``crover``  C-ROVER (Alg. 3)
``kappa0``  C-ROVER with kappa = 0: non-risk-aware (round) GCs, the ablation of Table IV
``cc-adoc`` chance-constrained ADOC: greedy, chance constraints, occupancy penalty
            (:mod:`crover_opt.baselines.cc_adoc`)
``pc``      predictive control toward assigned target points, circle obstacles, no
            macroscopic layer (:mod:`crover_opt.baselines.pc`)

Formation control and Tube RRT* (the paper's FC and Tube) are not implemented: asking for
them raises ``NotImplementedError``.
"""

from __future__ import annotations

__all__ = ["METHODS", "PLANNED_METHODS", "guidance_for", "run_method"]

METHODS = ("crover", "kappa0", "cc-adoc", "pc")
PLANNED_METHODS = ("fc", "tube")


def guidance_for(method: str, scenario, model, config):
    """The loop's guidance of ``method`` (see the module docstring)."""
    from ..macro.planner import MacroPlanner
    from ..sim.loop import GMMGuidance

    if method == "crover":
        return GMMGuidance(scenario, MacroPlanner(scenario), model, config)
    if method == "kappa0":
        guidance = GMMGuidance(scenario, MacroPlanner(scenario, kappa=0.0), model, config)
        guidance.name = "kappa0"
        return guidance
    if method == "cc-adoc":
        from .cc_adoc import CCADOCPlanner

        guidance = GMMGuidance(scenario, CCADOCPlanner(scenario), model, config)
        guidance.name = "cc-adoc"
        return guidance
    if method == "pc":
        from .pc import TargetPointGuidance

        return TargetPointGuidance(scenario, model)
    if method in PLANNED_METHODS:
        raise NotImplementedError(f"method {method!r} (the paper's {method.upper()}) is not "
                                  "implemented yet")
    raise ValueError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")


def run_method(scenario, method: str = "crover", config=None):
    """One closed-loop run of ``method`` on ``scenario`` (a :class:`RunResult`)."""
    from ..micro.models import model_for_robot
    from ..sim.loop import LoopConfig, run_closed_loop

    config = config or LoopConfig()
    model = model_for_robot(scenario.swarm.robot, dt=scenario.controller.dt)
    return run_closed_loop(scenario, config,
                           guidance=guidance_for(method, scenario, model, config))

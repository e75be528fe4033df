"""A run resolved once, at the edge: :class:`RunSpec` and :func:`execute`.

``crover run``, ``crover sweep`` and ``crover reproduce`` all turn what they were asked into
one frozen :class:`RunSpec` (a scenario and its overrides: method, controller, alpha,
kappa, seed, faults, bounds) and hand it to :func:`execute`, which loads the scenario, runs
the closed loop and writes the run's files (INTERFACE.md section 4).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

__all__ = ["RunSpec", "CONTROLLERS", "FAULT_AXES", "fault_problem", "execute"]

# ``--controller``: the exact nonlinear DMPC (eq. 12, CasADi + Ipopt), the batched
# linearised one, or the scenario's default choice.
CONTROLLERS = ("auto", "exact", "fast")
# The fault settings a run or a sweep axis may set: (name, what it is).
FAULT_AXES = (("position_noise", "standard deviation of the position noise, m"),
              ("stuck_fraction", "fraction of robots that never move"),
              ("solver_failure_rate", "probability per robot-step of a failed subproblem"))


def fault_problem(name: str, value) -> str | None:
    """What is wrong with a fault setting (None if nothing): finite, >= 0, fractions < 1."""
    import math

    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f"must be a number, got {value!r}"
    if not math.isfinite(value):
        return f"must be finite, got {value!r}"
    if value < 0:
        return f"must be >= 0, got {value!r}"
    if name in ("stuck_fraction", "solver_failure_rate") and value >= 1:
        return f"must be in [0, 1), got {value!r}"
    return None


@dataclass(frozen=True)
class RunSpec:
    """One run; ``None`` keeps the scenario file's value.

    scenario : a bundled scenario's name or a path to a ``.toml`` file
    method : ``crover_opt.baselines.METHODS``
    controller : ``CONTROLLERS``
    position_noise, stuck_fraction, solver_failure_rate, fault_seed : injected faults
        (:class:`crover_opt.sim.loop.Faults`); ``position_noise`` is also told to the
        controller
    max_time, max_wall_time, max_macro_steps : bounds of the loop
    picture : draw ``trajectories.png``
    """

    scenario: str
    method: str = "crover"
    robots: int | None = None
    alpha: float | None = None
    kappa: float | None = None
    seed: int | None = None
    controller: str = "auto"
    position_noise: float = 0.0
    stuck_fraction: float = 0.0
    solver_failure_rate: float = 0.0
    fault_seed: int = 12345
    max_time: float | None = None
    max_wall_time: float | None = None
    max_macro_steps: int | None = None
    picture: bool = True

    @property
    def run_id(self) -> str:
        """A folder name that says what differs from the scenario file's defaults."""
        name = Path(self.scenario).stem if self.scenario.endswith(".toml") else self.scenario
        parts = [name, self.method]
        for label, value in (("n", self.robots), ("a", self.alpha), ("k", self.kappa),
                             ("s", self.seed)):
            if value is not None:
                parts.append(f"{label}{value:g}")
        if self.controller != "auto":
            parts.append(self.controller)
        for label, value, default in (("pn", self.position_noise, 0.0),
                                      ("sf", self.stuck_fraction, 0.0),
                                      ("fr", self.solver_failure_rate, 0.0),
                                      ("fs", self.fault_seed, 12345)):
            if value != default:
                parts.append(f"{label}{value:g}")
        return "-".join(parts)

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    def load_scenario(self):
        """The scenario with this spec's overrides (raises ScenarioError on bad input)."""
        from .scenario import load_scenario

        return load_scenario(self.scenario, robots=self.robots, seed=self.seed,
                             alpha=self.alpha, kappa=self.kappa)

    def loop_config(self, scenario, *, progress: bool = False):
        """The closed loop's settings for this spec on ``scenario``."""
        from .sim.loop import Faults, LoopConfig, default_control

        faults = Faults(position_noise=self.position_noise,
                        stuck_fraction=self.stuck_fraction,
                        solver_failure_rate=self.solver_failure_rate, seed=self.fault_seed)
        control = default_control(scenario, faults,
                                  None if self.controller == "auto" else self.controller)
        return LoopConfig(max_macro_steps=self.max_macro_steps, max_time=self.max_time,
                          max_wall_time=self.max_wall_time, control=control, faults=faults,
                          progress=progress)


def execute(spec: RunSpec, out, *, scenario=None, progress: bool = False,
            command: list[str] | None = None):
    """Run ``spec`` and write its files into ``out`` (None: write nothing); returns the
    :class:`RunResult`.

    ``scenario`` (already loaded from ``spec``) saves loading it twice; ``command`` is the
    command line recorded in metrics.json (default: this process's).
    """
    import sys

    from .baselines import run_method
    from .sim.record import write_run

    scenario = scenario or spec.load_scenario()
    # The closed loop records the provenance when it starts; only the command is ours.
    run = run_method(scenario, spec.method, spec.loop_config(scenario, progress=progress))
    run.metrics["command"] = list(command) if command is not None else list(sys.argv)
    if out is not None:
        run.files = write_run(run, out, picture=spec.picture)
    return run

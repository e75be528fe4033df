"""crover_opt: the reference implementation of C-ROVER.

C-ROVER is a closed-loop hierarchical planner for robot swarms: a macroscopic MPC over
Gaussian-mixture weights with CVaR collision-risk constraints (solved by OptiGMM), and a
microscopic distributed MPC per robot.  Equation numbers in docstrings refer to the paper
(``shared/paper/C-ROVER.md``).

The entry points a script or a notebook needs::

    import crover_opt

    scenario = crover_opt.load_scenario("scenario1", robots=50)   # a name, a path or a dict
    result = crover_opt.run(scenario, max_macro_steps=5)          # the closed loop (Alg. 3)
    print(result.metrics["reached_fraction"])
    crover_opt.write_run(result, "runs/s1")                       # INTERFACE.md section 4
    crover_opt.bundled_scenarios()                                # ['agv_lab', 'ddr_lab', ...]

Importing the package is cheap: the rest loads on first use.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping

__version__ = "0.1.0"

# OpenBLAS (numpy's and scipy's) picks its kernels by the host CPU, and a run made with
# other kernels differs: on one host, OPENBLAS_CORETYPE=Prescott (Katmai kernels) changed
# a 50-robot run's D from 176.504 to 175.997 m, while numba's CPU target and numpy's vector
# paths changed nothing (results/NOTES.md, session 28).  The closed loop carries that
# rounding on, so the same run code and seeds gave other paths on another host.  Unless
# the user chose kernels, every process that imports crover_opt before numpy uses
# OpenBLAS's Haswell kernels (AVX2 and FMA, on every x86-64 CPU that has them), the ones
# the reproduction's records of session 28 were made with; child processes (Dask workers)
# inherit the choice.
BLAS_CORETYPE = "Haswell"


def _pin_blas_kernels() -> None:
    import sys

    from .provenance import cpu_description  # (the standard library only: no numpy)

    if "OPENBLAS_CORETYPE" in os.environ or "numpy" in sys.modules:
        return                    # the user's choice, or too late: the BLAS is loaded
    # (no /proc/cpuinfo, not Linux: no features, OpenBLAS left to its own choice)
    if {"avx2", "fma"} <= set(cpu_description()["vector_features"] or ()):
        os.environ["OPENBLAS_CORETYPE"] = BLAS_CORETYPE


_pin_blas_kernels()

__all__ = ["__version__", "load_scenario", "bundled_scenarios", "run", "write_run",
           "Scenario", "RunResult", "RunSpec", "METHODS", "CONTROLLERS"]

if TYPE_CHECKING:  # pragma: no cover
    from .runspec import RunSpec
    from .scenario import Scenario, load_scenario
    from .sim.loop import RunResult

# name -> module, imported on first access (PEP 562)
_LAZY = {
    "Scenario": "scenario",
    "load_scenario": "scenario",
    "bundled_scenarios": "scenario",
    "RunResult": "sim.loop",
    "RunSpec": "runspec",
    "CONTROLLERS": "runspec",
    "METHODS": "baselines",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        from importlib import import_module

        return getattr(import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def run(scenario: Scenario | str | os.PathLike | Mapping[str, Any] | None = None,
        method: str = "crover", *, controller: str = "auto",
        max_macro_steps: int | None = None, max_time: float | None = None,
        max_wall_time: float | None = None, position_noise: float = 0.0,
        stuck_fraction: float = 0.0, solver_failure_rate: float = 0.0,
        fault_seed: int = 12345, progress: bool = False,
        out: str | os.PathLike | None = None) -> RunResult:
    """Plan and simulate ``scenario`` in closed loop, as ``crover run`` does.

    Parameters
    ----------
    scenario : Scenario, str, path, mapping or None
        A loaded :class:`Scenario`, or anything :func:`load_scenario` takes.
    method : str
        ``"crover"`` or a baseline of ``crover_opt.METHODS`` (``kappa0``, ``pc``,
        ``cc-adoc``, ...).
    controller : str
        The DMPC: ``"exact"`` (CasADi + Ipopt), ``"fast"`` (batched QPs) or ``"auto"``.
    max_macro_steps : int, optional
        Stop after this many macro steps (a partial run).
    max_time : float, optional
        Simulated-time bound, seconds (default: the scenario's ``swarm.max_time``).
    max_wall_time : float, optional
        Wall-clock bound, seconds.
    position_noise, stuck_fraction, solver_failure_rate, fault_seed
        Injected faults (metres; fractions in [0, 1); the seed of their draws).
    progress : bool
        A progress bar on stderr.
    out : path, optional
        Also write the run's files there (:func:`write_run`).

    Returns
    -------
    RunResult
        Trajectories (``positions``, ``(T + 1, N, 2)`` metres), ``plans`` (the plan.json
        records) and ``metrics`` (the metrics.json keys); ``files`` when ``out`` is given.

    Raises
    ------
    crover_opt.errors.ScenarioError
        An invalid scenario.
    ValueError
        An unknown method or controller, or a fault setting out of range.
    """
    from .baselines import METHODS
    from .runspec import CONTROLLERS, FAULT_AXES, RunSpec, execute, fault_problem
    from .scenario import Scenario, load_scenario

    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    if controller not in CONTROLLERS:
        raise ValueError(f"controller must be one of {', '.join(CONTROLLERS)}, got "
                         f"{controller!r}")
    faults = {"position_noise": position_noise, "stuck_fraction": stuck_fraction,
              "solver_failure_rate": solver_failure_rate}
    for name, _ in FAULT_AXES:
        problem = fault_problem(name, faults[name])
        if problem:
            raise ValueError(f"{name} {problem}")
    spec = RunSpec(scenario=str(sc.path) if sc.path is not None else sc.name, method=method,
                   controller=controller, max_macro_steps=max_macro_steps, max_time=max_time,
                   max_wall_time=max_wall_time, fault_seed=fault_seed, **faults)
    return execute(spec, None if out is None else Path(out), scenario=sc, progress=progress)


def write_run(result: RunResult, out: str | os.PathLike, *,
              picture: bool = True) -> dict[str, Path]:
    """Write a run's files into ``out`` (created): ``trajectories.npz``, ``plan.json``,
    ``trajectories.png`` and, last, ``metrics.json`` (INTERFACE.md section 4), each
    atomically.

    Parameters
    ----------
    result : RunResult
        What :func:`run` returned.
    out : path
        The folder.
    picture : bool
        Draw ``trajectories.png``.

    Returns
    -------
    dict
        The paths written, by file name.
    """
    from .sim.record import write_run as _write

    return _write(result, out, picture=picture)

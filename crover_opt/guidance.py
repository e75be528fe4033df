"""The guidance protocol: what every planner hands the closed loop (Alg. 3).

The loop of :mod:`crover_opt.sim.loop` is the same for every method; a method is a
*guidance*, an object that

* ``start(positions)`` once, with the measured start positions (Alg. 3, line 2);
* ``step(positions, macro_step) -> GuidedStep`` at the start of every macro step: the
  waypoints the robots track during the step (lines 4-6 for C-ROVER);
* ``observe(positions) -> int`` at the end of every macro step (line 10 for C-ROVER; the
  returned integer is the number of outliers the estimate found, 0 where there is none).

and carries

* ``name``: the method's name (``metrics.json``'s ``method``);
* ``kappa``: the kappa of the risk-aware GCs it plans on, or ``None``;
* ``obstacles``: the convex polygons the robots' controllers avoid (the map's own, or the
  method's approximation of them: PC's circles);
* ``control``: ``None`` or a :class:`crover_opt.micro.controller.ControlConfig` the method
  needs instead of the default one (PC's soft collision penalties without the filter).

C-ROVER's guidance is :class:`crover_opt.macro.guidance.GMMGuidance`; the baselines' are
in :mod:`crover_opt.baselines`.  This module imports nothing of the package but numpy, so
that both sides can depend on it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["Guidance", "GuidedStep", "polyline_points", "gaussian_record", "plan_estimate",
           "complete_plan_record"]


@dataclass
class GuidedStep:
    """What a guidance hands the control loop for one macro step.

    waypoints : (S + 1, N, 2) waypoints at ``s * period``, s = 0..S (the first is where the
        robots are); held at the last one after its time
    steps : controller steps of this macro step
    period : seconds between waypoints
    record : the step's entry of plan.json (or None)
    failures : solver failures of the planning and of the waypoints' split among transport
        pairs (:func:`~crover_opt.micro.apf.quota_assignment`'s fallback), recovered and
        counted in ``solver_failures``
    t_plan, t_waypoints : wall seconds of the planning (t_p) and of the waypoints (t_c)
    """

    waypoints: np.ndarray
    steps: int
    period: float
    record: dict | None
    failures: int
    t_plan: float
    t_waypoints: float


@runtime_checkable
class Guidance(Protocol):
    """The loop's view of a planner (see the module docstring)."""

    name: str
    kappa: float | None
    obstacles: tuple
    control: object | None

    def start(self, positions: np.ndarray) -> None: ...

    def step(self, positions: np.ndarray, macro_step: int) -> GuidedStep: ...

    def observe(self, positions: np.ndarray) -> int: ...


def polyline_points(corners: np.ndarray, length: float, n_steps: int) -> np.ndarray:
    """Points at ``n_steps + 1`` even arc lengths in ``[0, length]`` of a polyline.

    ``corners`` (M, 2); a ``length`` beyond the polyline's holds its last corner.
    """
    corners = np.asarray(corners, dtype=float)
    seg = np.linalg.norm(np.diff(corners, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.linspace(0.0, length, n_steps + 1)
    return np.c_[np.interp(s, cum, corners[:, 0]), np.interp(s, cum, corners[:, 1])]


def gaussian_record(points) -> dict:
    """Points as a one-component mixture in plan.json's format: their mean and covariance
    (plus 1e-6 m^2 on the diagonal, so that one point or a line of them is a mixture)."""
    p = np.asarray(points, dtype=float)
    cov = np.cov(p.T) if len(p) > 1 else np.zeros((2, 2))
    cov = cov + 1e-6 * np.eye(2)
    return {"weights": [1.0], "means": [p.mean(axis=0).tolist()], "covariances": [cov.tolist()]}


def plan_estimate(step: dict) -> dict:
    """A plan.json step's estimated swarm GMM (``estimated``; records made before it had
    that name call it ``state``)."""
    return step["estimated"] if "estimated" in step else step["state"]


def complete_plan_record(step: GuidedStep, macro_step: int, dt: float) -> dict:
    """The step's plan.json entry with every key INTERFACE.md section 4 names, for every
    method: a planner without a swarm GMM of its own (FC, PC, Tube) gets the robots'
    positions at the step's start as its ``estimated`` one-component mixture
    (:func:`gaussian_record`), its waypoints at the step's end (``steps * dt`` seconds in)
    as its ``planned`` one, and 0 ``binding_cvar_rows`` (it has no CVaR rows)."""
    record = {"macro_step": macro_step, **(step.record or {})}
    end = min(len(step.waypoints) - 1, int(round(step.steps * dt / step.period)))
    record.setdefault("estimated", gaussian_record(step.waypoints[0]))
    record.setdefault("planned", gaussian_record(step.waypoints[end]))
    record.setdefault("binding_cvar_rows", 0)
    return record

"""The run metrics of INTERFACE.md section 4, computed from recorded trajectories alone.

Every function takes the positions ``(T + 1, N, 2)`` as written to ``trajectories.npz``, so
anyone can recompute ``metrics.json`` from the file (the tests do, with a brute-force
reference).  The paper's definitions (section VII-A):

* ``D_mean_m``: mean over robots of the path length ``sum_t |x_i(t) - x_i(t - 1)|`` from
  the start until the robot first enters the target area ("from the initial area to the
  target area"; a robot that never arrives counts its whole path);
* ``min_dij_m``: min over time and pairs of ``|x_i - x_j| - 2 r`` (negative: contact);
* ``min_dio_m``: min over time, robots and obstacles of ``sd(x_i, O_l) - r`` (eq. 3);
* ``E_mean``: eq. (30) with eta = 1, ``(1 / 2N) sum_i sum_t (|x_i(t) - x_i(t - 1)| / dt)^2``,
  each robot's sum over the same span as ``D_mean_m``.

``D_whole_run_m`` and ``E_whole_run`` are the same sums over the whole recording (what the
robots do after arriving included), kept for comparison and labelled as such.

The robots move in the workspace ``W`` (section III), so a run also reports
``min_diw_m``, the min over time and robots of the disc's clearance to ``W``'s edges
(negative: the disc is partly or wholly outside ``W``), and ``workspace_exits``, the robots
whose disc ever left ``W``; a run with an exit does not succeed (the paper's Fig. 6 caption
discards the Tube baseline beyond 25 robots because "most robots move outside the
workspace").
"""

from __future__ import annotations

import sys

import numpy as np
from scipy.spatial import cKDTree

from ..geometry import signed_distances
from ..guidance import plan_estimate

__all__ = ["path_lengths", "first_arrival", "min_pair_clearance", "pair_clearance_per_step",
           "obstacle_clearance_per_robot", "workspace_clearance_per_robot", "energy",
           "arrived", "inside_target", "trajectory_metrics", "run_metrics", "peak_memory_mb"]


def path_lengths(positions, until=None) -> np.ndarray:
    """Each robot's path length, ``(N,)`` metres; with ``until`` ``(N,)``, robot i's path
    up to row ``until[i]`` of ``positions`` only."""
    x = np.asarray(positions, dtype=float)
    return (np.linalg.norm(np.diff(x, axis=0), axis=2) * _span(x, until)).sum(axis=0)


def inside_target(positions, target, reach_mahalanobis: float) -> np.ndarray:
    """``(T + 1, N)``: whether robot i is in the target area at row t of ``positions``."""
    x = np.asarray(positions, dtype=float)
    return arrived(x.reshape(-1, 2), target, reach_mahalanobis).reshape(x.shape[:2])


def first_arrival(positions, target, reach_mahalanobis: float, *, inside=None) -> np.ndarray:
    """Row of ``positions`` at which each robot first is in the target area, ``(N,)``;
    robots that never arrive get the last row.  ``inside``: :func:`inside_target` of the
    same positions, if already computed."""
    if inside is None:
        inside = inside_target(positions, target, reach_mahalanobis)
    return np.where(inside.any(axis=0), np.argmax(inside, axis=0), len(inside) - 1)


def _span(x: np.ndarray, until) -> np.ndarray:
    """``(T, N)`` mask of the moves ``t -> t + 1`` with ``t + 1 <= until[i]``."""
    if until is None:
        return np.ones(x.shape[:2], dtype=bool)[1:]
    return np.arange(1, len(x))[:, None] <= np.asarray(until)[None, :]


def pair_clearance_per_step(positions, radius: float) -> np.ndarray:
    """Per controller step, the smallest ``|x_i - x_j| - 2 r`` over pairs, ``(T + 1,)``.

    The nearest neighbour of every robot by a k-d tree: O(N log N) per step.  With one
    robot there is no pair and the clearance is ``+inf``.
    """
    x = np.asarray(positions, dtype=float)
    if x.shape[1] < 2:
        return np.full(len(x), np.inf)
    out = np.empty(len(x))
    for t, frame in enumerate(x):
        dist, _ = cKDTree(frame).query(frame, k=2)
        out[t] = dist[:, 1].min() - 2 * radius
    return out


def min_pair_clearance(positions, radius: float) -> float:
    """``min_dij_m``: min over time and pairs of centre distance minus ``2 r``."""
    return float(pair_clearance_per_step(positions, radius).min())


def obstacle_clearance_per_robot(positions, radius: float, obstacles,
                                 chunk: int = 200_000) -> np.ndarray:
    """Each robot's smallest ``sd(x_i(t), O_l) - r`` over time and obstacles, ``(N,)``.

    ``obstacles`` are the map's polygons (convex or not; the signed distance is exact for
    any simple polygon).  With no obstacles it is ``+inf``.
    """
    x = np.asarray(positions, dtype=float)
    n_t, n = x.shape[:2]
    if not obstacles:
        return np.full(n, np.inf)
    flat = x.reshape(-1, 2)
    best = np.full(len(flat), np.inf)
    for start in range(0, len(flat), chunk):
        sd, _ = signed_distances(flat[start:start + chunk], obstacles)
        best[start:start + chunk] = sd.min(axis=0)
    return best.reshape(n_t, n).min(axis=0) - radius


def energy(positions, dt: float, until=None) -> float:
    """``E_mean``: eq. (30) with eta = 1 on the recorded steps (up to ``until``, as in
    :func:`path_lengths`)."""
    x = np.asarray(positions, dtype=float)
    speed_sq = np.sum(np.diff(x, axis=0) ** 2, axis=2) / dt**2
    return float((speed_sq * _span(x, until)).sum() / (2 * x.shape[1]))


def arrived(points, target, reach_mahalanobis: float) -> np.ndarray:
    """Robots whose Mahalanobis distance to some target component is at most ``reach``."""
    return target.mahalanobis(np.atleast_2d(points)).min(axis=1) <= reach_mahalanobis


def workspace_clearance_per_robot(positions, radius: float, bounds) -> np.ndarray:
    """Each robot's smallest ``sd_W(x_i(t)) - r`` over time, ``(N,)`` metres, where
    ``sd_W`` is the signed distance of the centre to the boundary of the box ``bounds``
    (xmin, xmax, ymin, ymax): the distance to the nearest edge inside, minus the distance
    to the box outside.  Negative: the disc crosses the edge or lies beyond it."""
    x = np.asarray(positions, dtype=float)
    xmin, xmax, ymin, ymax = (float(v) for v in bounds)
    px, py = x[..., 0], x[..., 1]
    inside = np.minimum(np.minimum(px - xmin, xmax - px), np.minimum(py - ymin, ymax - py))
    beyond = np.hypot(np.maximum(np.maximum(xmin - px, px - xmax), 0.0),
                      np.maximum(np.maximum(ymin - py, py - ymax), 0.0))
    sd = np.where(inside >= 0, inside, -beyond)
    return sd.min(axis=0) - radius


def trajectory_metrics(positions, dt: float, radius: float, obstacles, target,
                       reach_mahalanobis: float, workspace=None) -> dict:
    """The trajectory part of ``metrics.json`` (the keys INTERFACE.md section 4 defines,
    and with ``workspace``, the box (xmin, xmax, ymin, ymax), ``min_diw_m`` and
    ``workspace_exits``)."""
    x = np.asarray(positions, dtype=float)
    min_dij = min_pair_clearance(x, radius)
    min_dio = float(obstacle_clearance_per_robot(x, radius, obstacles).min())
    edges = {}
    if workspace is not None:
        diw = workspace_clearance_per_robot(x, radius, workspace)
        edges = {"min_diw_m": float(diw.min()), "workspace_exits": int((diw < 0).sum())}
    inside = inside_target(x, target, reach_mahalanobis)
    first = first_arrival(x, target, reach_mahalanobis, inside=inside)
    ever = inside.any(axis=0)
    return {
        "reached_fraction": float(inside[-1].mean()),
        "D_mean_m": float(path_lengths(x, first).mean()),
        "min_dij_m": _finite_or_none(min_dij),
        "min_dio_m": _finite_or_none(min_dio),
        "E_mean": energy(x, dt, first),
        "D_whole_run_m": float(path_lengths(x).mean()),
        "E_whole_run": energy(x, dt),
        # t_dest (section VIII): "the average time for robots to reach the target area",
        # the mean over robots of the simulated time each first arrives (None unless all do)
        "t_dest_s": float(first.mean() * dt) if ever.all() else None,
        **edges,
    }


def peak_memory_mb() -> float | None:
    """The process's peak resident memory so far (MB; None where the OS does not say).

    Linux reports ``ru_maxrss`` in KiB, macOS in bytes."""
    try:
        import resource
    except ImportError:  # pragma: no cover - Windows
        return None
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return float(peak / 2**20 if sys.platform == "darwin" else peak / 2**10)


def _finite_or_none(value: float):
    """JSON has no infinity: a clearance with nothing to measure against is ``null``."""
    return float(value) if np.isfinite(value) else None


def run_metrics(run, origin: dict | None = None) -> dict:
    """metrics.json of a :class:`~crover_opt.sim.loop.RunResult`: INTERFACE.md section 4
    plus timing shares, fault counts and provenance (``origin``: the provenance taken when
    the run started; default: now)."""
    from ..provenance import provenance

    sc, tally = run.scenario, run.tally
    traj = trajectory_metrics(run.positions, run.dt, run.radius, sc.obstacles,
                              sc.swarm.target, sc.swarm.reach_mahalanobis,
                              workspace=sc.workspace.bounds)
    contact = (traj["min_dij_m"] is not None and traj["min_dij_m"] < 0) or \
        (traj["min_dio_m"] is not None and traj["min_dio_m"] < 0)
    success = run.stopped == "arrived" and not contact and traj["workspace_exits"] == 0
    n_ctl = max(tally.control_steps, 1)
    n_macro = max(tally.macro_steps, 1)
    binding = [p.get("binding_cvar_rows") for p in tally.plans]
    return {
        "scenario": sc.name, "method": run.method, "n_robots": int(sc.n_robots),
        "seed": int(sc.swarm.seed),
        "alpha": float(sc.planner.alpha),
        "kappa": float(run.kappa if run.kappa is not None else sc.planner.kappa),
        "success": bool(success), "stopped": run.stopped, "contact": bool(contact),
        "reached_fraction": traj["reached_fraction"],
        "macro_steps": int(tally.macro_steps),
        "sim_time_s": float(tally.control_steps * run.dt),
        "control_steps": int(tally.control_steps),
        "t_s": float(run.t_s), "t_p_s": float(tally.t_p), "t_c_s": float(tally.t_c),
        "t_p_per_macro_step_s": float(tally.t_p / n_macro),
        "t_p_estimation_s": float(tally.t_est),
        # EstGMM's components (planners without a GMM of their own have none to count)
        "components_per_macro_step": [len(plan_estimate(p)["weights"]) for p in tally.plans
                                      if "optigmm" in p],
        "binding_cvar_rows_per_macro_step": binding if all(b is not None for b in binding)
        else None,
        "stragglers_per_macro_step": [p.get("stragglers") for p in tally.plans],
        "t_c_per_control_step_s": float(tally.t_c / n_ctl),
        "t_c_per_robot_step_us": float(1e6 * tally.t_c / n_ctl / max(sc.n_robots, 1)),
        # Table V's t_cal: the DMPC's solve time per robot and control step
        "dmpc_time_per_robot_ms": float(1e3 * tally.control_times["dmpc"] / n_ctl
                                        / max(sc.n_robots, 1)),
        "t_setup_s": float(run.t_setup_s),
        "peak_memory_mb": peak_memory_mb(),
        "control_time_shares": {k: float(v / max(tally.t_c, 1e-12))
                                for k, v in tally.control_times.items()},
        **traj,
        "solver_failures": int(tally.failures),
        "qp_inaccurate": int(tally.inaccurate),
        "filtered_moves": int(tally.filtered),
        "recoveries": int(tally.recoveries),
        "turns_on_the_spot": int(tally.turns),
        # robot-steps at which the first-move filter changed the speed by more than
        # a_max dt to keep a hard row (safety first): the speed bound's breaks
        "accel_breaks": int(tally.accel_breaks),
        "stuck_robots": int(run.stuck.sum()),
        "estgmm_outliers_max": int(max(tally.outliers, default=0)),
        "estgmm_outliers_last": int(tally.outliers[-1]) if tally.outliers else 0,
        "faults": run.faults.record(int(sc.n_robots)),
        "dt": float(run.dt), "radius_m": float(run.radius),
        "robot_model": sc.swarm.robot.model,
        "controller": run.controller,
        # the exact DMPC's functions compiled to C (micro/codegen.py; the same answers,
        # quicker) or interpreted; null for the fast DMPC
        "dmpc_compiled": run.controller_compiled,
        **(origin if origin is not None else provenance()),
    }

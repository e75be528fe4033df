"""A run's output files (INTERFACE.md section 4), written atomically (:mod:`crover_opt.atomic`)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..atomic import atomic_savez, atomic_write_bytes, atomic_write_json, atomic_write_text

__all__ = ["atomic_write_bytes", "atomic_write_text", "atomic_write_json", "atomic_savez",
           "write_run", "read_trajectories", "plan_steps"]


def write_run(run, out_dir, *, picture: bool = True) -> dict:
    """The output files of INTERFACE.md section 4, each written atomically.

    ``trajectories.npz`` (positions, dt, radius, headings, stuck), ``metrics.json``,
    ``plan.json`` and ``trajectories.png``.  Returns the paths written, by name.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {name: out / name for name in ("trajectories.npz", "metrics.json", "plan.json",
                                           "trajectories.png")}
    atomic_savez(paths["trajectories.npz"], positions=np.asarray(run.positions, np.float64),
                 dt=np.float64(run.dt), radius=np.float64(run.radius),
                 headings=np.asarray(run.headings, np.float64), stuck=run.stuck)
    atomic_write_json(paths["plan.json"], {"scenario": run.scenario.name,
                                           "macro_steps": run.plans})
    if picture:
        from ..viz import plot_run

        plot_run(run.scenario, run.positions, run.plans, paths["trajectories.png"],
                 metrics=run.metrics)
    else:
        del paths["trajectories.png"]
    # metrics.json last: its presence says the rest of the run's files are complete.
    atomic_write_json(paths["metrics.json"], run.metrics)
    return paths


def read_trajectories(path) -> dict:
    """``trajectories.npz`` as a dict of arrays."""
    with np.load(path) as data:
        return {key: data[key] for key in data.files}


def plan_steps(folder: Path, *, missing_ok: bool = False) -> list:
    """The per-macro-step records of a run folder's ``plan.json`` (INTERFACE.md 4), in
    order.  A folder without plan.json (a run stopped before its first macro step), or a
    plan.json without ``macro_steps``, raises (FileNotFoundError, KeyError) unless
    ``missing_ok``, which gives an empty list."""
    path = Path(folder) / "plan.json"
    if missing_ok and not path.is_file():
        return []
    plan = json.loads(path.read_text())
    return plan.get("macro_steps", []) if missing_ok else plan["macro_steps"]

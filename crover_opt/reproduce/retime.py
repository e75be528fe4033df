"""C-ROVER's planning time re-timed alone, on the swarm states its runs recorded.

The reproduction runs two at a time on a 2-core machine, so a macro step's in-run planning
time (``plan.json``'s ``optigmm.time_s``, ``metrics.json``'s ``t_p_s``) carries the other
worker's load: at run code 069b61e the three seeds of scenario2's 1000-robot cell took
0.077, 0.150 and 0.180 s of t_p per macro step, and OptiGMM's time on the states of the
54111d4 runs, solved again alone, varied 1.16x over 25-1000 robots where the runs'
own figures varied 1.44x (``results/tp_retimed/``).  The claim "t_p is flat in N_r"
is about the planner, not the neighbour, so it is also checked on times taken alone: after
the sweep (nothing else running), each C-ROVER run of Tables II and III has the states its
macro steps started from (``plan.json``'s ``state``) planned again, in order, by a fresh
:class:`~crover_opt.macro.planner.MacroPlanner` (each plan warm-started from the last, as
in the run), in rounds over all the runs so that a slow spell of the machine falls on every
size alike, and the median over the rounds kept per step.  What is timed is what the run
timed as OptiGMM's share of t_p (``GMMGuidance.step``): the plan, its first transport,
the arrival test and, at the last approach, the coupling to the target.  EstGMM's share is
not re-timed (the robots' positions are not in the compact record): the re-timed t_p per
macro step adds the run's own ``t_p_estimation_s``.

The records live in ``OUT/tp_retimed.json``, one per run, with the identity of the run it
re-timed (its ``git_commit`` and ``t_s``) and the commit that re-timed it; a run that has
not changed is not re-timed again.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

__all__ = ["RETIMED_FILE", "ROUNDS", "load_or_retime", "retime_records", "retimed_tp",
           "planning_time"]

RETIMED_FILE = "tp_retimed.json"
ROUNDS = 3


def planning_time(planner, state) -> tuple[float, int]:
    """Wall seconds of the planning that ``GMMGuidance.step`` times as t_p from ``state``
    (OptiGMM, the first transport, the arrival test, the final coupling), and OptiGMM's
    SCP iterations."""
    from ..gmm import w2_mixture
    from ..macro.guidance import first_transport

    t0 = time.perf_counter()
    problem, result = planner.plan(state)
    _, planned = first_transport(problem, result)
    if planner.at_target(planned):
        w2_mixture(state, planner.swarm.target)
    return time.perf_counter() - t0, int(result.iterations)


def _identity(record) -> list:
    return [record.metrics.get("git_commit"), record.metrics.get("t_s")]


def retime_records(records: list, rounds: int = ROUNDS, *, progress: bool = False) -> dict:
    """run id -> re-timed record of each of ``records`` (:class:`~.records.RunRecord` with
    a folder holding plan.json), ``rounds`` rounds over all of them."""
    from tqdm import tqdm

    from ..gmm import GaussianMixture
    from ..macro.planner import MacroPlanner
    from ..provenance import source_commit, source_dirty

    if rounds < 1:
        raise ValueError(f"rounds must be >= 1, got {rounds}")
    replays, in_run = [], {}
    for record in records:
        steps = record.plans()
        if steps:
            replays.append((record, record.spec.load_scenario(),
                            [GaussianMixture.from_dict(step["state"]) for step in steps]))
            in_run[record.run_id] = [step["optigmm"]["time_s"] for step in steps]
    times = {r.run_id: [] for r, _, _ in replays}
    iterations: dict[str, list[int]] = {}
    total = rounds * sum(len(states) for _, _, states in replays)
    with tqdm(total=total, desc="re-timing t_p", unit="plan", disable=not progress) as bar:
        for _ in range(rounds):
            for record, scenario, states in replays:
                planner = MacroPlanner(scenario)
                answer = [planning_time(planner, state) for state in states]
                times[record.run_id].append([t for t, _ in answer])
                iterations.setdefault(record.run_id, [k for _, k in answer])
                bar.update(len(states))
    commit, dirty = source_commit(), source_dirty()
    return {
        record.run_id: {
            "run": _identity(record),
            "code_commit": commit, "code_dirty": dirty, "rounds": rounds,
            "planning_s": np.median(times[record.run_id], axis=0).tolist(),
            "iterations": iterations[record.run_id],
            "in_run_optigmm_s": in_run[record.run_id],
        }
        for record, _, _ in replays}


def load_or_retime(out: Path, records: list, rounds: int = ROUNDS, *,
                   progress: bool = False, compute: bool = True) -> dict:
    """run id -> re-timed record for ``records``, from ``OUT/tp_retimed.json`` where it
    re-timed the same run (its git_commit and t_s), else re-timed now (with ``compute``)
    and written back.  Records of runs no longer among ``records`` are dropped."""
    from ..sim.record import atomic_write_json

    path = Path(out) / RETIMED_FILE
    cached = json.loads(path.read_text()) if path.is_file() else {}
    todo = [r for r in records if r.folder is not None and (
        r.run_id not in cached or cached[r.run_id].get("run") != _identity(r))]
    kept = {r.run_id: cached[r.run_id] for r in records
            if r.run_id in cached and cached[r.run_id].get("run") == _identity(r)}
    if todo and compute:
        kept.update(retime_records(todo, rounds, progress=progress))
    if compute and kept != cached:
        atomic_write_json(path, dict(sorted(kept.items())))
    return kept


def retimed_tp(record, retimed: dict) -> float:
    """t_p per macro step with OptiGMM's share re-timed alone: (the re-timed planning of
    every macro step + the run's EstGMM time) / macro steps; NaN without a record."""
    entry = retimed.get(record.run_id)
    steps = record.metrics.get("macro_steps")
    if entry is None or not steps:
        return float("nan")
    return (float(np.sum(entry["planning_s"]))
            + float(record.metrics.get("t_p_estimation_s") or 0.0)) / steps

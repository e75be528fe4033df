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
size alike, and the fastest of the rounds kept per step (:data:`STATISTIC`).  What is
timed is what the run timed as OptiGMM's share of t_p (``GMMGuidance.step``): the plan,
its first transport, the arrival test and, at the last approach, the coupling to the
target.  EstGMM's share is not re-timed (the robots' positions are not in the compact
record): the re-timed t_p per macro step adds the run's own ``t_p_estimation_s``.

The records live in ``OUT/tp_retimed.json`` (not the older study in ``results/tp_retimed/``),
one per run, keyed by the run it re-timed (its ``git_commit`` and ``t_s``) and the last
commit that changed the run code at re-timing (:func:`~.provenance.last_code_commit`), so
that every record of a claim re-plans with the same planner.  When no run's key has
changed nothing is re-timed; when one has (a run made again, a new run, the run code
changed), every run is re-timed again, in the same rounds: the claim compares sizes, and
the machine's speed differs from one session to the next by more than the 1.3x the claim
allows (session 27: the 1000-robot runs re-timed alone, the others kept from session 26,
gave 0.052 s per macro step at N=1000 against 0.089 s a week earlier for the same run
code).  ``crover reproduce`` re-times after its sweep, also with ``--tables-only``
(about 2 minutes for the full profile's 30 C-ROVER runs).  A run that cannot be
re-planned is left out (its claim row counts it) and tried again next time; an unreadable
``tp_retimed.json`` is re-made.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from ..guidance import plan_estimate

__all__ = ["RETIMED_FILE", "ROUNDS", "STATISTIC", "load_or_retime", "retime_records",
           "retimed_tp", "planning_time", "optigmm_time"]

RETIMED_FILE = "tp_retimed.json"
ROUNDS = 3
# What is kept of a state's ROUNDS times: the fastest.  A shared machine only ever adds
# time to a solve, so the minimum is the least disturbed estimate of the planner's own
# cost (timeit's advice).  Measured (scripts/retime_stability.py, 9 rounds alone on the
# machine, session 28, results/NOTES.md): the claim's max / min over sizes from three
# consecutive groups of 3 rounds spread 1.24-1.35 (scenario1) and 1.22-1.36 (scenario2)
# with the per-step median, 1.22-1.28 and 1.24-1.29 with the minimum; over all 9 rounds
# 1.24 / 1.25 (median) and 1.27 / 1.27 (minimum).  Two re-timings by the median ten
# minutes apart had given 1.21 / 1.31 and 1.47 / 1.26.
STATISTIC = "minimum"


def planning_time(planner, state) -> tuple[float, int]:
    """Wall seconds of the planning that ``GMMGuidance.step`` times as t_p from ``state``
    (OptiGMM, the first transport, the arrival test, the final coupling), and OptiGMM's
    SCP iterations."""
    from ..macro.guidance import plan_transport

    t0 = time.perf_counter()
    result = plan_transport(planner, state)[1]
    return time.perf_counter() - t0, int(result.iterations)


def optigmm_time(planner, state) -> tuple[float, int]:
    """Wall seconds of OptiGMM's solve alone (``MacroPlanner.plan``: what plan.json records
    as ``optigmm.time_s``) from ``state``, and its SCP iterations."""
    t0 = time.perf_counter()
    result = planner.plan(state)[1]
    return time.perf_counter() - t0, int(result.iterations)


def _identity(record, code_commit: str | None) -> list:
    """What a re-timed record is of: the run, the run code it re-plans with, and how its
    rounds are reduced (a record of another statistic is re-timed)."""
    return [record.metrics.get("git_commit"), record.metrics.get("t_s"), code_commit,
            STATISTIC]


def retime_records(records: list, rounds: int = ROUNDS, *, progress: bool = False,
                   timed=planning_time) -> dict:
    """run id -> re-timed record of each of ``records`` (:class:`~.records.RunRecord` with
    a folder holding plan.json), ``rounds`` rounds over all of them.  A run whose states
    do not load or plan is left out, with a warning.

    Each round replays every run's recorded states in order with a fresh planner (warm
    starts as in the run), so that a slow spell of a shared machine falls on every run
    alike and the per-state minimum over the rounds (:data:`STATISTIC`) discards it.
    ``timed(planner, state)`` returns ``(seconds, SCP iterations)`` of what is timed:
    :func:`planning_time` (what the run counts in t_p) or :func:`optigmm_time` (the solve
    alone)."""
    import warnings

    from tqdm import tqdm

    from ..gmm import GaussianMixture
    from ..macro.planner import MacroPlanner
    from ..provenance import source_commit, source_dirty
    from .provenance import last_code_commit

    if rounds < 1:
        raise ValueError(f"rounds must be >= 1, got {rounds}")
    replays, in_run = [], {}
    for record in records:
        try:
            steps = record.plans()
            states = [GaussianMixture.from_dict(plan_estimate(step)) for step in steps]
            if not states:
                warnings.warn(f"{record.run_id}: not re-timed (plan.json holds no macro "
                              "step)", stacklevel=2)
                continue
            replays.append((record, record.spec.load_scenario(), states))
            in_run[record.run_id] = [step["optigmm"]["time_s"] for step in steps]
        except Exception as exc:   # noqa: BLE001  (one bad record must not stop the tables)
            warnings.warn(f"{record.run_id}: not re-timed ({type(exc).__name__}: {exc})",
                          stacklevel=2)
    times = {r.run_id: [] for r, _, _ in replays}
    iterations: dict[str, list[int]] = {}
    failed: set[str] = set()
    total = rounds * sum(len(states) for _, _, states in replays)
    with tqdm(total=total, desc="re-timing t_p", unit="plan", disable=not progress) as bar:
        for _ in range(rounds):
            for record, scenario, states in replays:
                if record.run_id not in failed:
                    try:
                        planner = MacroPlanner(scenario)
                        answer = [timed(planner, state) for state in states]
                    except Exception as exc:   # noqa: BLE001
                        warnings.warn(f"{record.run_id}: not re-timed ({type(exc).__name__}:"
                                      f" {exc})", stacklevel=2)
                        failed.add(record.run_id)
                    else:
                        times[record.run_id].append([t for t, _ in answer])
                        iterations.setdefault(record.run_id, [k for _, k in answer])
                bar.update(len(states))
    commit, dirty, code = source_commit(), source_dirty(), last_code_commit()
    return {
        record.run_id: {
            "run": _identity(record, code),
            "code_commit": commit, "code_dirty": dirty, "rounds": rounds,
            "statistic": STATISTIC,
            "planning_s": np.min(times[record.run_id], axis=0).tolist(),
            "iterations": iterations[record.run_id],
            # the SCP solve alone, as plan.json records it (the re-timed planning_s also
            # holds building the problem, the first transport and the arrival test)
            "in_run_optigmm_s": in_run[record.run_id],
        }
        for record, _, _ in replays if record.run_id not in failed}


def load_or_retime(out: Path, records: list, rounds: int = ROUNDS, *,
                   progress: bool = False, compute: bool = True) -> dict:
    """run id -> re-timed record for ``records``, from ``OUT/tp_retimed.json`` when every
    record's key (the run's git_commit and t_s, the run code's last commit) is the same;
    else (with ``compute``) all of them re-timed now, together, and written back, so that
    the sizes a claim compares are timed in one sitting of the machine.  Records of runs
    no longer among ``records`` are dropped; the file is rewritten only when it changes.
    Without ``compute`` the current records are returned and nothing is timed.  A run that
    cannot be re-planned (left out by :func:`retime_records`) has the next call re-time
    them all again."""
    from ..sim.record import atomic_write_json
    from .provenance import last_code_commit

    path = Path(out) / RETIMED_FILE
    try:
        cached = json.loads(path.read_text()) if path.is_file() else {}
    except (OSError, ValueError):
        cached = None                    # unreadable: re-made
    readable = isinstance(cached, dict)
    cached = cached if readable else {}
    code = last_code_commit()

    def current(record) -> bool:
        entry = cached.get(record.run_id)
        return isinstance(entry, dict) and entry.get("run") == _identity(record, code)

    kept = {r.run_id: cached[r.run_id] for r in records if current(r)}
    timeable = [r for r in records if r.folder is not None]
    if compute and any(not current(r) for r in timeable):
        kept = retime_records(timeable, rounds, progress=progress)
    if compute and (kept != cached or not readable):
        atomic_write_json(path, dict(sorted(kept.items())))
    return kept


def retimed_tp(record, retimed: dict) -> float:
    """t_p per macro step with OptiGMM's share re-timed alone: (the re-timed planning of
    every macro step + the run's EstGMM time) / macro steps; NaN without a record."""
    entry = retimed.get(record.run_id)
    if entry is None:
        return float("nan")
    steps = max(int(record.metrics.get("macro_steps") or 0), 1)   # as metrics.json's
    return (float(np.sum(entry["planning_s"]))
            + float(record.metrics.get("t_p_estimation_s") or 0.0)) / steps

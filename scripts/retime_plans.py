"""Re-time OptiGMM on the swarm states a finished run recorded, alone on the machine.

A run's ``plan.json`` keeps, per macro step, the mixture OptiGMM started from and the time
the solve took inside the run (``optigmm.time_s``).  In a reproduction two runs share the
two cores, so one macro step's time carries the other worker's load.  This script solves
the same states again, in the same order (each solve warm-started from the previous one, as
in the run), ``--repeats`` times with a fresh planner each time, in rounds over all the
runs given, and prints per step the in-run time beside the median re-timed one.  It
answers whether a slow macro step is the problem's own cost (more components, more SCP
iterations) or the machine's.

    .venv/bin/python scripts/retime_plans.py results/sweep/runs/scenario1-crover-n1000 \
        --repeats 5 [--json OUT] [--summary OUT.md]
    .venv/bin/python scripts/retime_plans.py --load OUT --summary OUT.md   # no re-timing

With ``--summary`` it writes, per scenario and swarm size, the mean over runs of OptiGMM's
time per macro step in the run and re-timed, their max / min over sizes, the mean
component count, and the re-timed time per SCP iteration against the component count K.
Run it alone on the machine: its times are the point.
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

import numpy as np

from crover_opt.guidance import plan_estimate
from crover_opt.reproduce.records import RunRecord
from crover_opt.reproduce.retime import optigmm_time, retime_records
from crover_opt.runspec import RunSpec


class _FolderRecord(RunRecord):
    """A run folder's record, told apart from others by its folder (two folders may hold
    the same spec: two sweeps, or runs that differ only in injected faults)."""

    @property
    def run_id(self) -> str:
        return str(self.folder)


def _run_record(run: Path) -> _FolderRecord:
    """The record of a finished run folder, the scenario read from its metrics.json."""
    metrics = json.loads((run / "metrics.json").read_text())
    spec = RunSpec(metrics["scenario"], method=metrics.get("method", "crover"),
                   robots=metrics["n_robots"], alpha=metrics["alpha"],
                   kappa=metrics["kappa"], seed=metrics["seed"])
    return _FolderRecord(spec, metrics, folder=run.resolve())


def retime_runs(runs: list[Path], repeats: int) -> list[dict]:
    """Every run's OptiGMM solves re-timed alone, ``repeats`` rounds over all runs
    (``crover_opt.reproduce.retime.retime_records`` timing the solve alone), with the
    in-run record beside them.  Raises ValueError naming the runs that could not be
    re-timed (no plan.json, no macro step, a state that does not plan)."""
    records = list({r.run_id: r for r in map(_run_record, runs)}.values())   # each once
    retimed = retime_records(records, repeats, timed=optigmm_time)
    missing = [r.folder.name for r in records if r.run_id not in retimed]
    if missing:
        raise ValueError(f"not re-timed: {', '.join(missing)} (see the warnings above)")
    out = []
    for record in records:
        entry = retimed[record.run_id]
        steps = record.plans()
        out.append({
            "run": record.folder.name,
            "commit": (entry["code_commit"] or "unknown")[:7],
            "n_robots": record.metrics["n_robots"],
            "in_run_s": entry["in_run_optigmm_s"],
            "in_run_iterations": [s["optigmm"]["iterations"] for s in steps],
            "components": [len(plan_estimate(s)["weights"]) for s in steps],
            "retimed_median_s": entry["planning_s"],
            "retimed_iterations": entry["iterations"],
            "rounds": entry["rounds"],
        })
    return out


def retime(run: Path, repeats: int) -> dict:
    """One run re-timed ``repeats`` times (:func:`retime_runs` of one run)."""
    return retime_runs([run], repeats)[0]


def _cells(records: list[dict]) -> dict:
    """scenario -> swarm size -> the records of that cell, sizes in increasing order."""
    cells: dict = {}
    for rec in sorted(records, key=lambda r: r["n_robots"]):
        cells.setdefault(rec["run"].split("-")[0], {}).setdefault(rec["n_robots"], []).append(rec)
    return dict(sorted(cells.items()))


def _size_means(sizes: dict, key: str) -> dict:
    """Per size, the mean over the cell's records of each record's mean of ``key``."""
    return {n: np.mean([np.mean(r[key]) for r in recs]) for n, recs in sizes.items()}


def _ratios(records: list[dict]) -> str:
    """Re-timed max / min over sizes per scenario, of one pass."""
    means = {sc: _size_means(sizes, "retimed_median_s") for sc, sizes in _cells(records).items()}
    return ", ".join(f"{sc} {max(m.values()) / min(m.values()):.2f}" for sc, m in means.items())


def summary(records: list[dict], *, repeats: int | None, command: str) -> str:
    """Markdown: per scenario and size, in-run against re-timed OptiGMM time per step."""
    commits = sorted({r.get("commit", "not recorded") for r in records})
    rounds = sorted({r["rounds"] for r in records if "rounds" in r}) or (
        [repeats] if repeats else [])
    lines = [f"### OptiGMM per macro step, in the run and re-timed alone "
             f"(`scripts/retime_plans.py`, re-timed at commit {', '.join(commits)})", "",
             f"Made by `{command}`"
             + (f" ({', '.join(map(str, rounds))} rounds over all runs, median per state)"
                if rounds else "") + ". "
             "In-run: `plan.json`'s `optigmm.time_s`, two runs sharing the two cores; "
             "re-timed: the same states solved again in order, alone. Mean over the cell's "
             "runs of each run's mean over its macro steps. t_p in `metrics.json` adds "
             "EstGMM's time to the in-run figure. Several passes: pooled (every run's record of "
             "every pass weighs the same).", "",
             "| scenario | N_r | records (runs x passes) | components K (mean) "
             "| SCP iterations (mean) | in-run (ms) | re-timed (ms) |",
             "|---|---|---|---|---|---|---|"]
    ratios = []
    for scenario, sizes in _cells(records).items():
        in_run = _size_means(sizes, "in_run_s")
        again = _size_means(sizes, "retimed_median_s")
        k = _size_means(sizes, "components")
        its = _size_means(sizes, "retimed_iterations")
        for n, recs in sizes.items():
            lines.append(f"| {scenario} | {n} | {len(recs)} | {k[n]:.1f} | {its[n]:.1f} | "
                         f"{1e3 * in_run[n]:.1f} | {1e3 * again[n]:.1f} |")
        if len(sizes) > 1:
            ratios.append(f"{scenario}: in-run {max(in_run.values()) / min(in_run.values()):.2f}"
                          f", re-timed {max(again.values()) / min(again.values()):.2f}")
    lines += ["", "max / min over sizes: " + "; ".join(ratios) + ".", "",
              "| K | macro steps | re-timed ms per SCP iteration (mean) |", "|---|---|---|"]
    k_all = np.concatenate([r["components"] for r in records])
    per_iter = np.concatenate([np.asarray(r["retimed_median_s"])
                               / np.maximum(r["retimed_iterations"], 1) for r in records])
    for k in np.unique(k_all):
        sel = k_all == k
        lines.append(f"| {k} | {sel.sum()} | {1e3 * per_iter[sel].mean():.1f} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    import sys
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="*", type=Path)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", type=Path, help="write the per-step records here")
    ap.add_argument("--load", type=Path, nargs="+",
                    help="read the records of one or more passes from here; no re-timing")
    ap.add_argument("--summary", type=Path, help="write the markdown summary here")
    args = ap.parse_args(argv)
    if bool(args.load) == bool(args.runs):
        ap.error("give run folders or --load, not both")
    if args.load:
        passes = [json.loads(path.read_text()) for path in args.load]
        if args.summary:
            command = " ".join(["scripts/retime_plans.py"] + sys.argv[1:])
            text = summary([r for p in passes for r in p], repeats=None, command=command)
            if len(passes) > 1:
                text += "\nEach pass alone: " + "; ".join(
                    f"{path.name}: {_ratios(p)}" for path, p in zip(args.load, passes,
                                                                     strict=True)) + ".\n"
            args.summary.write_text(text)
        return
    try:
        out = retime_runs(args.runs, args.repeats)
    except ValueError as exc:
        raise SystemExit(f"retime_plans.py: {exc}") from None
    for rec in out:
        print(f"{rec['run']}: step  K  iters(run/again)  in-run ms  re-timed ms")
        for k, (a, b, c, d, e) in enumerate(zip(rec["components"], rec["in_run_iterations"],
                                                rec["retimed_iterations"], rec["in_run_s"],
                                                rec["retimed_median_s"], strict=True)):
            print(f"  {k:3d} {a:3d}  {b:2d}/{c:2d}  {1e3 * d:8.1f}  {1e3 * e:8.1f}")
        print(f"  mean in-run {1e3 * statistics.mean(rec['in_run_s']):.1f} ms, re-timed "
              f"{1e3 * statistics.mean(rec['retimed_median_s']):.1f} ms per macro step")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
    if args.summary:
        args.summary.write_text(summary(out, repeats=args.repeats, command=" ".join(
            ["scripts/retime_plans.py", "RUNS..."] + sys.argv[1 + len(args.runs):])))


if __name__ == "__main__":
    main()

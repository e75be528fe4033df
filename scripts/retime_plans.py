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
import time
from pathlib import Path

import numpy as np

from crover_opt.gmm import GaussianMixture
from crover_opt.macro.planner import MacroPlanner
from crover_opt.reproduce.records import plan_steps
from crover_opt.scenario import load_scenario


def recorded_states(steps: list) -> list[GaussianMixture]:
    """The mixture each macro step of ``plan.json`` started from."""
    return [GaussianMixture.from_dict(step["state"]) for step in steps]


class _Replay:
    """One recorded run: its scenario, states and the in-run record."""

    def __init__(self, run: Path):
        self.run = run
        self.metrics = json.loads((run / "metrics.json").read_text())
        self.steps = plan_steps(run)
        m = self.metrics
        self.scenario = load_scenario(m["scenario"], robots=m["n_robots"], seed=m["seed"],
                                      alpha=m["alpha"], kappa=m["kappa"])
        self.states = recorded_states(self.steps)
        self.times: list[np.ndarray] = []
        self.iterations: list[list[int]] = []

    def solve_all(self) -> None:
        """Every state once, in order, with a fresh planner (warm starts as in the run)."""
        planner = MacroPlanner(self.scenario)
        times, iterations = np.zeros(len(self.states)), []
        for k, state in enumerate(self.states):
            start = time.perf_counter()
            _, result = planner.plan(state)
            times[k] = time.perf_counter() - start
            iterations.append(int(result.iterations))
        self.times.append(times)
        self.iterations.append(iterations)

    def record(self) -> dict:
        steps = self.steps
        return {
            "run": self.run.name,
            "commit": _commit(),
            "n_robots": self.metrics["n_robots"],
            "in_run_s": [s["optigmm"]["time_s"] for s in steps],
            "in_run_iterations": [s["optigmm"]["iterations"] for s in steps],
            "components": [len(s["weights"]) for s in (st["state"] for st in steps)],
            "retimed_median_s": np.median(self.times, axis=0).tolist(),
            "retimed_iterations": self.iterations[0],
            "rounds": len(self.times),
        }


def retime_runs(runs: list[Path], repeats: int) -> list[dict]:
    """Re-time every run ``repeats`` times, in rounds over all runs (round r solves every
    run once before round r + 1 starts), so that a slow spell of a shared machine falls on
    every size alike and the per-state median over the rounds discards it."""
    replays = [_Replay(run) for run in runs]
    for _ in range(repeats):
        for replay in replays:
            replay.solve_all()
    return [replay.record() for replay in replays]


def retime(run: Path, repeats: int) -> dict:
    """One run re-timed ``repeats`` times (:func:`retime_runs` of one run)."""
    return retime_runs([run], repeats)[0]


def _commit() -> str:
    import subprocess
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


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
    out = retime_runs(args.runs, args.repeats)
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

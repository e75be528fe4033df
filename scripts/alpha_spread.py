"""Why the closest approaches move inward at the smaller alpha: the plan's spread and the crowd.

Fig. 7's seed study (``results/alpha_seeds``) finds at 250 robots that alpha 0.05 lowers the
lower quartile of each robot's minimum obstacle clearance against alpha 0.3, where the
paper expects it to rise.  This compares, seed by seed (one set of start positions run at
both alphas), what the two plans and the two crowds do:

* **planned components**: the planned mixture's component count (weight above
  ``--min-weight``), averaged over the macro steps where a CVaR row (9i) binds in the
  alpha-0.05 run, against the same macro steps of the alpha-0.3 run; and over the macro
  steps before the first binding one (where the two plans should agree);
* **neighbours at the closest approach**: for each robot, the number of robots within
  ``--reach`` metres at the control step of its minimum obstacle clearance, averaged over
  the robots (and over the lower quartile's robots only);
* **the lower quartile** of the per-robot minimum clearance.

Each row is paired by seed; the summary gives the mean over seeds at each alpha, the mean
difference (0.05 minus 0.3) and the seeds where it is positive.  Needs the runs'
``trajectories.npz`` (kept by ``crover sweep`` on disk, not committed).

    .venv/bin/python scripts/alpha_spread.py results/alpha_seeds/sweep/runs \\
        [--robots 250] [--reach 1.0] [--min-weight 1e-3] [--markdown OUT.md]
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import numpy as np

from crover_opt.provenance import source_commit
from crover_opt.scenario import load_scenario

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))   # scripts/ as a package
from scripts.where_clearance_is_lost import clearance_moments, crowding  # noqa: E402

SMALL_ALPHA, LARGE_ALPHA = "0.05", "0.3"


def planned_components(steps: list[dict], which: set[int], min_weight: float) -> float:
    """Mean planned component count (weights above ``min_weight``) over the macro steps
    numbered in ``which``; NaN if none of them is in ``steps``."""
    counts = [int(np.sum(np.asarray(s["planned"]["weights"]) > min_weight))
              for s in steps if s["macro_step"] in which and "planned" in s]
    return float(np.mean(counts)) if counts else float("nan")


def binding_steps(steps: list[dict]) -> set[int]:
    """The macro steps at which a CVaR row (9i) binds (plan.json's ``binding_cvar_rows``)."""
    return {s["macro_step"] for s in steps if s.get("binding_cvar_rows")}


def analyse_run(folder: Path, obstacles, reach: float) -> dict:
    """Closest-approach statistics of one run folder."""
    with np.load(folder / "trajectories.npz") as data:
        positions = np.asarray(data["positions"], dtype=float)
        radius = float(data["radius"])
    rows, clearance, _ = clearance_moments(positions, radius, obstacles, gap=0.0)
    crowd = crowding(positions, rows, reach)
    q25 = float(np.quantile(clearance, 0.25))
    low = clearance <= q25
    return {"q25": q25, "neighbours": float(crowd.mean()),
            "neighbours_low": float(crowd[low].mean())}


def seed_pairs(runs: Path, robots: int, need: str = "trajectories.npz"
               ) -> dict[str, dict[str, Path]]:
    """scenario2's C-ROVER run folders under ``runs`` by seed and alpha (``{seed: {alpha:
    folder}}``), for the seeds run at both alphas whose folders hold the file ``need``."""
    pattern = re.compile(rf"scenario2-crover-n{robots}-a(?P<alpha>[0-9.]+)(?:-s(?P<seed>\d+))?$")
    pairs: dict[str, dict[str, Path]] = {}
    for folder in sorted(runs.iterdir()):
        m = pattern.match(folder.name)
        if m and (folder / need).is_file():
            pairs.setdefault(m["seed"] or "file", {})[m["alpha"]] = folder
    return {seed: p for seed, p in pairs.items() if {SMALL_ALPHA, LARGE_ALPHA} <= set(p)}


def compare(runs: Path, robots: int, reach: float, min_weight: float) -> list[dict]:
    """One row per seed with both alphas' runs on disk."""
    obstacles = load_scenario("scenario2").obstacles
    rows = []
    for seed, pair in seed_pairs(runs, robots).items():
        plans = {a: json.loads((pair[a] / "plan.json").read_text())["macro_steps"]
                 for a in (SMALL_ALPHA, LARGE_ALPHA)}
        bound = binding_steps(plans[SMALL_ALPHA])
        before = set(range(min(bound))) if bound else set()
        row = {"seed": seed, "binding_steps": len(bound)}
        for a in (SMALL_ALPHA, LARGE_ALPHA):
            row[f"components_binding_{a}"] = planned_components(plans[a], bound, min_weight)
            row[f"components_before_{a}"] = planned_components(plans[a], before, min_weight)
            for key, value in analyse_run(pair[a], obstacles, reach).items():
                row[f"{key}_{a}"] = value
        rows.append(row)
        print(f"seed {seed}: " + ", ".join(f"{k} {v:.3f}" for k, v in row.items()
                                           if isinstance(v, float)), flush=True)
    return rows


QUANTITIES = [("components_before", "planned components before (9i) first binds"),
              ("components_binding", "planned components where (9i) binds at 0.05"),
              ("neighbours", "neighbours within reach at each robot's closest approach"),
              ("neighbours_low", "the same, robots of the lower quartile"),
              ("q25", "lower quartile of per-robot min d_io (m)")]


def markdown(rows: list[dict], command: str, reach: float) -> str:
    commit = (source_commit() or "unknown")[:8]
    lines = [f"Made by `{command}` at commit {commit}: {len(rows)} seeds, paired; "
             f"difference = alpha {SMALL_ALPHA} minus {LARGE_ALPHA}; reach {reach:g} m.", "",
             f"| quantity | alpha {SMALL_ALPHA} (mean) | alpha {LARGE_ALPHA} | mean difference "
             "| seeds larger at 0.05 |", "|---|---|---|---|---|"]
    for key, label in QUANTITIES:
        a = np.array([r[f"{key}_{SMALL_ALPHA}"] for r in rows], dtype=float)
        b = np.array([r[f"{key}_{LARGE_ALPHA}"] for r in rows], dtype=float)
        ok = np.isfinite(a) & np.isfinite(b)
        d = a[ok] - b[ok]
        lines.append(f"| {label} | {a[ok].mean():.3f} | {b[ok].mean():.3f} | {d.mean():+.3f} "
                     f"| {int(np.sum(d > 0))} of {int(ok.sum())} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, help="a sweep's runs/ folder")
    ap.add_argument("--robots", type=int, default=250)
    ap.add_argument("--reach", type=float, default=1.0, help="neighbour radius (m)")
    ap.add_argument("--min-weight", type=float, default=1e-3,
                    help="a planned component counts above this weight")
    ap.add_argument("--markdown", type=Path, help="write the summary table here")
    args = ap.parse_args(argv)
    rows = compare(args.runs, args.robots, args.reach, args.min_weight)
    if not rows:
        raise SystemExit(f"{args.runs}: no seed with both alphas' runs and trajectories")
    text = markdown(rows, " ".join(["scripts/alpha_spread.py", *sys.argv[1:]]), args.reach)
    print(text)
    if args.markdown:
        args.markdown.write_text(text)


if __name__ == "__main__":
    main()

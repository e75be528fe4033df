"""Why FC and Tube runs fail: diagnostics of the committed reproduction runs.

For every FC or Tube run in ``results/sweep/runs`` (or the folder given) this prints one
row from its ``metrics.json`` and ``plan.json`` (one record per macro step):

* ``reached``: the share of robots that entered the target area, and ``ok``;
* ``held``: the share of macro steps in the run's second half at which the lead (Tube) or
  the formation (FC) waited for robots lagging more than one DMPC horizon;
* ``lag``: the median ``lag_m`` over those steps (how far the worst robot trails);
* ``chasing``: (Tube) the median count of robots chasing the tube in the second half;
* ``progress``: how far along its reference the lead / formation got (m of the tube's or
  path's length);
* ``released``: (FC) the simulated second at which the formation reached the path's end
  and handed its robots to their targets (empty: never).

    .venv/bin/python scripts/baseline_failures.py [results/sweep/runs] [--all]

``--all`` prints the successful runs too.  Nothing is run; only the records are read.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from crover_opt.reproduce.records import plan_steps


def _row(folder: Path) -> dict | None:
    metrics = json.loads((folder / "metrics.json").read_text())
    method = metrics.get("method")
    if method not in ("fc", "tube"):
        return None
    steps = plan_steps(folder)
    late = steps[len(steps) // 2:]
    held = [s for s in late if s.get("held")]
    row = {"run": folder.name, "method": method, "ok": bool(metrics.get("success")),
           "reached": 100 * float(metrics.get("reached_fraction") or 0.0),
           "steps": len(steps),
           "held": 100 * len(held) / max(len(late), 1),
           "lag": float(np.median([s["lag_m"] for s in held])) if held else 0.0}
    if method == "tube":
        length = next((s["tube"]["length_m"] for s in steps if s.get("tube")), np.nan)
        row["progress"] = f"{steps[-1].get('lead_arc_m', np.nan):.0f} / {length:.0f}"
        row["chasing"] = float(np.median([s.get("chasing", 0) for s in late])) if late else 0
        row["released"] = ""
    else:
        length = next((s["path_length_m"] for s in steps if "path_length_m" in s), np.nan)
        row["progress"] = f"{steps[-1].get('path_progress_m', np.nan):.0f} / {length:.0f}"
        row["chasing"] = ""
        released = next((s["sim_time_s"] for s in steps if s.get("released")), None)
        row["released"] = "" if released is None else f"{released:.0f}"
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="?", type=Path, default=Path("results/sweep/runs"))
    parser.add_argument("--all", action="store_true", help="the successful runs too")
    args = parser.parse_args(argv)
    if not args.runs.is_dir():
        print(f"error: {args.runs}: no such folder", file=sys.stderr)
        return 2
    rows = []
    for folder in sorted(args.runs.iterdir()):
        if (folder / "metrics.json").is_file() and (folder / "plan.json").is_file():
            row = _row(folder)
            if row is not None and (args.all or not row["ok"]):
                rows.append(row)
    print("| run | ok | reached (%) | macro steps | held, 2nd half (%) | median lag when "
          "held (m) | chasing (Tube) | progress (m) | released at (s, FC) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['run']} | {'yes' if r['ok'] else 'no'} | {r['reached']:.1f} | "
              f"{r['steps']} | {r['held']:.0f} | {r['lag']:.1f} | {r['chasing']} | "
              f"{r['progress']} | {r['released']} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

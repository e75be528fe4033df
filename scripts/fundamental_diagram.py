"""The crowd's fundamental diagram: flow against density, measured on a run's trajectories.

Issue 16's 10,000-robot run queues before scenario1's passages (docs/scaling.md).  A bound
on the flow into each GC per macro step, the form proposed there, needs the flow a crowd
of our robots under our controller passes at a given density.  This measures it:

* the map is cut into square cells (``--cell`` m) and time into windows (``--window`` s);
* for every cell and window, over the robots that are inside the cell at the window's
  middle and have not yet first entered the target area (standing robots in the target
  are parked, not jammed): the density ``rho`` (robots per m^2 of the cell's free area),
  the robots' mean velocity vector over the window, and the flow ``J = rho |mean v|``
  (robots per metre of cross-section per second, the collective flow, not the mean speed);
* the cell-windows are binned by density; per bin the median and 90th percentile of J,
  and the mean speed.

The peak of the binned 90th percentile is the largest flow the crowd sustains (``J_max``,
at the critical density ``rho_c``).  Densities are also given as packing fractions
``rho pi r^2`` (0.9069 is the hexagonal disc packing of (9h)).

    .venv/bin/python scripts/fundamental_diagram.py RUN_FOLDER [RUN_FOLDER ...]
        [--cell 5] [--window 2] [--plot out.png] [--csv out.csv] [--scenario MAP]

Each folder must hold ``trajectories.npz`` and ``metrics.json`` (its ``scenario`` names
the map, a bundled name, unless ``--scenario`` gives it).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from crover_opt.geometry import union_signed_distance
from crover_opt.scenario import load_scenario
from crover_opt.sim.metrics import first_arrival, inside_target

# Density bins, as packing fractions rho pi r^2.
PACKING_EDGES = np.array([0.0, 0.01, 0.02, 0.04, 0.06, 0.08, 0.10, 0.13, 0.16, 0.20, 0.25,
                          0.30, 0.35, 0.40, 0.50, 0.60, 0.91])
MIN_ROBOTS = 3          # a cell-window with fewer robots says nothing about a crowd


def free_area(workspace, obstacles, cell: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cell edges in x and y and each cell's free area (m^2), from a 0.25 m sample grid."""
    x0, x1, y0, y1 = workspace.bounds
    xe = np.arange(x0, x1 + 1e-9, cell)
    ye = np.arange(y0, y1 + 1e-9, cell)
    step = 0.25
    sx = np.arange(x0 + step / 2, x1, step)
    sy = np.arange(y0 + step / 2, y1, step)
    gx, gy = np.meshgrid(sx, sy, indexing="ij")
    pts = np.c_[gx.ravel(), gy.ravel()]
    free = union_signed_distance(pts, obstacles) > 0 if obstacles else np.ones(len(pts), bool)
    area, _, _ = np.histogram2d(pts[free, 0], pts[free, 1], bins=(xe, ye))
    return xe, ye, area * step * step


def cell_windows(folder: Path, cell: float, window: float, scenario: str | None = None
                 ) -> dict:
    """Density, flow and speed of every occupied cell-window of one run (``scenario``: the
    map, if not the bundled one metrics.json names)."""
    metrics = json.loads((folder / "metrics.json").read_text())
    scenario = load_scenario(scenario or metrics["scenario"])   # its map and target only
    data = np.load(folder / "trajectories.npz")
    x = data["positions"]
    dt, radius = float(data["dt"]), float(data["radius"])
    target = scenario.swarm.target
    reach = scenario.swarm.reach_mahalanobis
    inside = inside_target(x, target, reach)
    # Row at which each robot first enters the target; never: past the last row.
    entered = np.where(inside.any(axis=0), first_arrival(x, target, reach, inside=inside),
                       len(x))
    del inside
    xe, ye, area = free_area(scenario.workspace, scenario.convex_obstacles, cell)
    w = max(1, int(round(window / dt)))
    rows = {"rho": [], "flow": [], "speed": [], "n": [], "t": []}
    for start in range(0, len(x) - w, w):
        mid = start + w // 2
        moving = entered > start + w                    # not yet in the target at the end
        p_mid = x[mid, moving]
        v = (x[start + w, moving] - x[start, moving]) / (w * dt)
        ix = np.searchsorted(xe, p_mid[:, 0], side="right") - 1
        iy = np.searchsorted(ye, p_mid[:, 1], side="right") - 1
        ok = (ix >= 0) & (ix < len(xe) - 1) & (iy >= 0) & (iy < len(ye) - 1)
        ix, iy, v = ix[ok], iy[ok], v[ok]
        key = ix * (len(ye) - 1) + iy
        order = np.argsort(key, kind="stable")
        key, v = key[order], v[order]
        cells, first, count = np.unique(key, return_index=True, return_counts=True)
        for c, f, n in zip(cells, first, count, strict=True):
            a = area.ravel()[c]
            if n < MIN_ROBOTS or a < 0.25 * cell * cell:
                continue
            rho = n / a
            mean_v = v[f:f + n].mean(axis=0)
            rows["rho"].append(rho)
            rows["flow"].append(rho * math.hypot(*mean_v))
            rows["speed"].append(float(np.linalg.norm(v[f:f + n], axis=1).mean()))
            rows["n"].append(int(n))
            rows["t"].append(mid * dt)
    out = {k: np.asarray(val, float) for k, val in rows.items()}
    out.update(radius=radius, n_robots=int(metrics["n_robots"]), scenario=metrics["scenario"],
               commit=str(metrics.get("git_commit", ""))[:7]
               + ("+dirty" if metrics.get("git_dirty") else ""))
    return out


def binned(run: dict) -> list[dict]:
    """Per packing bin: cell-windows, median and 90th-percentile flow, mean speed."""
    packing = run["rho"] * math.pi * run["radius"] ** 2
    table = []
    for lo, hi in zip(PACKING_EDGES[:-1], PACKING_EDGES[1:], strict=True):
        sel = (packing >= lo) & (packing < hi)
        if sel.sum() < 5:
            continue
        table.append({"packing_lo": lo, "packing_hi": hi, "cell_windows": int(sel.sum()),
                      "rho_median": float(np.median(run["rho"][sel])),
                      "flow_median": float(np.median(run["flow"][sel])),
                      "flow_p90": float(np.percentile(run["flow"][sel], 90)),
                      "speed_mean": float(run["speed"][sel].mean())})
    return table


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--cell", type=float, default=5.0, help="cell side (m)")
    parser.add_argument("--window", type=float, default=2.0, help="time window (s)")
    parser.add_argument("--plot", type=Path, help="write the diagram here (png)")
    parser.add_argument("--csv", type=Path, help="write the binned table here")
    parser.add_argument("--scenario", help="the map of every run (a bundled name or a path; "
                        "default: the scenario metrics.json names)")
    args = parser.parse_args(argv)
    runs, lines = [], []
    for folder in args.runs:
        if not (folder / "trajectories.npz").is_file():
            print(f"{folder}: no trajectories.npz", file=sys.stderr)
            return 2
        run = cell_windows(folder, args.cell, args.window, args.scenario)
        table = binned(run)
        runs.append((run, table))
        peak = max(table, key=lambda r: r["flow_p90"]) if table else None
        print(f"\n{folder.name}: {run['n_robots']} robots, {run['scenario']}, "
              f"{len(run['rho'])} cell-windows ({args.cell:g} m, {args.window:g} s), "
              f"run code {run['commit']}")
        print("| packing | cell-windows | rho (1/m^2) | J median (1/(m s)) | J p90 | "
              "mean speed (m/s) |")
        print("|---|---|---|---|---|---|")
        for r in table:
            print(f"| {r['packing_lo']:.2f}-{r['packing_hi']:.2f} | {r['cell_windows']} | "
                  f"{r['rho_median']:.2f} | {r['flow_median']:.3f} | {r['flow_p90']:.3f} | "
                  f"{r['speed_mean']:.3f} |")
            lines.append({"run": folder.name, **r})
        if peak:
            print(f"J_max {peak['flow_p90']:.3f} robots/(m s) (90th percentile) at packing "
                  f"{peak['packing_lo']:.2f}-{peak['packing_hi']:.2f} "
                  f"(rho {peak['rho_median']:.2f}/m^2)")
    if args.csv and lines:
        import csv

        with args.csv.open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(lines[0]))
            writer.writeheader()
            writer.writerows(lines)
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
        for run, table in runs:
            packing = run["rho"] * math.pi * run["radius"] ** 2
            label = f"{run['scenario']}, {run['n_robots']} robots, run code {run['commit']}"
            ax[0].scatter(packing, run["flow"], s=2, alpha=0.15)
            ax[0].plot([(r["packing_lo"] + r["packing_hi"]) / 2 for r in table],
                       [r["flow_p90"] for r in table], marker="o", label=f"{label}: p90")
            ax[1].plot([(r["packing_lo"] + r["packing_hi"]) / 2 for r in table],
                       [r["speed_mean"] for r in table], marker="o", label=label)
        ax[0].set(xlabel="packing fraction rho pi r^2", ylabel="flow J (robots / (m s))",
                  title="flow against density (cells, windows)")
        ax[1].set(xlabel="packing fraction rho pi r^2", ylabel="mean speed (m/s)",
                  title="speed against density")
        for a in ax:
            a.legend(fontsize=8)
            a.grid(alpha=0.3)
        commits = ", ".join(sorted({run["commit"] for run, _ in runs}))
        fig.suptitle(f"fundamental diagram (scripts/fundamental_diagram.py; run code {commits})",
                     fontsize=9)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
    return 0


if __name__ == "__main__":
    sys.exit(main())

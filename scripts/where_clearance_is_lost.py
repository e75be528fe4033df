"""Where and when each robot comes closest to an obstacle (Fig. 7's and Fig. 8's statistic).

The figures' statistic is each robot's minimum obstacle clearance over its whole trajectory
(``summary.json``'s ``min_dio_per_robot_m``).  This finds, for every robot of a finished run
folder (one with ``trajectories.npz``), the moment of that minimum and sorts it by place:

* **between two obstacles**: a second obstacle is within ``--gap`` metres of clearance
  too, on the opposite side (the outward normals at the two nearest points more than 120
  degrees apart): inside a passage;
* **beside one obstacle**: no such second one (a wall's face, a corner, a passage's
  mouth).

For each place it gives the number of robots, their median minimum clearance, how many sit
at the controller's floor (``--floor``: the margin the hard rows keep, 0.012 m for the
bundled robots; within 1 mm of it), the median number of neighbours within
``--crowd-reach`` robot radii at that moment (how crowded it was) and the median time.

    .venv/bin/python scripts/where_clearance_is_lost.py RUN_FOLDER [RUN_FOLDER ...] \
        [--gap 1.5] [--floor 0.012] [--crowd-reach 4] [--markdown OUT.md]
"""

from __future__ import annotations

import argparse
import json
import subprocess
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from crover_opt.geometry import signed_distances
from crover_opt.scenario import load_scenario

CHUNK = 200_000          # points per signed-distance call (memory)


def clearance_moments(positions: np.ndarray, radius: float, obstacles, gap: float,
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per robot: the row of its minimum obstacle clearance, that clearance (surface to
    surface), and whether it was then between two obstacles (see the module docstring)."""
    rows, n = positions.shape[:2]
    best = np.full(n, np.inf)
    best_row = np.zeros(n, dtype=int)
    per_chunk = max(1, CHUNK // n)
    for start in range(0, rows, per_chunk):
        block = positions[start:start + per_chunk]
        sd = signed_distances(block.reshape(-1, 2), obstacles)[0].reshape(
            len(obstacles), len(block), n)
        nearest = sd.min(axis=0) - radius
        k = nearest.argmin(axis=0)
        value = nearest[k, np.arange(n)]
        better = value < best
        best[better], best_row[better] = value[better], start + k[better]
    at = positions[best_row, np.arange(n)]
    sd, normal = signed_distances(at, obstacles)
    if len(obstacles) < 2:
        return best_row, best, np.zeros(n, dtype=bool)
    order = np.argsort(sd, axis=0)
    first, second = order[0], order[1]
    robots = np.arange(n)
    facing = np.einsum("ij,ij->i", normal[first, robots], normal[second, robots])
    between = (sd[second, robots] - radius <= gap) & (facing < -0.5)
    return best_row, best, between


def crowding(positions: np.ndarray, rows: np.ndarray, reach: float) -> np.ndarray:
    """Per robot: neighbours within ``reach`` (metres) at the row of its minimum."""
    count = np.zeros(len(rows), dtype=int)
    for row in np.unique(rows):
        robots = np.nonzero(rows == row)[0]
        tree = cKDTree(positions[row])
        count[robots] = [len(tree.query_ball_point(positions[row, i], reach)) - 1
                         for i in robots]
    return count


def analyse(folder: Path, *, gap: float, floor: float, crowd_reach: float) -> dict:
    metrics = json.loads((folder / "metrics.json").read_text())
    scenario = load_scenario(metrics["scenario"], robots=metrics["n_robots"])
    with np.load(folder / "trajectories.npz") as data:
        positions = np.asarray(data["positions"], dtype=float)
        radius, dt = float(data["radius"]), float(data["dt"])
    rows, clearance, between = clearance_moments(positions, radius, scenario.obstacles, gap)
    crowd = crowding(positions, rows, crowd_reach * radius)
    summary_file = folder / "summary.json"
    recorded = None
    if summary_file.is_file():
        recorded = float(np.nanmedian(np.array(
            json.loads(summary_file.read_text())["min_dio_per_robot_m"], dtype=float)))
    places = {"between two obstacles": between, "beside one obstacle": ~between}
    out = {"run": folder.name, "robots": len(clearance),
           "median": float(np.median(clearance)), "recorded_median": recorded,
           "at_floor": int(np.sum(clearance <= floor + 1e-3)), "places": {}}
    for name, sel in places.items():
        if not sel.any():
            out["places"][name] = {"robots": 0}
            continue
        out["places"][name] = {
            "robots": int(sel.sum()), "median": float(np.median(clearance[sel])),
            "at_floor": int(np.sum(clearance[sel] <= floor + 1e-3)),
            "crowd": float(np.median(crowd[sel])),
            "time_s": float(np.median(rows[sel]) * dt),
            "x_quartiles": np.percentile(positions[rows[sel], np.nonzero(sel)[0], 0],
                                         [25, 50, 75]).tolist()}
    return out


def markdown(results: list[dict], command: str) -> str:
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True, check=False).stdout.strip() or "unknown"
    lines = [f"Made by `{command}` at commit {commit}.", "",
             "| run | robots | median min clearance (m) | at the floor | place | robots "
             "| median (m) | at the floor | neighbours near (median) | time (s, median) "
             "| x quartiles (m) |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        first = True
        for name, p in r["places"].items():
            head = (f"| {r['run']} | {r['robots']} | {r['median']:.3f} | {r['at_floor']} "
                    if first else "| | | | ")
            first = False
            if p["robots"] == 0:
                lines.append(head + f"| {name} | 0 | | | | | |")
                continue
            q = ", ".join(f"{v:.2f}" for v in p["x_quartiles"])
            lines.append(head + f"| {name} | {p['robots']} | {p['median']:.3f} | "
                         f"{p['at_floor']} | {p['crowd']:.0f} | {p['time_s']:.1f} | {q} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    import sys

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--gap", type=float, default=1.5,
                    help="a second obstacle within this clearance, opposite: a passage (m, "
                         "default 1.5)")
    ap.add_argument("--floor", type=float, default=0.012,
                    help="the clearance the controller keeps (m, default 0.012)")
    ap.add_argument("--crowd-reach", type=float, default=4.0,
                    help="neighbours counted within this many robot radii (default 4)")
    ap.add_argument("--markdown", type=Path, help="write the table here")
    args = ap.parse_args(argv)
    results = []
    for run in args.runs:
        if not (run / "trajectories.npz").is_file():
            raise SystemExit(f"{run}: no trajectories.npz (a finished run folder of "
                             "`crover run`, trajectories kept)")
        r = analyse(run, gap=args.gap, floor=args.floor, crowd_reach=args.crowd_reach)
        results.append(r)
        print(f"{r['run']}: median min clearance {r['median']:.3f} m (summary.json: "
              f"{r['recorded_median']}), {r['at_floor']} of {r['robots']} at the floor")
        for name, p in r["places"].items():
            if p["robots"]:
                print(f"  {name}: {p['robots']} robots, median {p['median']:.3f} m, "
                      f"{p['at_floor']} at the floor, {p['crowd']:.0f} neighbours near, "
                      f"t {p['time_s']:.1f} s, x {p['x_quartiles']}")
    if args.markdown:
        command = " ".join(["scripts/where_clearance_is_lost.py", *sys.argv[1:]])
        args.markdown.write_text(markdown(results, command))


if __name__ == "__main__":
    main()

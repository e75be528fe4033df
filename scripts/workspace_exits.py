"""Which robots of finished runs left the workspace, and how far (runs made before the
workspace's edges bounded the robots carry no ``workspace_exits`` in metrics.json).

For each run folder (``trajectories.npz`` and ``metrics.json``; its ``scenario`` names the
map): the robots whose disc ever left the workspace's box, the farthest any disc reached
beyond an edge, and the share of robot-rows spent (partly) outside, from
``crover_opt.sim.metrics.workspace_clearance_per_robot``.

    .venv/bin/python scripts/workspace_exits.py RUN_FOLDER [RUN_FOLDER ...]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from crover_opt.scenario import load_scenario
from crover_opt.sim.metrics import workspace_clearance_per_robot


def exits(folder: Path) -> dict:
    metrics = json.loads((folder / "metrics.json").read_text())
    bounds = load_scenario(metrics["scenario"], robots=2).workspace.bounds
    with np.load(folder / "trajectories.npz") as data:
        x, radius = data["positions"], float(data["radius"])
    # Every robot-row's clearance once (as one row of T * N robots), then each robot's least.
    rows = workspace_clearance_per_robot(x.reshape(1, -1, 2), radius, bounds).reshape(x.shape[:2])
    per_robot = rows.min(axis=0)
    return {"run": folder.name, "method": metrics.get("method"), "robots": len(per_robot),
            "exits": int((per_robot < 0).sum()), "farthest_m": float(max(0.0, -per_robot.min())),
            "rows_outside": float((rows < 0).mean())}


def main(folders: list[Path]) -> None:
    print("| run | method | robots | robots that left | farthest beyond an edge (m) "
          "| robot-rows outside |")
    print("|---|---|---|---|---|---|")
    for folder in folders:
        r = exits(folder)
        print(f"| {r['run']} | {r['method']} | {r['robots']} | {r['exits']} | "
              f"{r['farthest_m']:.2f} | {100 * r['rows_outside']:.2f} % |")


if __name__ == "__main__":
    main([Path(a) for a in sys.argv[1:]])

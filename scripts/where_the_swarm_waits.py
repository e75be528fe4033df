"""Where the robots of a scenario1 run stand at its last row, by region (issue 16's queue).

For each region of scenario1 (before the obstacles, the passages of the first column, the
slot between the columns and the target): how many robots, their median nearest-neighbour
distance and the local packing fraction from the 6 nearest neighbours
(``6 r^2 / d_6^2``, the footprints of 6 discs in the disc reaching the 6th neighbour).

    .venv/bin/python scripts/where_the_swarm_waits.py RUN_FOLDER
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree


def regions(x: np.ndarray) -> dict[str, np.ndarray]:
    first_column = (x[:, 0] > 78) & (x[:, 0] < 110)
    return {
        "before the obstacles (x <= 78 m)": x[:, 0] <= 78,
        "lower passage (78 < x < 110, y <= 55)": first_column & (x[:, 1] <= 55),
        "middle passage (78 < x < 110, 55 < y < 90)": first_column & (x[:, 1] > 55)
        & (x[:, 1] < 90),
        "upper passage (78 < x < 110, y >= 90)": first_column & (x[:, 1] >= 90),
        "beyond, before the target (110 <= x < 150)": (x[:, 0] >= 110) & (x[:, 0] < 150),
    }


def main(folder: Path) -> None:
    data = np.load(folder / "trajectories.npz")
    positions = data["positions"]          # an npz member is read anew at every access
    x, r = positions[-1], float(data["radius"])
    tree = cKDTree(x)
    print(f"{folder}: {len(x)} robots at t = {(len(positions) - 1) * float(data['dt']):.1f} s")
    for name, inside in regions(x).items():
        n = int(inside.sum())
        if n < 7:
            print(f"- {name}: {n} robots")
            continue
        d, _ = tree.query(x[inside], k=7)
        packing = 6 * r * r / d[:, 6] ** 2
        print(f"- {name}: {n} robots, median nearest neighbour {np.median(d[:, 1]):.2f} m, "
              f"packing median {np.median(packing):.2f}, 90th percentile "
              f"{np.percentile(packing, 90):.2f}")


if __name__ == "__main__":
    main(Path(sys.argv[1]))

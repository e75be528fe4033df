"""What ends a run after its robots have arrived: first arrivals against robots leaving again.

A run succeeds when every robot is in the target area at the same control step
(``reached_fraction`` of the last row).  This reads a run's ``trajectories.npz`` and tells
apart the two things that can set that moment: the last robot's *first* arrival, and robots
that arrived and then left the area again (``D_mean_m`` and ``t_dest_s`` count motion until
the first arrival only)::

    .venv/bin/python scripts/arrival_tail.py RUN [--at 500 550 600] [--after 600]

prints the last first arrival and its quantiles, the robots first arrived by each ``--at``
time, the robots in the area at the end, the robots that entered the area at or after
``--after`` seconds and left it again (with the Mahalanobis distances at which they left),
and per target component where robots leave the area and where the last tenth of the
first arrivals enter it (the angle about the component's mean).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from crover_opt.scenario import load_scenario
from crover_opt.sim.metrics import first_arrival, inside_target


def _leaving(inside: np.ndarray, after_row: int) -> np.ndarray:
    """``(T + 1 - after_row, N)``: robot i is outside at that row (counted from
    ``after_row``) after having been in the area at an earlier one, from ``after_row`` on."""
    part = inside[after_row:]
    return np.logical_or.accumulate(part, axis=0) & ~part


def leavers(inside: np.ndarray, after_row: int = 0) -> np.ndarray:
    """Robots in the area at some row ``>= after_row`` and outside it at a later row;
    ``inside`` is ``(T + 1, N)`` (:func:`crover_opt.sim.metrics.inside_target`)."""
    return np.nonzero(_leaving(inside, after_row).any(axis=0))[0]


def analyse(positions, dt: float, target, reach: float, at, after: float) -> dict:
    inside = inside_target(positions, target, reach)
    first_rows = first_arrival(positions, target, reach, inside=inside)
    first = first_rows * dt
    ever = inside.any(axis=0)
    after_row = int(round(after / dt))
    leaving = _leaving(inside, after_row)
    left = np.nonzero(leaving.any(axis=0))[0]
    out_rows = after_row + np.argmax(leaving[:, left], axis=0)     # each leaver's first exit
    exits = target.mahalanobis(positions[out_rows, left]).min(axis=1)
    sides = by_component(positions, inside, first_rows, target)
    return {"robots": int(positions.shape[1]), "rows": int(positions.shape[0]),
            "end_s": (positions.shape[0] - 1) * dt,
            "never_arrived": int((~ever).sum()),
            "last_first_arrival_s": float(first[ever].max()) if ever.any() else None,
            "first_arrival_quantiles_s": {q: float(np.quantile(first[ever], q))
                                          for q in (0.99, 0.999)} if ever.any() else {},
            "first_arrived_by": {float(t): int((ever & (first <= t)).sum()) for t in at},
            "inside_at_end": int(inside[-1].sum()),
            "left_after": float(after), "leavers": int(len(left)),
            "leaving_mahalanobis_median": float(np.median(exits)) if len(left) else None,
            **sides}


def _angles(points, target) -> tuple[np.ndarray, np.ndarray]:
    """Each point's nearest target component (Mahalanobis) and its angle about that
    component's mean, degrees (0: +x, 90: +y)."""
    k = np.argmin(target.mahalanobis(points), axis=1)
    d = points - target.means[k]
    return k, np.degrees(np.arctan2(d[:, 1], d[:, 0]))


def by_component(positions, inside, first_rows, target, late_share: float = 0.1) -> dict:
    """Where robots leave the area and where the last ``late_share`` of first arrivals
    enter it: per target component, the count and the median angle about its mean of the
    exits (a row in the area followed by one outside) and of those first entries."""
    was_in, out_next = inside[:-1], ~inside[1:]
    rows, robots = np.nonzero(was_in & out_next)
    exits = positions[rows + 1, robots]
    first_rows = np.asarray(first_rows)
    ever = inside.any(axis=0)
    cut = np.quantile(first_rows[ever], 1 - late_share) if ever.any() else np.inf
    late = np.nonzero(ever & (first_rows >= cut))[0]
    entries = positions[first_rows[late], late]
    out = {}
    for name, points in (("exits_by_component", exits), ("late_entries_by_component", entries)):
        k, angle = _angles(points.reshape(-1, 2), target)
        out[name] = [{"mean": target.means[j].tolist(), "count": int((k == j).sum()),
                      "angle_median_deg": float(np.median(angle[k == j])) if (k == j).any()
                      else None} for j in range(target.n_components)]
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="a run folder with metrics.json and trajectories.npz")
    ap.add_argument("--at", type=float, nargs="*", default=[])
    ap.add_argument("--after", type=float, default=0.0,
                    help="count robots that entered at or after this time and left again")
    args = ap.parse_args(argv)
    metrics = json.loads((args.run / "metrics.json").read_text())
    scenario = load_scenario(metrics["scenario"], robots=metrics["n_robots"])
    with np.load(args.run / "trajectories.npz") as data:
        positions = np.asarray(data["positions"], dtype=float)
        dt = float(data["dt"])
    result = analyse(positions, dt, scenario.swarm.target,
                     scenario.swarm.reach_mahalanobis, args.at, args.after)
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()

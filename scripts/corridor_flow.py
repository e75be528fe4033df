"""Which passage sets the end of a run: robots through each cut, when, and at what flow.

A cut is a vertical segment ``x = X`` for ``Y0 <= y < Y1`` (one passage of a map's column of
obstacles).  For every robot this finds the first trajectory row at which its x reaches X
and the y it crossed at; per cut it gives how many robots crossed through it, the 5th,
50th and 95th percentiles of their crossing times, the flow through it (robots per second
in ``--window``-second windows: the peak, and the mean over the windows above half the
peak) and the band of y they used (5th-95th percentile).  The cut whose 95th percentile
comes last is the one the swarm's last robots wait for.

With ``--region X0:X1:Y0:Y1`` (a box) and ``--at T ...`` (seconds) it also gives, at each
time, the robots in the box that have not yet entered the target area, their packing
fraction ``n pi r^2 / area`` and their mean speed and x velocity over the next second.

    .venv/bin/python scripts/corridor_flow.py RUN_FOLDER --cut 126:0:50 --cut 126:50:110 \
        --cut 126:110:160 [--window 20] [--region 112:138:78:98 --at 250 300 350]

``RUN_FOLDER`` holds ``trajectories.npz`` (INTERFACE.md section 4).  Robots that never reach
X are counted apart (``never``).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np


def _numbers(text: str, form: str) -> list[float]:
    """``text`` as the colon-separated numbers ``form`` names (e.g. ``X:Y0:Y1``)."""
    values = text.split(":")
    try:
        if len(values) != form.count(":") + 1:
            raise ValueError
        return [float(v) for v in values]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {form} (metres), got {text!r}") from None


class _FromText:
    """A box or a cut given on the command line as colon-separated numbers."""

    FORM: ClassVar[str]          # e.g. "X:Y0:Y1"
    RULE: ClassVar[str]          # what the numbers must satisfy, in words

    @classmethod
    def parse(cls, text: str):
        value = cls(*_numbers(text, cls.FORM))
        if not value.valid():
            raise argparse.ArgumentTypeError(f"{cls.FORM} needs {cls.RULE}, got {text!r}")
        return value


@dataclass(frozen=True)
class Cut(_FromText):
    x: float
    y0: float
    y1: float
    FORM: ClassVar[str] = "X:Y0:Y1"
    RULE: ClassVar[str] = "Y0 < Y1"

    def valid(self) -> bool:
        return self.y0 < self.y1

    def label(self) -> str:
        return f"x = {self.x:g} m, {self.y0:g} <= y < {self.y1:g} m"


@dataclass(frozen=True)
class Region(_FromText):
    x0: float
    x1: float
    y0: float
    y1: float
    FORM: ClassVar[str] = "X0:X1:Y0:Y1"
    RULE: ClassVar[str] = "X0 < X1 and Y0 < Y1"

    def valid(self) -> bool:
        return self.x0 < self.x1 and self.y0 < self.y1


def region_crowd(positions: np.ndarray, dt: float, radius: float, region: Region, times,
                 waiting=None) -> list[dict]:
    """At each of ``times`` (s): the robots inside ``region`` (of those ``waiting`` says,
    default all), their packing fraction and their mean speed and x velocity over the
    next second (or the rows left)."""
    area = (region.x1 - region.x0) * (region.y1 - region.y0)
    ahead = max(1, int(round(1.0 / dt)))
    out = []
    for t in times:
        k = min(int(round(t / dt)), len(positions) - 2)
        k1 = min(k + ahead, len(positions) - 1)
        p, v = positions[k], (positions[k1] - positions[k]) / ((k1 - k) * dt)
        inside = ((p[:, 0] > region.x0) & (p[:, 0] < region.x1) & (p[:, 1] > region.y0)
                  & (p[:, 1] < region.y1))
        if waiting is not None:
            inside &= waiting[k]
        n = int(inside.sum())
        out.append({"t": k * dt, "robots": n, "packing": n * np.pi * radius**2 / area,
                    "speed": float(np.linalg.norm(v[inside], axis=1).mean()) if n else 0.0,
                    "vx": float(v[inside, 0].mean()) if n else 0.0})
    return out


def first_crossings(positions: np.ndarray, x: float) -> tuple[np.ndarray, np.ndarray]:
    """Per robot: the first row at which its x is at least ``x`` (-1: never) and its y there."""
    past = positions[:, :, 0] >= x
    row = np.where(past.any(axis=0), np.argmax(past, axis=0), -1)
    y = positions[np.maximum(row, 0), np.arange(positions.shape[1]), 1]
    return row, np.where(row >= 0, y, np.nan)


def cut_flow(positions: np.ndarray, dt: float, cuts, window: float = 20.0) -> list[dict]:
    """One dict per cut: ``robots``, crossing-time percentiles ``t5``/``t50``/``t95`` (s),
    ``peak_flow`` and ``busy_flow`` (robots/s), ``y5``/``y95`` (m); and one last dict for
    the robots that reach no cut's X (``never``)."""
    rows = []
    duration = (len(positions) - 1) * dt
    edges = np.arange(0.0, duration + window, window)
    crossings = {c.x: first_crossings(positions, c.x) for c in cuts}
    for cut in cuts:
        row, y = crossings[cut.x]
        through = (row >= 0) & (y >= cut.y0) & (y < cut.y1)
        t, ys = row[through] * dt, y[through]
        entry = {"cut": cut.label(), "robots": int(through.sum())}
        if through.any():
            counts, _ = np.histogram(t, bins=edges)
            flows = counts / window
            busy = flows[flows > 0.5 * flows.max()]
            entry.update(t5=float(np.percentile(t, 5)), t50=float(np.median(t)),
                         t95=float(np.percentile(t, 95)), peak_flow=float(flows.max()),
                         busy_flow=float(busy.mean()), y5=float(np.percentile(ys, 5)),
                         y95=float(np.percentile(ys, 95)))
        rows.append(entry)
    never = np.ones(positions.shape[1], bool)
    for row, _ in crossings.values():
        never &= row < 0
    rows.append({"cut": "never", "robots": int(never.sum())})
    return rows


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--cut", type=Cut.parse, action="append", required=True)
    ap.add_argument("--window", type=float, default=20.0)
    ap.add_argument("--region", type=Region.parse, action="append", default=[])
    ap.add_argument("--at", type=float, nargs="+", default=[])
    args = ap.parse_args(argv)
    data = np.load(args.run / "trajectories.npz")
    positions, dt, radius = data["positions"], float(data["dt"]), float(data["radius"])
    print(f"{args.run}: {positions.shape[1]} robots, {(len(positions) - 1) * dt:.1f} s")
    print("| cut | robots | crossing t 5 / 50 / 95 % (s) | flow peak / busy (robots/s) "
          "| y used 5-95 % (m) |")
    print("|---|---|---|---|---|")
    for r in cut_flow(positions, dt, args.cut, args.window):
        if "t50" not in r:
            print(f"| {r['cut']} | {r['robots']} | | | |")
            continue
        print(f"| {r['cut']} | {r['robots']} | {r['t5']:.0f} / {r['t50']:.0f} / "
              f"{r['t95']:.0f} | {r['peak_flow']:.1f} / {r['busy_flow']:.1f} | "
              f"{r['y5']:.1f}-{r['y95']:.1f} |")
    if args.region and args.at:
        import json

        from crover_opt.scenario import load_scenario
        from crover_opt.sim.metrics import inside_target

        scenario = json.loads((args.run / "metrics.json").read_text())["scenario"]
        swarm = load_scenario(scenario, robots=2).swarm
        arrived = np.logical_or.accumulate(
            inside_target(positions, swarm.target, swarm.reach_mahalanobis), axis=0)
        for region in args.region:
            print(f"\nregion x {region.x0:g}-{region.x1:g}, y {region.y0:g}-{region.y1:g} m "
                  "(robots not yet arrived)")
            print("| t (s) | robots | packing | speed (m/s) | vx (m/s) |")
            print("|---|---|---|---|---|")
            for r in region_crowd(positions, dt, radius, region, args.at, ~arrived):
                print(f"| {r['t']:.0f} | {r['robots']} | {r['packing']:.3f} | "
                      f"{r['speed']:.2f} | {r['vx']:.2f} |")


if __name__ == "__main__":
    main()

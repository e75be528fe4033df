"""The finished runs as the tables, figures and claims read them.

A run folder (``OUT/sweep/runs/<run id>/``) holds ``metrics.json`` and ``plan.json`` (from
the run) and, once the reproduction has seen its trajectories, two compact files that the
committed results keep in place of ``trajectories.npz`` (which is not committed):

``summary.json``  per robot: the minimum clearance to obstacles and to the other robots
                  over the whole trajectory, the first arrival time and the path length
                  until then (metres and seconds); with the run's commit and step count,
                  so a summary left over from another run of the same id is noticed
``paths.npz``     (figure runs only) the positions thinned to at most
                  :data:`PATH_FRAMES` frames, float16, for Figs. 6 and 8

So every table and figure regenerates with ``--tables-only`` from committed files.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..runspec import RunSpec
from ..sim.record import plan_steps

__all__ = ["RunRecord", "Results", "write_summary", "summary_matches", "load_record",
           "plan_steps", "Stat", "stat", "PATH_FRAMES", "median_clearance", "dmpc_time_per_robot"]

PATH_FRAMES = 150
SUMMARY_VERSION = 1


def _rounded(values, digits: int = 5) -> list:
    return [None if not math.isfinite(v) else round(float(v), digits) for v in values]


def per_robot_pair_clearance(positions, radius: float) -> np.ndarray:
    """Each robot's smallest ``|x_i - x_j| - 2 r`` over time and the other robots, ``(N,)``
    (``+inf`` with one robot)."""
    from scipy.spatial import cKDTree

    x = np.asarray(positions, dtype=float)
    out = np.full(x.shape[1], np.inf)
    if x.shape[1] < 2:
        return out
    for frame in x:
        dist, _ = cKDTree(frame).query(frame, k=2)
        np.minimum(out, dist[:, 1] - 2 * radius, out=out)
    return out


def summary_matches(summary: dict | None, metrics: dict) -> bool:
    """Whether ``summary`` was made from the run whose metrics are ``metrics``."""
    return bool(summary) and summary.get("version") == SUMMARY_VERSION and all(
        summary.get(k) == metrics.get(k) for k in ("git_commit", "control_steps", "n_robots",
                                                    "t_s"))


def ensure_summary(record: "RunRecord", *, paths: bool = False) -> "RunRecord":
    """``record`` with its summary.json (and paths.npz with ``paths``) written from the
    trajectories where missing or made from another run; unchanged without trajectories."""
    folder = record.folder
    want_paths = paths and not (folder / "paths.npz").is_file()
    if (folder / "trajectories.npz").is_file() and (
            not summary_matches(record.summary, record.metrics) or want_paths):
        record.summary = write_summary(folder, record.spec, paths=paths)
    return record


def write_summary(folder: Path, spec: RunSpec, *, paths: bool = False) -> dict:
    """``summary.json`` (and ``paths.npz`` with ``paths``) of a finished run folder, from
    its ``trajectories.npz``; returns the summary."""
    from ..sim.metrics import arrived, first_arrival, obstacle_clearance_per_robot, path_lengths
    from ..sim.record import atomic_savez, atomic_write_json, read_trajectories

    folder = Path(folder)
    metrics = json.loads((folder / "metrics.json").read_text())
    traj = read_trajectories(folder / "trajectories.npz")
    x = np.asarray(traj["positions"], dtype=float)
    radius, dt = float(traj["radius"]), float(traj["dt"])
    sc = spec.load_scenario()
    ever = arrived(x.reshape(-1, 2), sc.swarm.target, sc.swarm.reach_mahalanobis).reshape(
        x.shape[:2]).any(axis=0)
    first = first_arrival(x, sc.swarm.target, sc.swarm.reach_mahalanobis)
    summary = {
        "version": SUMMARY_VERSION, "run_id": spec.run_id,
        **{k: metrics.get(k) for k in ("git_commit", "control_steps", "n_robots", "t_s")},
        "min_dio_per_robot_m": _rounded(obstacle_clearance_per_robot(x, radius,
                                                                     sc.obstacles)),
        "min_dij_per_robot_m": _rounded(per_robot_pair_clearance(x, radius)),
        "first_arrival_s": [round(float(f) * dt, 3) if e else None
                            for f, e in zip(first, ever, strict=True)],
        "path_until_arrival_m": _rounded(path_lengths(x, first), 3),
    }
    atomic_write_json(folder / "summary.json", summary)
    if paths:
        keep = np.unique(np.linspace(0, len(x) - 1, min(len(x), PATH_FRAMES)).round()
                         .astype(int))
        atomic_savez(folder / "paths.npz", positions=x[keep].astype(np.float16),
                     frames=keep, dt=np.float64(dt))
    return summary


@dataclass
class RunRecord:
    """One finished run: its spec, metrics.json, summary.json (None if absent) and why it
    is stale (None: the code at HEAD made it)."""

    spec: RunSpec
    metrics: dict
    summary: dict | None = None
    stale: str | None = None
    folder: Path | None = None

    @property
    def run_id(self) -> str:
        return self.spec.run_id

    @property
    def success(self) -> bool:
        return bool(self.metrics.get("success"))

    @property
    def contact(self) -> bool:
        return bool(self.metrics.get("contact"))

    def value(self, key: str) -> float:
        """A number of metrics.json (NaN when absent or null)."""
        v = self.metrics.get(key)
        return math.nan if v is None else float(v)

    def per_robot(self, key: str) -> np.ndarray | None:
        """A per-robot array of summary.json (NaN for null), or None without a summary."""
        if not self.summary or key not in self.summary:
            return None
        return np.array([math.nan if v is None else v for v in self.summary[key]], float)

    def paths(self) -> np.ndarray | None:
        """The thinned positions ``(K, N, 2)`` of ``paths.npz`` (figure runs), else the full
        trajectories if still on disk, else None."""
        if self.folder is None:
            return None
        if (self.folder / "paths.npz").is_file():
            with np.load(self.folder / "paths.npz") as data:
                return np.asarray(data["positions"], dtype=float)
        if (self.folder / "trajectories.npz").is_file():
            from ..sim.record import read_trajectories

            return read_trajectories(self.folder / "trajectories.npz")["positions"]
        return None

    def plans(self) -> list:
        """The run's macro steps (:func:`plan_steps`; none without a folder or plan.json)."""
        return [] if self.folder is None else plan_steps(self.folder, missing_ok=True)


def load_record(folder: Path, spec: RunSpec, *, stale_of=None) -> RunRecord | None:
    """The record of a finished run folder (None when it has no metrics.json)."""
    folder = Path(folder)
    try:
        metrics = json.loads((folder / "metrics.json").read_text())
    except (OSError, json.JSONDecodeError):
        return None
    summary = None
    if (folder / "summary.json").is_file():
        summary = json.loads((folder / "summary.json").read_text())
        if not summary_matches(summary, metrics):
            summary = None
    stale = stale_of(metrics) if stale_of is not None else None
    return RunRecord(spec, metrics, summary, stale, folder)


@dataclass
class Results:
    """The records of the finished runs, by run id, and the errors of the failed ones."""

    records: dict[str, RunRecord] = field(default_factory=dict)
    errors: dict[str, str] = field(default_factory=dict)

    def cell(self, specs) -> list[RunRecord]:
        """The finished runs among ``specs`` (a cell's seeds), in their order."""
        return [self.records[s.run_id] for s in specs if s.run_id in self.records]

    def get(self, spec) -> RunRecord | None:
        return self.records.get(spec.run_id)


def median_clearance(record: RunRecord) -> float:
    """The median over robots of each robot's minimum obstacle clearance (NaN without a
    summary)."""
    c = record.per_robot("min_dio_per_robot_m")
    return float(np.nanmedian(c)) if c is not None and np.isfinite(c).any() else math.nan


# Fig. 7's mechanism at the macroscopic level: the planned mixtures' probability mass
# within this distance of an obstacle (1 m: the scale of the robots' median per-robot
# clearance on scenario2, 1.1-1.2 m), estimated from this many draws per macro step with
# this seed (the estimate's standard error is reported with it).  Not tuned to the verdict:
# on the Fig. 7 runs at run code 2c1936b (alpha 0.05 / 0.3 in %, seeds file, 1, 2) the
# verdict is the same, 2 of 3 seeds, at 0.5 m (1.14/1.10, 1.03/1.13, 0.91/1.07), 1 m
# (1.88/1.74, 1.66/1.84, 1.31/1.69) and 2 m (4.29/3.82, 3.74/4.16, 2.53/3.70).
NEAR_OBSTACLE_M = 1.0
PLAN_DRAWS_PER_STEP = 4000
PLAN_DRAW_SEED = 0


def near_obstacle_hits(gmm, obstacles, rng: np.random.Generator, *,
                       draws: int = PLAN_DRAWS_PER_STEP,
                       distance: float = NEAR_OBSTACLE_M) -> np.ndarray:
    """``draws`` samples of the mixture ``gmm`` (drawn with ``rng``): whether each lies
    within ``distance`` of an obstacle (convex polygons), as a boolean array."""
    from ..geometry import signed_distances

    sd, _ = signed_distances(gmm.sample(draws, seed=rng), obstacles)
    return sd.min(axis=0) < distance


def planned_mass_near(record: RunRecord, obstacles, distance: float = NEAR_OBSTACLE_M
                      ) -> tuple[float, float]:
    """Monte Carlo estimate of the planned mixtures' mass within ``distance`` of the
    ``obstacles`` (convex polygons), pooled over the run's macro steps (plan.json's
    ``planned``), and its standard error; ``(nan, nan)`` without plans."""
    from ..gmm import GaussianMixture

    plans = [p["planned"] for p in record.plans() if "planned" in p]
    if not plans:
        return math.nan, math.nan
    rng = np.random.default_rng(PLAN_DRAW_SEED)
    near = []
    for planned in plans:
        gmm = GaussianMixture.from_dict(planned)
        near.append(near_obstacle_hits(gmm, obstacles, rng, distance=distance))
    hits = np.concatenate(near)
    p = float(hits.mean())
    return p, float(np.sqrt(p * (1.0 - p) / hits.size))


def dmpc_time_per_robot(metrics: dict) -> float:
    """Table V's t_cal (s): the DMPC's solver time per robot per control step."""
    shares = metrics.get("control_time_shares") or {}
    steps = max(int(metrics.get("control_steps") or 0) * int(metrics.get("n_robots") or 0), 1)
    if "dmpc" not in shares or metrics.get("t_c_s") is None:
        return math.nan
    return float(shares["dmpc"]) * float(metrics["t_c_s"]) / steps


@dataclass(frozen=True)
class Stat:
    """Mean, standard deviation (ddof 1; NaN for one value), min and max of the finite
    values, and how many there were."""

    mean: float
    sd: float
    lo: float
    hi: float
    n: int

    def text(self, digits: int = 2) -> str:
        if self.n == 0:
            return "NaN"
        if self.n == 1:
            return f"{self.mean:.{digits}f}"
        return f"{self.mean:.{digits}f} ± {self.sd:.{digits}f}"


def stat(values) -> Stat:
    v = np.array([x for x in values if x is not None and math.isfinite(float(x))], float)
    if v.size == 0:
        return Stat(math.nan, math.nan, math.nan, math.nan, 0)
    return Stat(float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else math.nan,
                float(v.min()), float(v.max()), int(v.size))

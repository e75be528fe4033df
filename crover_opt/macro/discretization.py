"""Risk-aware planning space: the set C of Gaussian components (section V-B).

The GC means lie on a grid of spacing ``grid_spacing`` (the paper's 20 x 16 = 320 means at
5, 15, ..., 195 x 5, 15, ..., 155 on scenario1); means inside an obstacle or closer to one
than ``margin`` are removed.  Each covariance solves eq. (21):

    min_S  tr(A S) - log det S,   A = kappa N_o sum_i lambda_i^2 n_i n_i^T,
    s.t.   S > 0,  lb <= S_11, S_22 <= ub,  -ub <= S_12 <= ub,

with ``n_i`` the normal (eq. 4) of obstacle ``i`` at the GC mean.  The weights
``lambda_i = 1 / d_i`` (``d_i`` the distance to obstacle ``i``) make closer obstacles count
more, as the paper asks, and give eq. (21) a scale-free meaning: one obstacle at distance
``d`` alone leaves the standard deviation along its normal at ``d / sqrt(kappa N_o)``.
Obstacles farther than ``influence`` do not take part (``N_o`` counts the ones that do).
Without active bounds the minimiser is ``A^-1``; ``kappa = 0`` gives circular GCs at the
upper bound (the paper's non-risk-aware discretisation).

The programs of all GCs are solved together in one Drake MathematicalProgram (2x2 PSD
variables with Drake's log-det cost, exponential and PSD cones, Clarabel).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import SolverError
from ..geometry import Polygon, signed_distances, union_signed_distance
from ..gmm import gaussian_densities

__all__ = [
    "GCSet",
    "grid_means",
    "covariance_bounds",
    "obstacle_weight_matrices",
    "risk_aware_covariances",
    "build_gc_set",
    "gc_set_for_scenario",
]

CACHE_VERSION = 1


@dataclass(frozen=True, eq=False)
class GCSet:
    """The set C of risk-aware Gaussian components.

    Attributes
    ----------
    means : (G, 2) array, metres
    covariances : (G, 2, 2) array, square metres
    spacing : float, grid spacing in metres
    kappa : float, the weight of eq. (21) used
    removed : (R, 2) array, grid points dropped for lying in or near an obstacle
    """

    means: np.ndarray
    covariances: np.ndarray
    spacing: float
    kappa: float
    removed: np.ndarray

    @property
    def size(self) -> int:
        return len(self.means)

    def component_pdfs(self, points) -> np.ndarray:
        """Density of every GC at every point, ``(n, G)``."""
        return gaussian_densities(points, self.means, self.covariances)


def grid_means(bounds, spacing: float) -> np.ndarray:
    """Cell centres of a grid of the given spacing over ``(xmin, xmax, ymin, ymax)``."""
    xmin, xmax, ymin, ymax = bounds
    xs = np.arange(xmin + spacing / 2, xmax - spacing / 2 + 1e-9 * spacing, spacing)
    ys = np.arange(ymin + spacing / 2, ymax - spacing / 2 + 1e-9 * spacing, spacing)
    xx, yy = np.meshgrid(xs, ys, indexing="ij")
    return np.c_[xx.ravel(), yy.ravel()]


def covariance_bounds(spacing: float) -> tuple[float, float]:
    """``(lb, ub)`` of eq. (21c): standard deviations from 1% of the spacing to the spacing.

    The upper bound makes a GC far from obstacles ``spacing^2 I`` (100 I on the paper's 10 m
    grid, the covariance of the paper's initial and target components).
    """
    return (1e-4 * spacing**2, spacing**2)


def obstacle_weight_matrices(means, obstacles, kappa: float, influence: float) -> np.ndarray:
    """``A = kappa N_o sum_i lambda_i^2 n_i n_i^T`` of eq. (21a) for every mean, ``(G, 2, 2)``."""
    mu = np.atleast_2d(np.asarray(means, dtype=float))
    if not obstacles or kappa == 0:
        return np.zeros((len(mu), 2, 2))
    sd, normal = signed_distances(mu, obstacles)  # (N_o, G), (N_o, G, 2)
    near = sd <= influence
    lam = np.where(near, 1.0 / np.maximum(sd, 1e-9), 0.0)
    n_obstacles = near.sum(axis=0)  # N_o of each GC: the obstacles that take part
    outer = np.einsum("lg,lgi,lgj->gij", lam**2, normal, normal)
    return kappa * n_obstacles[:, None, None] * outer


def risk_aware_covariances(weight_matrices: np.ndarray, lb: float, ub: float,
                           solver: str = "clarabel") -> np.ndarray:
    """Solve eq. (21) for every GC in one Drake program; returns ``(G, 2, 2)``."""
    from pydrake.solvers import ClarabelSolver, MathematicalProgram, ScsSolver, SolverOptions

    a = np.asarray(weight_matrices, dtype=float)
    prog = MathematicalProgram()
    blocks = []
    for g in range(len(a)):
        s = prog.NewSymmetricContinuousVariables(2, f"S{g}")
        blocks.append(s)
        prog.AddLinearCost(np.array([a[g, 0, 0], a[g, 1, 1], 2 * a[g, 0, 1]]), 0.0,
                           [s[0, 0], s[1, 1], s[0, 1]])
        prog.AddMaximizeLogDeterminantCost(s)
        prog.AddBoundingBoxConstraint([lb, lb, -ub], [ub, ub, ub], [s[0, 0], s[1, 1], s[0, 1]])
    backend = {"clarabel": ClarabelSolver, "scs": ScsSolver}[solver]()
    options = SolverOptions()
    if solver == "clarabel":
        # Tight gaps: the covariances are tested as KKT points of eq. (21) to 1e-5.
        for key in ("tol_gap_abs", "tol_gap_rel", "tol_feas"):
            options.SetOption(ClarabelSolver.id(), key, 1e-10)
    result = backend.Solve(prog, None, options)
    if not result.is_success():
        raise SolverError(f"eq. (21) covariance program failed: {result.get_solution_result()}")
    cov = np.array([result.GetSolution(s) for s in blocks]).reshape(len(a), 2, 2)
    cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    # Interior-point solutions sit within solver tolerance of the box; keep them in it.
    cov[:, 0, 0] = np.clip(cov[:, 0, 0], lb, ub)
    cov[:, 1, 1] = np.clip(cov[:, 1, 1], lb, ub)
    return cov


def _cache_dir() -> Path:
    base = os.environ.get("CROVER_CACHE_DIR")
    if base:
        return Path(base)
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "crover_opt"


def _cache_key(bounds, obstacles, spacing, kappa, margin, influence) -> str:
    h = hashlib.sha256()
    h.update(repr((CACHE_VERSION, tuple(map(float, bounds)), float(spacing), float(kappa),
                   float(margin), float(influence))).encode())
    for obstacle in obstacles:
        h.update(np.ascontiguousarray(obstacle.vertices, dtype=float).tobytes())
        h.update(b"|")
    return h.hexdigest()[:32]


_MEMORY_CACHE: dict[str, GCSet] = {}


def build_gc_set(bounds, obstacles: tuple[Polygon, ...], *, spacing: float, kappa: float,
                 margin: float | None = None, influence: float | None = None,
                 cache: bool = True) -> GCSet:
    """The GC set C of a map (section V-B), cached in memory and on disk per map.

    Parameters
    ----------
    bounds : (xmin, xmax, ymin, ymax)
    obstacles : convex polygons (decompose non-convex obstacles first)
    spacing : grid spacing, metres
    kappa : weight of eq. (21); 0 gives circular GCs
    margin : GC means closer than this to an obstacle are removed (default spacing / 4)
    influence : obstacles farther than this from a mean are left out of its eq. (21)
        (default 3 spacing)
    """
    margin = 0.25 * spacing if margin is None else float(margin)
    influence = 3.0 * spacing if influence is None else float(influence)
    key = _cache_key(bounds, obstacles, spacing, kappa, margin, influence)
    if cache and key in _MEMORY_CACHE:
        return _MEMORY_CACHE[key]
    path = _cache_dir() / f"gcset-{key}.npz"
    if cache and path.is_file():
        try:
            with np.load(path) as data:
                gcs = GCSet(data["means"], data["covariances"], float(data["spacing"]),
                            float(data["kappa"]), data["removed"])
            _MEMORY_CACHE[key] = gcs
            return gcs
        except (OSError, KeyError, ValueError):
            pass  # a damaged cache file: rebuild it

    grid = grid_means(bounds, spacing)
    keep = union_signed_distance(grid, obstacles) >= margin
    means = grid[keep]
    lb, ub = covariance_bounds(spacing)
    a = obstacle_weight_matrices(means, list(obstacles), kappa, influence)
    covs = risk_aware_covariances(a, lb, ub) if len(means) else np.zeros((0, 2, 2))
    gcs = GCSet(means, covs, float(spacing), float(kappa), grid[~keep])
    if cache:
        _MEMORY_CACHE[key] = gcs
        _write_cache(path, gcs)
    return gcs


def _write_cache(path: Path, gcs: GCSet) -> None:
    """Write atomically; a cache that cannot be written is only a missed speed-up."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".npz.tmp")
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, means=gcs.means, covariances=gcs.covariances, spacing=gcs.spacing,
                     kappa=gcs.kappa, removed=gcs.removed)
        os.replace(tmp, path)
    except OSError:
        pass


def gc_set_for_scenario(scenario, *, kappa: float | None = None, cache: bool = True) -> GCSet:
    """C for a :class:`~crover_opt.scenario.Scenario` (its planner settings by default)."""
    planner = scenario.planner
    return build_gc_set(scenario.workspace.bounds, scenario.convex_obstacles,
                        spacing=planner.grid_spacing,
                        kappa=planner.kappa if kappa is None else kappa, cache=cache)

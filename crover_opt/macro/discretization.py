"""Risk-aware planning space: the set C of Gaussian components (section V-B).

The GC means lie on a grid of spacing ``grid_spacing`` (the paper's 20 x 16 = 320 means at
5, 15, ..., 195 x 5, 15, ..., 155 on scenario1); means inside an obstacle or closer to one
than ``margin`` are removed.  Each covariance solves eq. (21):

    min_S  tr(A S) - log det S,   A = kappa N_o sum_i lambda_i^2 n_i n_i^T,
    s.t.   S > 0,  lb <= S_11, S_22 <= ub,  -ub <= S_12 <= ub,

with ``n_i`` the normal (eq. 4) of obstacle ``i`` at the GC mean.  The weights

    lambda_i = min((s / d_i)^p, s / d_i) / s    (d_i the distance to obstacle i, s the spacing)

(``1 / d_i`` beyond one spacing, ``(s / d_i)^p / s`` within it) make closer obstacles count
more, as the paper asks, and are scale free (a map drawn in other units gives the same GCs
in those units).  One obstacle alone within one spacing leaves the standard deviation
along its normal at ``sigma_n = s (d/s)^p / sqrt(kappa N_o)``,
so the GC's own CVaR_alpha(-sd) = -d + A_alpha sigma_n (eq. 18, ``A_alpha`` = 2.06 at
alpha = 0.05) is positive for ``d / s < (A_alpha^2 / (kappa N_o))^(1 / (2 - 2p))``; for
the default ``p = 1/8`` and one obstacle for ``d < 0.91 s`` at kappa = 5 and ``d < 0.61 s``
at kappa = 10; beyond one spacing ``sigma_n = d / sqrt(kappa N_o)``, no risk once
``kappa N_o > A_alpha^2``.  With ``p = 1`` (``lambda = 1/d``) sigma_n is proportional to d and
no GC has a positive CVaR once ``kappa N_o > A_alpha^2``: eq. (21) would remove every risk
before (9i) could manage it (docs/design-notes.md, "Risk-aware GCs").
Obstacles farther than ``influence`` do not take part (``N_o`` counts the ones that do).
Without active bounds the minimiser is ``A^-1``; ``kappa = 0`` gives circular GCs at the
upper bound (the paper's non-risk-aware discretisation).

Every grid point in free space at least ``clearance`` (default: the robot radius, a robot
must fit at the mean) from every obstacle is a GC: the paper's means are "uniformly
distributed throughout the planning space" (section V-B) and its Fig. 8 shows them
adapting their shapes to the narrow passages.  GCs near obstacles are thin (eq. 21) and
may carry risk; (9i) and the density bound (9h) decide how much weight they take.

The programs of all GCs are solved together in one Drake MathematicalProgram (2x2 PSD
variables with Drake's log-det cost, exponential and PSD cones, Clarabel).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..atomic import atomic_savez, cache_root
from ..errors import SolverError
from ..geometry import Polygon, signed_distances, union_signed_distance
from ..gmm import gaussian_densities

__all__ = [
    "GCSet",
    "grid_means",
    "covariance_bounds",
    "footprint_capacity",
    "obstacle_weight_matrices",
    "risk_aware_covariances",
    "build_gc_set",
    "gc_set_for_scenario",
]

CACHE_VERSION = 2

# lambda_i = min((s / d_i)^p, s / d_i) / s: 1/d beyond one grid spacing (as before issue
# 12), flattened to (s / d_i)^p / s within it.  Swept (scripts/risk_sweep.py; design notes,
# "Risk-aware GCs") over p in {1, 3/4, 1/2, 3/8, 1/4, 1/8, 1/16}, the power everywhere or
# within one spacing only, and normalised weights, on macro rollouts of every bundled
# scenario: with p = 1 (lambda = 1/d) no GC of scenario1/2 or narrow_passages has a
# positive CVaR_0.05 and (9i) never binds; for p >= 1/4 it never binds on scenario2 (its
# 8 m passages put the GC means 3-5 m from the walls); p = 1/8 within one spacing binds on
# 4 of scenario2's 17 macro steps and every scenario arrives.  The power applied at every
# distance squashes GCs far from obstacles too (the many obstacles within 3 spacings of
# ddr_lab's GCs left them 0.08-0.13 m wide and its rollout stalled at 60 steps); within
# one spacing only, ddr_lab arrives in 12.  Normalised weights bind on 38-47 of 47-56
# steps of scenario2, beyond its 600 s bound.
RISK_WEIGHT_POWER = 0.125
RISK_WEIGHT_NEAR_ONLY = True
# Obstacles farther than this many spacings from a GC mean take no part in its eq. (21).
INFLUENCE_SPACINGS = 3.0
# The upper bound of (21c) in squared spacings: a free GC is s^2 I, the paper's 100 I on its
# 10 m grid (the covariance of its initial and target components).
UPPER_VARIANCE_SPACINGS = 1.0
# The densest packing of equal discs (hexagonal, Thue): pi / (2 sqrt 3).
HEXAGONAL_PACKING = float(np.pi / (2.0 * np.sqrt(3.0)))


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

    def footprint_capacity(self, radius: float, packing: float = HEXAGONAL_PACKING
                           ) -> np.ndarray:
        """How many robot footprints fit in every GC, ``(G,)``: see :func:`footprint_capacity`."""
        return footprint_capacity(self.covariances, radius, packing)


def footprint_capacity(covariances, radius: float, packing: float = HEXAGONAL_PACKING
                       ) -> np.ndarray:
    """The robots a Gaussian component can hold without packing them denser than discs allow.

    ``n robots ~ N(mu, S)`` have their highest expected density ``n / (2 pi sqrt(det S))``
    robots per m^2 at the mean; discs of radius ``r`` cannot be packed denser than
    ``packing / (pi r^2)`` per m^2.  So ``n <= packing * 2 pi sqrt(det S) / (pi r^2)``: as many
    footprints as fit, at that packing, in the ellipse of area ``2 pi sqrt(det S)`` (the
    Mahalanobis-radius-sqrt(2) ellipse, 63 % of the mass).  The density bound (9h) is
    ``omega_j N_r <= footprint_capacity_j``.
    """
    cov = np.asarray(covariances, dtype=float).reshape(-1, 2, 2)
    area = 2.0 * np.pi * np.sqrt(np.clip(np.linalg.det(cov), 0.0, None))
    return packing * area / (np.pi * float(radius) ** 2)


def grid_means(bounds, spacing: float) -> np.ndarray:
    """Cell centres of a grid of the given spacing over ``(xmin, xmax, ymin, ymax)``."""
    xmin, xmax, ymin, ymax = bounds
    xs = np.arange(xmin + spacing / 2, xmax - spacing / 2 + 1e-9 * spacing, spacing)
    ys = np.arange(ymin + spacing / 2, ymax - spacing / 2 + 1e-9 * spacing, spacing)
    xx, yy = np.meshgrid(xs, ys, indexing="ij")
    return np.c_[xx.ravel(), yy.ravel()]


def covariance_bounds(spacing: float, radius: float | None = None) -> tuple[float, float]:
    """``(lb, ub)`` of eq. (21c) on the variances.

    ``ub = s^2`` makes a GC far from obstacles ``s^2 I`` (100 I on the paper's 10 m grid, the
    covariance of the paper's initial and target components).  ``lb = r^2`` (``r`` the robot
    radius) keeps every standard deviation at least one footprint radius: a thinner GC would
    ask the robots to line up, and is what (21c) is for ("far from singularity").  Without a
    robot, ``lb = 1e-4 s^2``.
    """
    ub = UPPER_VARIANCE_SPACINGS * spacing**2
    lb = 1e-4 * spacing**2 if radius is None else float(radius) ** 2
    return (min(lb, ub), ub)


def obstacle_weight_matrices(means, obstacles, kappa: float, influence: float,
                             spacing: float = 1.0, power: float = RISK_WEIGHT_POWER,
                             normalise: bool = False, near_only: bool = RISK_WEIGHT_NEAR_ONLY
                             ) -> np.ndarray:
    """``A = kappa N_o sum_i lambda_i^2 n_i n_i^T`` of eq. (21a) for every mean, ``(G, 2, 2)``,
    with ``lambda_i = (s / d_i)^p / s`` (``normalise``: divided by their sum times s, so
    that the lambdas of a GC sum to 1 / s; ``near_only``: the power within one spacing only,
    ``lambda_i = min((s / d_i)^p, s / d_i) / s``, which is ``1 / d_i`` beyond it)."""
    mu = np.atleast_2d(np.asarray(means, dtype=float))
    if not obstacles or kappa == 0:
        return np.zeros((len(mu), 2, 2))
    sd, normal = signed_distances(mu, obstacles)  # (N_o, G), (N_o, G, 2)
    near = sd <= influence
    d = np.maximum(sd, 1e-9 * spacing)
    weight = (spacing / d) ** power
    if near_only:
        weight = np.minimum(weight, spacing / d)
    lam = np.where(near, weight / spacing, 0.0)
    if normalise:
        lam = lam / np.maximum(lam.sum(axis=0, keepdims=True) * spacing, 1e-300)
    n_obstacles = near.sum(axis=0)  # N_o of each GC: the obstacles that take part
    outer = np.einsum("lg,lgi,lgj->gij", lam**2, normal, normal)
    return kappa * n_obstacles[:, None, None] * outer


def _solve_eq21(a: np.ndarray, lb: float, ub: float, solver: str, tight: bool):
    """Eq. (21) for the GCs of ``a`` in one Drake program: ``(G, 2, 2)`` or None."""
    from pydrake.solvers import ClarabelSolver, MathematicalProgram, ScsSolver, SolverOptions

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
    if solver == "clarabel" and tight:
        # Tight gaps: the covariances are tested as KKT points of eq. (21) to 1e-5.
        for key in ("tol_gap_abs", "tol_gap_rel", "tol_feas"):
            options.SetOption(ClarabelSolver.id(), key, 1e-10)
    result = backend.Solve(prog, None, options)
    if not result.is_success():
        return None
    return np.array([result.GetSolution(s) for s in blocks]).reshape(len(a), 2, 2)


def risk_aware_covariances(weight_matrices: np.ndarray, lb: float, ub: float,
                           solver: str = "clarabel") -> np.ndarray:
    """Solve eq. (21) for every GC in one Drake program; returns ``(G, 2, 2)``.

    At gaps of 1e-10 Clarabel can stop with InsufficientProgress on the joint program of a
    whole map (seen on narrow_passages' 566 GCs with p = 1/16 and 1/4); then every GC's
    3-variable program is solved on its own, at the same tolerances and, if that fails too,
    at Clarabel's defaults (KKT points to about 1e-8).
    """
    a = np.asarray(weight_matrices, dtype=float)
    cov = _solve_eq21(a, lb, ub, solver, tight=True)
    if cov is None:
        parts = []
        for g in range(len(a)):
            one = _solve_eq21(a[g:g + 1], lb, ub, solver, tight=True)
            if one is None:
                one = _solve_eq21(a[g:g + 1], lb, ub, solver, tight=False)
            if one is None:
                raise SolverError(f"eq. (21) covariance program of GC {g} failed")
            parts.append(one)
        cov = np.concatenate(parts)
    cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    # Interior-point solutions sit within solver tolerance of the box; keep them in it.
    cov[:, 0, 0] = np.clip(cov[:, 0, 0], lb, ub)
    cov[:, 1, 1] = np.clip(cov[:, 1, 1], lb, ub)
    return cov


def _cache_dir() -> Path:
    return cache_root()


def _cache_key(bounds, obstacles, settings: tuple) -> str:
    """A digest of everything the GC set depends on: the map and every setting."""
    h = hashlib.sha256()
    h.update(repr((CACHE_VERSION, tuple(map(float, bounds)),
                   tuple(float(v) for v in settings))).encode())
    for obstacle in obstacles:
        h.update(np.ascontiguousarray(obstacle.vertices, dtype=float).tobytes())
        h.update(b"|")
    return h.hexdigest()[:32]


_MEMORY_CACHE: dict[str, GCSet] = {}


def build_gc_set(bounds, obstacles: tuple[Polygon, ...], *, spacing: float, kappa: float,
                 margin: float | None = None, influence: float | None = None,
                 power: float = RISK_WEIGHT_POWER, lb: float | None = None,
                 ub: float | None = None, normalise: bool = False,
                 near_only: bool = RISK_WEIGHT_NEAR_ONLY, cache: bool = True) -> GCSet:
    """The GC set C of a map (section V-B), cached in memory and on disk per map.

    Parameters
    ----------
    bounds : (xmin, xmax, ymin, ymax)
    obstacles : convex polygons (decompose non-convex obstacles first)
    spacing : grid spacing, metres
    kappa : weight of eq. (21); 0 gives circular GCs
    margin : GC means closer than this to an obstacle are removed (default spacing / 4;
        :func:`gc_set_for_scenario` passes the robot radius)
    influence : obstacles farther than this from a mean are left out of its eq. (21)
        (default ``INFLUENCE_SPACINGS`` spacings)
    power : ``p`` of ``lambda_i = (s / d_i)^p / s``
    lb, ub : bounds of (21c) on the variances (default :func:`covariance_bounds`)
    """
    margin = 0.25 * spacing if margin is None else float(margin)
    influence = INFLUENCE_SPACINGS * spacing if influence is None else float(influence)
    default_lb, default_ub = covariance_bounds(spacing)
    lb = default_lb if lb is None else float(lb)
    ub = default_ub if ub is None else float(ub)
    key = _cache_key(bounds, obstacles,
                     (spacing, kappa, margin, influence, power, lb, ub, normalise, near_only))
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
    a = obstacle_weight_matrices(means, list(obstacles), kappa, influence, spacing, power,
                                 normalise, near_only)
    covs = risk_aware_covariances(a, lb, ub) if len(means) else np.zeros((0, 2, 2))
    gcs = GCSet(means, covs, float(spacing), float(kappa), grid[~keep])
    if cache:
        _MEMORY_CACHE[key] = gcs
        _write_cache(path, gcs)
    return gcs


def _write_cache(path: Path, gcs: GCSet) -> None:
    """Write atomically (no temporary file is left behind, even on Ctrl-C); a cache that
    cannot be written is only a missed speed-up."""
    try:
        atomic_savez(path, means=gcs.means, covariances=gcs.covariances, spacing=gcs.spacing,
                     kappa=gcs.kappa, removed=gcs.removed)
    except OSError:
        pass


def gc_set_for_scenario(scenario, *, kappa: float | None = None, cache: bool = True) -> GCSet:
    """C for a :class:`~crover_opt.scenario.Scenario` (its planner settings by default).

    GC means must leave room for a robot (``clearance``, default the robot radius), the
    variances are bounded below by the robot radius squared (:func:`covariance_bounds`).
    """
    planner = scenario.planner
    radius = scenario.swarm.robot.radius
    lb, ub = covariance_bounds(planner.grid_spacing, radius)
    return build_gc_set(scenario.workspace.bounds, scenario.convex_obstacles,
                        spacing=planner.grid_spacing,
                        kappa=planner.kappa if kappa is None else kappa,
                        margin=planner.mean_clearance(radius),
                        power=planner.risk_weight_power,
                        lb=lb, ub=ub, cache=cache)

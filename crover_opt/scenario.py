"""Scenario and robot files: TOML into frozen, validated dataclasses (INTERFACE.md section 3).

Every check happens in :func:`load_scenario`, before any planning, and a failure raises
:class:`~crover_opt.errors.ScenarioError` whose message is ``FILE: FIELD: what is wrong``.
Defaults are the paper's (section VII).
"""

from __future__ import annotations

import difflib
import math
import os
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

import numpy as np

from .errors import GeometryError, ScenarioError
from .geometry import Polygon, union_signed_distance
from .gmm import WEIGHT_SUM_TOL, GaussianMixture

__all__ = [
    "MODELS_DIR",
    "DEFAULT_SCENARIO",
    "Workspace",
    "RobotSpec",
    "PlannerConfig",
    "ControllerConfig",
    "SwarmConfig",
    "Scenario",
    "load_scenario",
    "load_robot",
    "bundled_scenarios",
    "bundled_robots",
    "sample_start_positions",
]

def _models_dir() -> Path:
    """The bundled models: ``crover_opt/models`` as installed (package data), or the folder
    named by ``CROVER_MODELS_DIR``."""
    override = os.environ.get("CROVER_MODELS_DIR")
    if override:
        return Path(override)
    # An installed package (wheel or editable) is a folder on disk, so the resource is a
    # real path; ``as_file`` would only matter for a zipped import, which we do not ship.
    return Path(str(resources.files("crover_opt").joinpath("models")))


MODELS_DIR = _models_dir()
DEFAULT_SCENARIO = "scenario1"
# The DMPCs a scenario may choose for ``--controller auto`` ([controller] dmpc).
DMPC_SOLVERS = ("fast", "exact")

# Start positions keep this fraction of a radius of extra clearance, so that a run does not
# begin with robots touching each other or an obstacle.
START_CLEARANCE = 0.1
# Defaults from the map: the paper's 200 x 160 m map has a 10 m grid, 320 GC means.  A map
# without a grid_spacing gets the spacing that gives it as many (rounded down to 1, 2 or 5
# times a power of ten), but at least FOOTPRINTS_PER_SPACING robot radii.
PAPER_GRID_CELLS = 320
FOOTPRINTS_PER_SPACING = 4.0
# More grid cells than this make the macroscopic MPC very slow: refused.
MAX_GRID_CELLS = 20_000
# Seeds go to numpy's and scikit-learn's generators, which take them below 2^32.
MAX_SEED = 2**32 - 1
# The shortest control period (s) and the longest DMPC horizon (steps) a scenario may ask
# for: below and above them a macro step is millions of solves.
MIN_DT = 1e-3
MAX_CONTROL_HORIZON = 500
_REQUIRED = object()


# ------------------------------------------------------------------------- dataclasses

@dataclass(frozen=True)
class Workspace:
    """The rectangle ``[xmin, xmax] x [ymin, ymax]``, metres."""

    xmin: float
    xmax: float
    ymin: float
    ymax: float

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return (self.xmin, self.xmax, self.ymin, self.ymax)

    @property
    def size(self) -> tuple[float, float]:
        return (self.xmax - self.xmin, self.ymax - self.ymin)

    def contains(self, points, margin: float = 0.0) -> np.ndarray:
        """Whether each point lies inside the workspace shrunk by ``margin``."""
        p = np.atleast_2d(np.asarray(points, dtype=float))
        return ((p[:, 0] >= self.xmin + margin) & (p[:, 0] <= self.xmax - margin)
                & (p[:, 1] >= self.ymin + margin) & (p[:, 1] <= self.ymax - margin))


@dataclass(frozen=True)
class RobotSpec:
    """A robot type: kinematic model, footprint radius, speed limit and model parameters.

    ``params`` holds the model's other numbers (SI units, angles in radians), for example
    ``omega_max`` for differential drive or ``wheelbase`` for Ackermann.
    """

    name: str
    model: str
    radius: float
    v_max: float
    description: str = ""
    params: Mapping[str, float] = field(default_factory=lambda: MappingProxyType({}))
    source: str = "<inline>"


@dataclass(frozen=True)
class PlannerConfig:
    """Macroscopic planner settings (sections IV-A, V, VI); defaults from section VII."""

    alpha: float = 0.05            # CVaR tail probability (risk tolerance)
    epsilon: float = 0.0           # CVaR bound of (9i), metres of intrusion
    horizon: int = 2               # MPC horizon h
    lambda_stage: float = 1.0      # lambda_{k+p-1} of (9a)
    lambda_terminal: float = 3.0   # lambda_{k+h} of (9a)
    grid_spacing: float = 10.0     # distance between GC means, metres
    kappa: float = 5.0             # weight of the risk term in eq. (21); 0: circular GCs
    tau: float = 1e-3              # proximal weight of (28a); swept in docs/design-notes.md
    gamma: float = 1.0             # OptiGMM step size gamma^v
    eta: float = 1e-3              # OptiGMM stopping tolerance (Alg. 2)
    max_iterations: int = 50       # OptiGMM iteration cap
    density_bound: float = 1.0     # a uniform cap on every GC weight in (9h); 1: none
    # (9h): omega_j N_r <= the robot footprints that fit in GC j at this packing fraction
    # (macro.discretization.footprint_capacity); 0.9069 is the densest disc packing, 0 off.
    packing_fraction: float = 0.9069
    risk_weight_power: float = 0.125  # p of lambda_i = (s / d_i)^p / s in eq. (21)
    gc_clearance: float | None = None  # GC means nearer an obstacle are dropped; None: radius
    # eta of Alg. 1, relative to the plan's highest component peak density (see
    # macro.estimation.outlier_threshold): a robot below it is an outlier.
    outlier_threshold: float = 1e-3
    min_component_weight: float = 0.02  # lighter planned components fold into neighbours
    # At most this many components after EstGMM and per planned state (the lightest fold
    # into the nearest kept); None: no cap.  Off by default: with 8 (line 2's EM bound)
    # ddr_lab's exact run broke a_max once through the first-move filter's safety-first
    # speed jump, and the cap's gain at 10,000 robots is not measured against no cap
    # (docs/design-notes.md, "At most max_components components").
    max_components: int | None = None
    # Robots no component covers (stragglers) follow the cost-to-go whose moves into a GC
    # cost W2^2 (1 + (packing / straggler_congestion)^2), packing the robots' share of the
    # GC's cell (macro.transport.congested_cost_to_go); 0: Q itself (no crowd term).  0.13
    # is where the crowd's flow peaks (docs/fundamental_diagram.png), not tuned: of 0, 0.13
    # and 0.26 it arrived soonest at 1000 robots on both maps (results/straggler_congestion).
    straggler_congestion: float = 0.13
    transport_radius: float | None = None  # metres; None: derived from v_max and the step
    macro_step: float | None = None        # seconds of simulated time per macro step

    def mean_clearance(self, robot_radius: float) -> float:
        """How far GC means, and the transport graph's edges, keep from every obstacle:
        ``gc_clearance``, or the robot's radius when it is unset."""
        return robot_radius if self.gc_clearance is None else self.gc_clearance


@dataclass(frozen=True)
class ControllerConfig:
    """Microscopic controller settings (section IV-C)."""

    dt: float = 0.1      # controller time step, seconds
    horizon: int = 16    # DMPC horizon, steps
    position_noise: float = 0.0   # localisation error told to the controller (sigma, m)
    # The DMPC that ``--controller auto`` picks: "fast" (batched linearised QPs) or "exact"
    # (the nonlinear NLP of eq. (12) per robot, CasADi + Ipopt: the paper's lab runs).
    dmpc: str = "fast"


@dataclass(frozen=True)
class SwarmConfig:
    robots: int
    robot: RobotSpec
    seed: int
    max_time: float
    target: GaussianMixture
    reach_mahalanobis: float = 3.0
    initial: GaussianMixture | None = None
    positions: np.ndarray | None = None   # explicit start positions, (robots, 2)


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: map, swarm, planner and controller settings.

    ``start_positions`` are the robots' start positions ``(N, 2)``: given in the file or
    sampled from ``swarm.initial`` with ``swarm.seed`` (samples in obstacles, outside the
    workspace or overlapping another robot are redrawn).
    """

    name: str
    description: str
    path: Path | None
    workspace: Workspace
    obstacles: tuple[Polygon, ...]
    swarm: SwarmConfig
    planner: PlannerConfig
    controller: ControllerConfig
    start_positions: np.ndarray
    warnings: tuple[str, ...] = ()

    @property
    def n_robots(self) -> int:
        return self.swarm.robots

    @property
    def convex_obstacles(self) -> tuple[Polygon, ...]:
        """Every obstacle's convex pieces (the paper's footnote 1), flattened."""
        return tuple(piece for obstacle in self.obstacles for piece in obstacle.convex_pieces)


# ------------------------------------------------------------------------------ reader

class _Reader:
    """Typed access to a parsed TOML table with error messages naming file and field."""

    def __init__(self, file: str) -> None:
        self.file = file
        self.warnings: list[str] = []

    def fail(self, field_name: str, problem: str) -> ScenarioError:
        return ScenarioError(self.file, field_name, problem)

    def table(self, parent: Mapping, key: str, prefix: str, required: bool = False) -> dict:
        name = f"{prefix}{key}"
        if key not in parent:
            if required:
                raise self.fail(name, "missing required table")
            return {}
        value = parent[key]
        if not isinstance(value, dict):
            raise self.fail(name, f"must be a table, got {type(value).__name__}")
        return value

    def reject_unknown(self, table: Mapping, known, prefix: str) -> None:
        """Refuse a key or table the format does not have, naming the closest known one."""
        for key in table:
            if key not in known:
                value = table[key]
                kind = "table" if isinstance(value, dict) or (
                    isinstance(value, list) and value and all(isinstance(v, dict) for v in value)
                ) else "key"
                raise self.fail(f"{prefix}{key}", f"unknown {kind}{_suggestion(key, known)}")

    def number(self, table: Mapping, key: str, prefix: str, default: Any = _REQUIRED, *,
               integer: bool = False, minimum: float | None = None, maximum: float | None = None,
               strict_minimum: bool = False, strict_maximum: bool = False):
        name = f"{prefix}{key}"
        if key not in table:
            if default is _REQUIRED:
                raise self.fail(name, "missing required value")
            return default
        return self.check_number(table[key], name, integer=integer, minimum=minimum,
                                 maximum=maximum, strict_minimum=strict_minimum,
                                 strict_maximum=strict_maximum)

    def check_number(self, value: Any, name: str, *, integer: bool = False,
                     minimum: float | None = None, maximum: float | None = None,
                     strict_minimum: bool = False, strict_maximum: bool = False):
        kind = "an integer" if integer else "a number"
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(name, f"must be {kind}, got {value!r}")
        if integer and not isinstance(value, int):
            if not float(value).is_integer():
                raise self.fail(name, f"must be an integer, got {value!r}")
            value = int(value)
        if not math.isfinite(value):
            raise self.fail(name, f"must be finite, got {value!r}")
        if minimum is not None and (value < minimum or (strict_minimum and value == minimum)):
            op = ">" if strict_minimum else ">="
            raise self.fail(name, f"must be {op} {minimum}, got {value!r}")
        if maximum is not None and (value > maximum or (strict_maximum and value == maximum)):
            op = "<" if strict_maximum else "<="
            raise self.fail(name, f"must be {op} {maximum}, got {value!r}")
        return int(value) if integer else float(value)

    def string(self, table: Mapping, key: str, prefix: str, default: Any = _REQUIRED) -> str:
        name = f"{prefix}{key}"
        if key not in table:
            if default is _REQUIRED:
                raise self.fail(name, "missing required value")
            return default
        value = table[key]
        if not isinstance(value, str):
            raise self.fail(name, f"must be a string, got {value!r}")
        return value

    def array(self, value: Any, name: str, shape_tail: tuple[int, ...], what: str) -> np.ndarray:
        """A nested list of numbers whose trailing dimensions are ``shape_tail``."""
        def bad() -> ScenarioError:
            return self.fail(name, f"must be {what}, got {_short(value)}")

        def flatten(v, depth):
            if depth == 0:
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise self.fail(name, f"must contain only numbers, got {v!r}")
                return
            if not isinstance(v, list):
                raise bad()
            for item in v:
                flatten(item, depth - 1)

        flatten(value, len(shape_tail) + 1)
        try:
            arr = np.asarray(value, dtype=float)
        except ValueError as exc:
            raise bad() from exc
        if arr.ndim != len(shape_tail) + 1 or arr.shape[1:] != shape_tail:
            raise bad()
        if not np.all(np.isfinite(arr)):
            raise self.fail(name, "must contain only finite numbers")
        return arr


def _suggestion(key: str, known) -> str:
    """``; did you mean 'x'?`` for the closest known name, else the list of known names."""
    names = sorted(known)
    close = difflib.get_close_matches(key, names, n=1, cutoff=0.6)
    if close:
        return f"; did you mean {close[0]!r}?"
    return f" (known: {', '.join(names)})"


def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


# --------------------------------------------------------------------------- discovery

def bundled_scenarios() -> list[str]:
    """Names of the bundled scenario files (``crover_opt/models/scenarios``)."""
    return sorted(p.stem for p in (MODELS_DIR / "scenarios").glob("*.toml"))


def bundled_robots() -> list[str]:
    return sorted(p.stem for p in (MODELS_DIR / "robots").glob("*.toml"))


def _resolve_scenario(source: str | os.PathLike | None) -> Path:
    if source is None:
        source = DEFAULT_SCENARIO
    path = Path(source)
    if path.suffix == ".toml" or path.exists() or os.sep in str(source):
        if path.is_dir():
            raise ScenarioError(str(source), "scenario", "is a folder, not a scenario file")
        if not path.is_file():
            raise ScenarioError(str(source), "scenario", "no such file")
        return path
    bundled = MODELS_DIR / "scenarios" / f"{source}.toml"
    if bundled.is_file():
        return bundled
    names = ", ".join(bundled_scenarios()) or "none"
    raise ScenarioError(str(source), "scenario",
                        f"not a file and not a bundled scenario (bundled: {names})")


def _read_toml(path: Path) -> dict:
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(str(path), "toml", f"invalid TOML syntax: {exc}") from exc
    except UnicodeDecodeError as exc:    # TOML is UTF-8 text
        raise ScenarioError(str(path), "toml", f"not UTF-8 text (byte {exc.start}: "
                            f"{exc.object[exc.start:exc.start + 1]!r})") from exc
    except OSError as exc:
        raise ScenarioError(str(path), "file", f"cannot be read: {exc.strerror}") from exc


# ------------------------------------------------------------------------------ robots

_ROBOT_KEYS = {"name", "model", "radius", "v_max", "description"}
# Numbers every model accepts besides those of its bundled file (micro.models).
_ROBOT_EXTRA_PARAMS = {"length", "width", "a_max", "substeps"}


def _parse_robot(data: Mapping, reader: _Reader, prefix: str, default_name: str,
                 source: str) -> RobotSpec:
    model = reader.string(data, "model", prefix)
    from .micro.models import MODEL_NAMES as ROBOT_MODELS

    if model not in ROBOT_MODELS:
        raise reader.fail(f"{prefix}model",
                          f"unknown kinematic model {model!r} (known: {', '.join(ROBOT_MODELS)})")
    radius = reader.number(data, "radius", prefix, minimum=0.0, strict_minimum=True)
    # Only model and radius are required (INTERFACE.md section 3): the speed limit and the
    # model parameters default to the bundled robot of the same model.
    defaults = _model_defaults(model)
    v_max = reader.number(data, "v_max", prefix, defaults.get("v_max", _REQUIRED), minimum=0.0,
                          strict_minimum=True)
    params = {k: v for k, v in defaults.items() if k not in _ROBOT_KEYS}
    known = _ROBOT_KEYS | set(params) | _ROBOT_EXTRA_PARAMS
    if defaults:     # a model without a bundled file takes any number
        reader.reject_unknown(data, known, prefix)
    for key, value in data.items():
        if key in _ROBOT_KEYS:
            continue
        # Every model parameter is a positive physical quantity (a bound, a length, a
        # mass); substeps counts the integration steps of one move.
        if key == "substeps":
            params[key] = reader.check_number(value, f"{prefix}{key}", integer=True,
                                              minimum=1)
        else:
            params[key] = reader.check_number(value, f"{prefix}{key}", minimum=0.0,
                                              strict_minimum=True)
    return RobotSpec(name=reader.string(data, "name", prefix, default_name), model=model,
                     radius=radius, v_max=v_max,
                     description=reader.string(data, "description", prefix, ""),
                     params=MappingProxyType(params), source=source)


def _model_defaults(model: str) -> dict:
    """The numbers of the bundled ``robots/MODEL.toml`` (empty if there is no such file)."""
    path = MODELS_DIR / "robots" / f"{model}.toml"
    if not path.is_file():
        return {}
    data = _read_toml(path)
    return {k: float(v) for k, v in data.items()
            if isinstance(v, (int, float)) and not isinstance(v, bool)}


def load_robot(name_or_path: str | os.PathLike) -> RobotSpec:
    """A robot file: a bundled name (``crover_opt/models/robots/NAME.toml``) or a path."""
    path = Path(name_or_path)
    if not path.is_file():
        path = MODELS_DIR / "robots" / f"{name_or_path}.toml"
    if not path.is_file():
        names = ", ".join(bundled_robots())
        raise ScenarioError(str(name_or_path), "robot", f"unknown robot (bundled: {names})")
    reader = _Reader(str(path))
    return _parse_robot(_read_toml(path), reader, "", path.stem, str(path))


# ---------------------------------------------------------------------------- mixtures

def _parse_mixture(table: Mapping, reader: _Reader, prefix: str) -> GaussianMixture:
    if "weights" not in table:
        raise reader.fail(f"{prefix}weights", "missing required value")
    weights = reader.array(table["weights"], f"{prefix}weights", (), "a list of numbers")
    if weights.ndim != 1 or len(weights) == 0:
        raise reader.fail(f"{prefix}weights", "must be a non-empty list of numbers")
    if np.any(weights < 0):
        raise reader.fail(f"{prefix}weights", f"must be non-negative, got {weights.tolist()}")
    if abs(weights.sum() - 1.0) > WEIGHT_SUM_TOL:
        raise reader.fail(f"{prefix}weights",
                          f"must sum to 1 (tolerance {WEIGHT_SUM_TOL:g}), got sum(weights) = "
                          f"{weights.sum():.9g}")
    k = len(weights)
    if "means" not in table:
        raise reader.fail(f"{prefix}means", "missing required value")
    means = reader.array(table["means"], f"{prefix}means", (2,), "a list of [x, y] pairs")
    if len(means) != k:
        raise reader.fail(f"{prefix}means",
                          f"must have one [x, y] per weight ({k}), got {len(means)}")
    if "covariances" not in table:
        raise reader.fail(f"{prefix}covariances", "missing required value")
    raw = table["covariances"]
    is_single = (isinstance(raw, list) and len(raw) == 2 and all(
        isinstance(r, list) and len(r) == 2 and all(not isinstance(x, list) for x in r)
        for r in raw))
    if is_single:
        cov = reader.array([raw], f"{prefix}covariances", (2, 2), "a 2x2 matrix")
        cov = np.repeat(cov, k, axis=0)
    else:
        cov = reader.array(raw, f"{prefix}covariances", (2, 2),
                           "one 2x2 matrix or a list of 2x2 matrices")
        if len(cov) != k:
            raise reader.fail(f"{prefix}covariances",
                              f"must have one 2x2 matrix per weight ({k}), got {len(cov)}")
    for j, c in enumerate(cov):
        where = f"{prefix}covariances" + ("" if is_single else f"[{j}]")
        if abs(c[0, 1] - c[1, 0]) > 1e-9 * max(1.0, np.abs(c).max()):
            raise reader.fail(where, f"must be symmetric, got {c.tolist()}")
        if np.linalg.eigvalsh(c)[0] <= 0:
            raise reader.fail(where, f"must be positive definite, got {c.tolist()}")
    return GaussianMixture(weights, means, cov)


def _check_means_free(gmm: GaussianMixture, workspace: Workspace, obstacles, reader: _Reader,
                      prefix: str) -> None:
    inside_ws = workspace.contains(gmm.means)
    sd = union_signed_distance(gmm.means, obstacles)
    for j, mean in enumerate(gmm.means):
        if not inside_ws[j]:
            raise reader.fail(f"{prefix}means[{j}]",
                              f"{mean.tolist()} is outside the workspace {list(workspace.bounds)}")
        if sd[j] <= 0:
            raise reader.fail(f"{prefix}means[{j}]", f"{mean.tolist()} is inside an obstacle")


# --------------------------------------------------------------------------- obstacles

def _resolve_obstacles(obstacles: list[Polygon], workspace: Workspace, reader: _Reader
                       ) -> tuple[Polygon, ...]:
    """The obstacles as the planner needs them: inside the workspace and pairwise disjoint.

    An obstacle that crosses the workspace edge is clipped to the workspace (a warning says
    so); one wholly outside is refused.  Obstacles that overlap are replaced by their union
    (the signed distances of :mod:`crover_opt.geometry` assume disjoint polygons), and a hole
    that a union encloses is filled: no robot can reach it.  Obstacles that need neither
    come back unchanged, in file order.
    """
    import shapely
    from shapely.geometry import box

    if not obstacles:
        return ()
    ws = box(workspace.xmin, workspace.ymin, workspace.xmax, workspace.ymax)
    pieces: list[tuple[str, Polygon]] = []
    for i, obstacle in enumerate(obstacles):
        name = f"obstacles[{i}]"
        shape = obstacle.to_shapely()
        if ws.covers(shape):
            pieces.append((name, obstacle))
            continue
        inside = shape.intersection(ws)
        parts = _polygon_parts(inside)
        if not parts:
            raise reader.fail(f"{name}.vertices", "lies outside the workspace "
                              f"{list(workspace.bounds)}")
        reader.warnings.append(f"{reader.file}: {name}: crosses the workspace edge; clipped "
                               "to the workspace")
        pieces.extend((name, _from_shapely(p, reader, name)) for p in parts)

    shapes = [p.to_shapely() for _, p in pieces]
    tree = shapely.STRtree(shapes)
    # Groups of overlapping obstacles (connected components of "overlap with area").
    group = list(range(len(shapes)))

    def root(i: int) -> int:
        while group[i] != i:
            group[i] = group[group[i]]
            i = group[i]
        return i

    for i, shape in enumerate(shapes):
        for j in tree.query(shape, predicate="intersects"):
            j = int(j)
            if j > i and shape.intersection(shapes[j]).area > 1e-12 * max(shape.area, 1.0):
                group[root(j)] = root(i)
    members: dict[int, list[int]] = {}
    for i in range(len(shapes)):
        members.setdefault(root(i), []).append(i)
    out: list[Polygon] = []
    for first in sorted(members):
        ids = members[first]
        if len(ids) == 1:
            out.append(pieces[ids[0]][1])
            continue
        names = " and ".join(sorted({pieces[i][0] for i in ids}))
        union = shapely.unary_union([shapes[i] for i in ids])
        parts = _polygon_parts(union)
        if any(len(p.interiors) for p in parts):
            reader.warnings.append(f"{reader.file}: {names}: their union encloses a hole; "
                                   "filled (no robot can reach it)")
        out.extend(_from_shapely(p, reader, names) for p in parts)
    return tuple(out)


def _polygon_parts(geometry) -> list:
    """The polygons of a shapely geometry with area (points and lines dropped)."""
    parts = getattr(geometry, "geoms", [geometry])
    return [p for p in parts if p.geom_type == "Polygon" and p.area > 0] + [
        q for p in parts if p.geom_type in ("MultiPolygon", "GeometryCollection")
        for q in _polygon_parts(p)]


def _from_shapely(shape, reader: _Reader, name: str) -> Polygon:
    """A :class:`Polygon` of a shapely polygon's outline (holes filled)."""
    ring = shape.exterior.simplify(0.0)
    try:
        return Polygon.from_vertices(np.asarray(ring.coords)[:-1])
    except GeometryError as exc:
        raise reader.fail(name, f"its clipped or merged outline is not a valid polygon: {exc}"
                          ) from exc


# ------------------------------------------------------------------------ start places

def sample_start_positions(gmm: GaussianMixture, n: int, radius: float, workspace: Workspace,
                           obstacles, *, seed: int = 0, max_draws: int | None = None
                           ) -> np.ndarray | None:
    """Draw ``n`` non-overlapping robot positions from ``gmm`` (``None`` if impossible).

    A sample is redrawn when the robot's disc (radius plus ``START_CLEARANCE``) leaves the
    workspace, meets an obstacle or meets an accepted robot.  Overlap is checked with a grid
    hash of cell size ``2 r``; the draws are batched, so 1000 robots take milliseconds.
    """
    rng = np.random.default_rng(seed)
    clearance = radius * (1.0 + START_CLEARANCE)
    min_gap = 2.0 * clearance
    max_draws = max_draws if max_draws is not None else 200 * n + 10_000
    accepted: list[np.ndarray] = []
    grid: dict[tuple[int, int], list[int]] = {}
    draws = 0
    while len(accepted) < n and draws < max_draws:
        batch = min(max(2 * (n - len(accepted)), 64), max_draws - draws)
        cand = gmm.sample(batch, seed=rng)
        draws += batch
        ok = workspace.contains(cand, margin=clearance)
        if obstacles and np.any(ok):
            ok[ok] = union_signed_distance(cand[ok], obstacles) >= clearance
        for p in cand[ok]:
            cell = (int(math.floor(p[0] / min_gap)), int(math.floor(p[1] / min_gap)))
            clash = False
            for dx in (-1, 0, 1):
                for dy in (-1, 0, 1):
                    for idx in grid.get((cell[0] + dx, cell[1] + dy), ()):
                        if np.sum((accepted[idx] - p) ** 2) < min_gap**2:
                            clash = True
                            break
                    if clash:
                        break
                if clash:
                    break
            if clash:
                continue
            grid.setdefault(cell, []).append(len(accepted))
            accepted.append(p)
            if len(accepted) == n:
                break
    if len(accepted) < n:
        return None
    return np.array(accepted)


def _check_positions(positions: np.ndarray, radius: float, workspace: Workspace, obstacles,
                     reader: _Reader, name: str) -> None:
    inside = workspace.contains(positions, margin=radius)
    sd = union_signed_distance(positions, obstacles)
    for i, p in enumerate(positions):
        if not inside[i]:
            raise reader.fail(f"{name}[{i}]", f"robot at {p.tolist()} is not inside the "
                              f"workspace {list(workspace.bounds)} (radius {radius} m)")
        if sd[i] < radius:
            raise reader.fail(f"{name}[{i}]", f"robot at {p.tolist()} touches an obstacle "
                              f"(radius {radius} m)")
    from scipy.spatial import cKDTree

    pairs = cKDTree(positions).query_pairs(2.0 * radius)
    if pairs:
        i, j = sorted(min(pairs))
        raise reader.fail(f"{name}[{j}]", f"robot at {positions[j].tolist()} overlaps robot {i} "
                          f"at {positions[i].tolist()} (radius {radius} m)")


# ---------------------------------------------------------------------------- scenarios

_TOP_KEYS = {"name", "description", "workspace", "obstacles", "swarm", "planner", "controller"}
_SWARM_KEYS = {"robots", "robot", "seed", "max_time", "initial", "target"}
_PLANNER_INT_KEYS = {"horizon", "max_iterations", "max_components"}


def load_scenario(source: str | os.PathLike | Mapping[str, Any] | None = None, *,
                  robots: int | None = None, seed: int | None = None,
                  alpha: float | None = None, kappa: float | None = None) -> Scenario:
    """Read and validate a scenario (INTERFACE.md section 3).

    Parameters
    ----------
    source : str, path, mapping or None
        A bundled scenario's name (``crover scenarios`` lists them), a path to a ``.toml``
        file, or the parsed contents of one as a dict (robot files it names by path are then
        relative to the current folder).  None: the default scenario (scenario1).
    robots : int, optional
        Swarm size; overrides ``swarm.robots``.
    seed : int, optional
        Seed of the start positions and EM; overrides ``swarm.seed``.
    alpha : float, optional
        CVaR tail probability in (0, 1]; overrides ``planner.alpha``.
    kappa : float, optional
        Risk weight of eq. (21), >= 0; overrides ``planner.kappa``.

    The overrides are validated with the file, as ``crover run``'s flags are.

    Returns
    -------
    Scenario
        Frozen and validated, with the start positions drawn.

    Raises
    ------
    ScenarioError
        On the first problem found; its message is ``FILE: FIELD: what is wrong``.
    """
    if isinstance(source, Mapping):
        data = dict(source)
        path = None
        where = Path.cwd() / "<dict>"
        reader = _Reader("<dict>")
    else:
        path = where = _resolve_scenario(source)
        data = _read_toml(path)
        reader = _Reader(str(path))
    reader.reject_unknown(data, _TOP_KEYS, "")

    name = reader.string(data, "name", "", where.stem if path is not None else "scenario")
    if not name.strip() or name in (".", "..") or any(c in name for c in "/\\\0"):
        # The name becomes a folder's (results/runs/<name>-n<N>-<time>/).
        raise reader.fail("name", f"must be a plain name, without path separators, got "
                          f"{name!r}")
    description = reader.string(data, "description", "", "")

    # Workspace.
    ws_table = reader.table(data, "workspace", "", required=True)
    reader.reject_unknown(ws_table, {"bounds"}, "workspace.")
    if "bounds" not in ws_table:
        raise reader.fail("workspace.bounds", "missing required value")
    bounds = reader.array(ws_table["bounds"], "workspace.bounds", (), "[xmin, xmax, ymin, ymax]")
    if bounds.shape != (4,):
        raise reader.fail("workspace.bounds", f"must be [xmin, xmax, ymin, ymax], got "
                          f"{_short(ws_table['bounds'])}")
    if not (bounds[0] < bounds[1] and bounds[2] < bounds[3]):
        raise reader.fail("workspace.bounds",
                          f"needs xmin < xmax and ymin < ymax, got {bounds.tolist()}")
    workspace = Workspace(*map(float, bounds))

    # Obstacles.
    raw_obstacles = data.get("obstacles", [])
    if not isinstance(raw_obstacles, list):
        raise reader.fail("obstacles", "must be an array of tables ([[obstacles]])")
    obstacles = []
    for i, obs in enumerate(raw_obstacles):
        prefix = f"obstacles[{i}]."
        if not isinstance(obs, dict):
            raise reader.fail(f"obstacles[{i}]", "must be a table with 'vertices'")
        reader.reject_unknown(obs, {"vertices", "name"}, prefix)
        if "vertices" not in obs:
            raise reader.fail(f"{prefix}vertices", "missing required value")
        verts = reader.array(obs["vertices"], f"{prefix}vertices", (2,),
                             "a list of [x, y] vertices")
        try:
            obstacles.append(Polygon.from_vertices(verts))
        except GeometryError as exc:
            raise reader.fail(f"{prefix}vertices", str(exc)) from exc
    obstacles_t = _resolve_obstacles(obstacles, workspace, reader)

    # Swarm.
    swarm_t = reader.table(data, "swarm", "", required=True)
    reader.reject_unknown(swarm_t, _SWARM_KEYS, "swarm.")
    robot_value = swarm_t.get("robot", "differential_drive")
    if isinstance(robot_value, str):
        if robot_value.endswith(".toml"):
            robot_path = Path(robot_value)
            if not robot_path.is_absolute():
                robot_path = where.parent / robot_path
        else:
            robot_path = MODELS_DIR / "robots" / f"{robot_value}.toml"
        if not robot_path.is_file():
            names = ", ".join(bundled_robots())
            raise reader.fail("swarm.robot",
                              f"unknown robot {robot_value!r} (bundled: {names})")
        robot = load_robot(robot_path)
    elif isinstance(robot_value, dict):
        robot = _parse_robot(robot_value, reader, "swarm.robot.", "inline", reader.file)
    else:
        raise reader.fail("swarm.robot", f"must be a robot name or an inline table, got "
                          f"{_short(robot_value)}")

    # EM's and the samplers' generators take seeds below 2^32 (numpy's legacy seeding).
    seed_value = reader.number(swarm_t, "seed", "swarm.", 0, integer=True, minimum=0,
                               maximum=MAX_SEED)
    if seed is not None:
        seed_value = reader.check_number(seed, "swarm.seed (--seed)", integer=True, minimum=0,
                                         maximum=MAX_SEED)
    max_time = reader.number(swarm_t, "max_time", "swarm.", 600.0, minimum=0.0,
                             strict_minimum=True)

    target_t = reader.table(swarm_t, "target", "swarm.", required=True)
    reader.reject_unknown(target_t, {"weights", "means", "covariances", "reach_mahalanobis"},
                        "swarm.target.")
    target = _parse_mixture(target_t, reader, "swarm.target.")
    _check_means_free(target, workspace, obstacles_t, reader, "swarm.target.")
    reach = reader.number(target_t, "reach_mahalanobis", "swarm.target.", 3.0, minimum=0.0,
                          strict_minimum=True)

    initial_t = reader.table(swarm_t, "initial", "swarm.", required=True)
    reader.reject_unknown(initial_t, {"weights", "means", "covariances", "positions"},
                        "swarm.initial.")
    initial: GaussianMixture | None = None
    positions: np.ndarray | None = None
    if "positions" in initial_t:
        positions = reader.array(initial_t["positions"], "swarm.initial.positions", (2,),
                                 "a list of [x, y] positions")
        if len(positions) == 0:
            raise reader.fail("swarm.initial.positions", "must not be empty")
    if any(k in initial_t for k in ("weights", "means", "covariances")) or positions is None:
        initial = _parse_mixture(initial_t, reader, "swarm.initial.")
        _check_means_free(initial, workspace, obstacles_t, reader, "swarm.initial.")

    if positions is not None:
        n_robots = len(positions)
        file_robots = reader.number(swarm_t, "robots", "swarm.", n_robots, integer=True,
                                    minimum=1)
        if file_robots != n_robots:
            raise reader.fail("swarm.robots", f"is {file_robots} but swarm.initial.positions "
                              f"lists {n_robots} robots")
        if robots is not None and robots != n_robots:
            raise reader.fail("swarm.robots (--robots)", f"--robots {robots} conflicts with the "
                              f"{n_robots} explicit positions in swarm.initial.positions")
        _check_positions(positions, robot.radius, workspace, obstacles_t, reader,
                         "swarm.initial.positions")
    else:
        n_robots = reader.number(swarm_t, "robots", "swarm.", _REQUIRED, integer=True,
                                 minimum=1)
        if robots is not None:
            n_robots = reader.check_number(robots, "swarm.robots (--robots)", integer=True,
                                           minimum=1)

    # Planner and controller.
    planner_t = reader.table(data, "planner", "")
    known_planner = {f.name for f in PlannerConfig.__dataclass_fields__.values()}
    reader.reject_unknown(planner_t, known_planner, "planner.")
    planner_values: dict[str, Any] = {}
    for key in known_planner & planner_t.keys():
        planner_values[key] = reader.number(planner_t, key, "planner.",
                                            integer=key in _PLANNER_INT_KEYS)
    # Settings of a length scale default from the map and the robot, not from the paper's
    # 200 x 160 m map (the transport radius, the macro step and the APF settings follow the
    # grid spacing unless they are set).
    derived = set()
    if "grid_spacing" not in planner_values:
        planner_values["grid_spacing"] = default_grid_spacing(workspace, robot.radius)
        derived.add("grid_spacing")
    planner = PlannerConfig(**planner_values)
    if alpha is not None:
        planner = replace(planner, alpha=reader.check_number(alpha, "planner.alpha (--alpha)"))
    if kappa is not None:
        planner = replace(planner, kappa=reader.check_number(kappa, "planner.kappa (--kappa)"))
    flags = {name for name, value in (("alpha", alpha), ("kappa", kappa)) if value is not None}
    _validate_planner(planner, reader, flags)

    controller_t = reader.table(data, "controller", "")
    known_controller = {f.name for f in ControllerConfig.__dataclass_fields__.values()}
    reader.reject_unknown(controller_t, known_controller, "controller.")
    controller = ControllerConfig(
        dt=reader.number(controller_t, "dt", "controller.", 0.1, minimum=MIN_DT),
        horizon=reader.number(controller_t, "horizon", "controller.", 16, integer=True,
                              minimum=1, maximum=MAX_CONTROL_HORIZON),
        position_noise=reader.number(controller_t, "position_noise", "controller.", 0.0,
                                     minimum=0.0),
        dmpc=reader.string(controller_t, "dmpc", "controller.", "fast"),
    )
    if controller.dmpc not in DMPC_SOLVERS:
        raise reader.fail("controller.dmpc", f"must be one of {', '.join(DMPC_SOLVERS)}, got "
                          f"{controller.dmpc!r}")

    _check_planning_grid(planner, derived, robot, controller, workspace, obstacles_t,
                         target, initial, reader)

    swarm = SwarmConfig(robots=n_robots, robot=robot, seed=seed_value, max_time=max_time,
                        target=target, reach_mahalanobis=reach, initial=initial,
                        positions=positions)

    if positions is None:
        assert initial is not None
        robots_field = "swarm.robots" + (" (--robots)" if robots is not None else "")
        _check_swarm_area(n_robots, robot.radius, workspace, obstacles_t, reader, robots_field)
        start = sample_start_positions(initial, n_robots, robot.radius, workspace, obstacles_t,
                                       seed=seed_value)
        if start is None:
            raise reader.fail(robots_field, f"cannot place {n_robots} robots of radius "
                              f"{robot.radius} m without overlap in the initial area "
                              "(too many robots for the space the initial GMM covers)")
    else:
        start = positions.copy()
    start.setflags(write=False)
    if np.all(target.mahalanobis(start).min(axis=1) <= reach):
        # The run would end at its first step with nothing done.
        raise reader.fail("swarm.target.reach_mahalanobis",
                          f"every start position is already in the target area (within "
                          f"{reach:g} Mahalanobis units of a target component)")

    return Scenario(name=name, description=description, path=path, workspace=workspace,
                    obstacles=obstacles_t, swarm=swarm, planner=planner,
                    controller=controller, start_positions=start,
                    warnings=tuple(reader.warnings))


def default_grid_spacing(workspace: Workspace, radius: float) -> float:
    """The grid spacing a scenario gets when its file sets none, metres.

    As many grid cells as the paper's map has (``PAPER_GRID_CELLS``: 320 on 200 x 160 m at
    10 m), the spacing rounded down to 1, 2 or 5 times a power of ten, and at least
    ``FOOTPRINTS_PER_SPACING`` robot radii (a GC must hold a few robots).
    """
    width, height = workspace.size
    raw = math.sqrt(width * height / PAPER_GRID_CELLS)
    decade = 10.0 ** math.floor(math.log10(raw) + 1e-12)
    nice = max(m * decade for m in (1.0, 2.0, 5.0) if m * decade <= raw * (1 + 1e-12))
    return float(max(nice, FOOTPRINTS_PER_SPACING * radius))


def _check_planning_grid(planner: PlannerConfig, derived: set[str], robot: RobotSpec,
                         controller: ControllerConfig, workspace: Workspace, obstacles,
                         target: GaussianMixture, initial: GaussianMixture | None,
                         reader: _Reader) -> None:
    """Refuse, before any work, settings under which the macroscopic planner cannot work.

    The grid of GC means (macro.discretization: cell centres at ``grid_spacing``, means too
    near an obstacle dropped) must be neither empty nor huge, the GCs within the transport
    radius of each other (with a clear segment, as macro.transport links them) must connect
    the initial components to every target component, and a macro step must last at least
    one controller step.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    from .macro.discretization import grid_means
    from .macro.transport import macro_step_duration, segments_clear, transport_radius

    spacing = planner.grid_spacing
    grid_field = "planner.grid_spacing" + (
        f" (default from the map: {spacing:g} m)" if "grid_spacing" in derived else "")
    width, height = workspace.size
    cells = math.floor(width / spacing + 1e-9) * math.floor(height / spacing + 1e-9)
    if cells == 0:
        raise reader.fail(grid_field, f"{spacing:g} m is wider than the {width:g} x {height:g} "
                          "m workspace: the planning grid has no cell")
    if cells > MAX_GRID_CELLS:
        raise reader.fail(grid_field, f"{spacing:g} m makes {cells} grid cells on the "
                          f"{width:g} x {height:g} m workspace, more than {MAX_GRID_CELLS}; "
                          "use a larger spacing")
    radius = transport_radius(planner, robot)
    step = macro_step_duration(planner, robot)
    link_field = "planner.transport_radius" if planner.transport_radius is not None \
        else grid_field
    if step < controller.dt:
        which = "planner.macro_step" if planner.macro_step is not None else link_field
        raise reader.fail(which, f"a macro step of {step:g} s is shorter than one controller "
                          f"step (controller.dt = {controller.dt:g} s)")
    means = grid_means(workspace.bounds, spacing)
    clearance = planner.mean_clearance(robot.radius)
    convex = tuple(piece for o in obstacles for piece in o.convex_pieces)
    if convex:
        means = means[union_signed_distance(means, convex) >= clearance]
    where = f"(grid spacing {spacing:g} m, transport radius {radius:g} m)"
    if len(means) == 0:
        raise reader.fail(grid_field, f"no grid point of spacing {spacing:g} m lies in free "
                          "space: the planner has no Gaussian component; use a smaller spacing")
    tree = cKDTree(means)
    pairs = tree.query_pairs(radius, output_type="ndarray")
    if len(pairs):   # the graph's edges keep the GC means' clearance (build_transport_graph)
        pairs = pairs[segments_clear(means[pairs[:, 0]], means[pairs[:, 1]], convex,
                                     clearance=clearance)]
    n = len(means)
    adjacency = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, label = connected_components(adjacency, directed=False)

    def parts_reached(points, keep: float = 0.0) -> list[set[int]]:
        """The grid parts each point links to (GCs within the radius, else the nearest one
        in sight, segments keeping ``keep``), as macro.transport links the target (with
        the edges' clearance) and the swarm's components (without)."""
        out = []
        for p in np.atleast_2d(points):
            near = np.asarray(tree.query_ball_point(p, radius), dtype=int)
            if len(near):
                near = near[segments_clear(np.repeat(p[None], len(near), 0), means[near],
                                           convex, clearance=keep)]
            if not len(near):
                order = np.argsort(np.linalg.norm(means - p, axis=1))[:64]
                seen = segments_clear(np.repeat(p[None], len(order), 0), means[order], convex,
                                      clearance=keep)
                near = order[seen][:1]
            out.append({int(label[j]) for j in near})
        return out

    goal = None
    for j, parts in enumerate(parts_reached(target.means, clearance)):
        if not parts:
            raise reader.fail(link_field, f"swarm.target.means[{j}] sees no grid point of the "
                              f"planner in a straight line {where}")
        goal = parts if goal is None else goal & parts
    if not goal:
        raise reader.fail(link_field, "the target components lie in parts of the planning "
                          f"grid that do not connect {where}; use a smaller spacing")
    if initial is not None:
        for j, parts in enumerate(parts_reached(initial.means)):
            if not parts & goal:
                raise reader.fail(link_field, f"swarm.initial.means[{j}] is not connected to "
                                  f"the target on the planning grid {where}; use a smaller "
                                  "spacing or a larger transport radius")


def _check_swarm_area(n: int, radius: float, workspace: Workspace, obstacles, reader: _Reader,
                      name: str) -> None:
    """Refuse at once a swarm whose footprints (with the start clearance) cover more than the
    free area: disjoint discs in the free space cannot have a larger total area."""
    import shapely
    from shapely.geometry import box

    clearance = radius * (1.0 + START_CLEARANCE)
    needed = n * math.pi * clearance**2
    ws = box(workspace.xmin, workspace.ymin, workspace.xmax, workspace.ymax)
    blocked = shapely.unary_union([o.to_shapely() for o in obstacles]).area if obstacles else 0.0
    free = ws.area - blocked
    if needed > free:
        raise reader.fail(name, f"{n} robots of radius {radius:g} m cover {needed:.4g} m^2 "
                          f"(with {100 * START_CLEARANCE:g} % clearance), more than the "
                          f"{free:.4g} m^2 of free space in the workspace")


def _validate_planner(p: PlannerConfig, reader: _Reader, flags: set[str]) -> None:
    def check(name: str, ok: bool, rule: str) -> None:
        if not ok:
            label = f"planner.{name}" + (f" (--{name})" if name in flags else "")
            raise reader.fail(label, f"must be {rule}, got {getattr(p, name)!r}")

    check("alpha", 0.0 < p.alpha <= 1.0, "in (0, 1]")
    # Phi^-1(1 - alpha) of eq. (7) is infinite when 1 - alpha rounds to 1.
    check("alpha", 1.0 - p.alpha < 1.0, "large enough that 1 - alpha < 1 in floating point")
    check("horizon", p.horizon >= 1, ">= 1")
    check("lambda_stage", p.lambda_stage > 0, "> 0")
    check("lambda_terminal", p.lambda_terminal > 0, "> 0")
    check("grid_spacing", p.grid_spacing > 0, "> 0")
    check("kappa", p.kappa >= 0, ">= 0")
    check("tau", p.tau > 0, "> 0")
    check("gamma", 0.0 < p.gamma <= 1.0, "in (0, 1]")
    check("eta", p.eta > 0, "> 0")
    check("max_iterations", p.max_iterations >= 1, ">= 1")
    check("density_bound", 0.0 < p.density_bound <= 1.0, "in (0, 1]")
    check("outlier_threshold", 0 <= p.outlier_threshold < 1, "in [0, 1)")
    check("min_component_weight", 0 <= p.min_component_weight < 1, "in [0, 1)")
    if p.max_components is not None:
        check("max_components", p.max_components >= 1, ">= 1")
    check("packing_fraction", 0 <= p.packing_fraction <= 1, "in [0, 1]")
    check("straggler_congestion", 0 <= p.straggler_congestion <= 1, "in [0, 1]")
    check("risk_weight_power", p.risk_weight_power > 0, "> 0")
    if p.gc_clearance is not None:
        check("gc_clearance", p.gc_clearance >= 0, ">= 0")
    if p.transport_radius is not None:
        check("transport_radius", p.transport_radius > 0, "> 0")
    if p.macro_step is not None:
        check("macro_step", p.macro_step > 0, "> 0")

"""Sweeps: a grid of closed-loop runs executed on Dask (``crover sweep SWEEP.toml``).

A sweep file names the grid and, optionally, bounds per run and the local cluster::

    name = "table2"                        # optional, defaults to the file name
    [grid]                                 # every list optional but scenarios
    scenarios = ["scenario1", "maps/a.toml"] # bundled names or paths (relative to this file)
    robots = [25, 50]                      # omitted: the scenario's own
    methods = ["crover", "cc-adoc"]        # crover_opt.baselines.METHODS
    alpha = [0.05, 0.3]                    # omitted: the scenario's
    kappa = [5.0]                          # omitted: the scenario's
    seeds = [0, 1]                         # omitted: the scenario's
    controllers = ["fast", "exact"]        # omitted: "auto"
    position_noise = [0.0, 0.02]           # faults (metres; fractions in [0, 1)):
    stuck_fraction = [0.0]                 #   omitted: none
    solver_failure_rate = [0.0]
    fault_seeds = [12345]
    [run]
    max_time = 600.0                       # simulated seconds (omitted: the scenario's)
    max_wall_time = 1800.0                 # wall seconds per run (omitted: none)
    max_macro_steps = 40
    pictures = true                        # trajectories.png of every run
    [cluster]                              # a LocalCluster, unless --scheduler is given
    workers = 2
    threads_per_worker = 1

Every run goes to ``OUT/runs/<run id>/`` with the files of ``crover run`` (the run id names
the scenario and what differs from its file, e.g. ``scenario1-crover-n25-s1``; two scenario
files of one name are told apart by their folders, ``a-map-crover``); the worker writes
them (a remote cluster needs OUT on a file system it shares).  ``metrics.json`` is written
last, so a run folder with it is finished: a second invocation skips it (resumable).  A run
that raises is recorded in ``OUT/runs/<run id>/failed.json`` (and retried on the next
invocation); the others go on.  The table of every run, finished or failed, is
``OUT/table.csv`` and ``OUT/table.parquet``: the grid's parameters, ``status``, ``error`` and
every key of metrics.json (lists and dicts as JSON text), rewritten atomically as runs end.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import sys
import time
import tomllib
import warnings
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from .errors import InputError, ScenarioError
from .runspec import CONTROLLERS, FAULT_AXES, RunSpec, fault_problem

__all__ = ["RunSpec", "SweepRun", "SweepSpec", "load_sweep", "run_sweep", "run_one",
           "read_table", "check_scheduler", "TABLE_FIRST_COLUMNS"]

# Seconds between polls of the running futures (and of Ctrl-C).
POLL_SECONDS = 0.2
TABLE_FIRST_COLUMNS = ("run_id", "scenario", "method", "n_robots", "alpha", "kappa", "seed",
                       "status", "error")


@dataclass(frozen=True)
class SweepRun(RunSpec):
    """A run of a sweep: ``scenario_label`` replaces the scenario file's name at the start
    of the run id where two scenario files of the grid share a name."""

    scenario_label: str | None = None

    @property
    def run_id(self) -> str:
        rid = RunSpec.run_id.fget(self)
        if self.scenario_label is None:
            return rid
        return self.scenario_label + rid[len(Path(self.scenario).stem):]


def _scenario_paths(entries: list[str], sweep_file: Path) -> list[str]:
    """Bundled names as they are; a path (``.toml`` or with a folder) relative to the sweep
    file made absolute."""
    out = []
    for entry in entries:
        if entry.endswith(".toml") or "/" in entry:
            p = Path(entry).expanduser()
            out.append(str(p if p.is_absolute() else (sweep_file.parent / p).resolve()))
        else:
            out.append(entry)
    return out


def _scenario_labels(scenarios: list[str]) -> dict[str, str | None]:
    """Labels for scenario files whose names collide: the fewest trailing folder names that
    tell them apart (``a-map``, ``b-map``); None where the name alone is unique."""
    stems: dict[str, list[str]] = {}
    for sc in dict.fromkeys(scenarios):
        stems.setdefault(Path(sc).stem if sc.endswith(".toml") else sc, []).append(sc)
    labels: dict[str, str | None] = {sc: None for sc in scenarios}
    for group in stems.values():
        if len(group) < 2:
            continue
        for depth in range(1, 64):
            names = {sc: "-".join([*Path(sc).parent.parts[-depth:], Path(sc).stem])
                     for sc in group}
            if len(set(names.values())) == len(group) or depth > max(
                    len(Path(sc).parts) for sc in group):
                break
        labels.update(names)
    return labels


def check_scheduler(address: str, *, timeout: float = 5.0) -> None:
    """Refuse a Dask scheduler address that does not accept a connection within
    ``timeout`` seconds (raises :class:`~crover_opt.errors.InputError`).

    Only TCP-based addresses (``tcp://``, ``tls://`` or ``HOST:PORT``) are probed; other
    transports are left to the Dask client.
    """
    import socket
    from urllib.parse import urlsplit

    text = address if "://" in address else f"tcp://{address}"
    try:
        parts = urlsplit(text)
        host, port = parts.hostname, parts.port
    except ValueError:
        host = port = None
        parts = None
    if parts is not None and parts.scheme not in ("tcp", "tls"):
        return
    if not host or not port:
        raise InputError(f"{address}: --scheduler: not an address (tcp://HOST:PORT)")
    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except OSError as exc:
        reason = exc.strerror or str(exc) or type(exc).__name__
        raise InputError(f"{address}: --scheduler: no scheduler answers there within "
                         f"{timeout:g} s ({reason})") from None


@dataclass(frozen=True)
class SweepSpec:
    name: str
    runs: tuple[RunSpec, ...]
    workers: int = 2
    threads_per_worker: int = 1


def _fail(path, field, problem):
    return ScenarioError(str(path), field, problem)


def _choices(table, key, what, allowed, default, path) -> list[str]:
    """``grid.key``: a list of names out of ``allowed`` (default ``[default]``)."""
    names = _list(table, key, str, path) if key in table else [default]
    for name in names:
        if name not in allowed:
            raise _fail(path, f"grid.{key}", f"unknown {what} {name!r}; choose from "
                        f"{', '.join(allowed)}")
    return names


def _list(table, key, kind, path, allow_none=True):
    if key not in table:
        return [None] if allow_none else None
    values = table[key]
    if not isinstance(values, list) or not values:
        raise _fail(path, f"grid.{key}", "must be a non-empty list")
    out = []
    for v in values:
        if kind is float and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        if not isinstance(v, kind) or isinstance(v, bool):
            raise _fail(path, f"grid.{key}", f"must hold {kind.__name__} values, got {v!r}")
        out.append(v)
    return out


_GRID_KEYS = {"scenarios", "robots", "methods", "alpha", "kappa", "seeds", "controllers",
              "fault_seeds", *(name for name, _ in FAULT_AXES)}
_RUN_KEYS = {"max_time", "max_wall_time", "max_macro_steps", "pictures"}
_CLUSTER_KEYS = {"workers", "threads_per_worker"}


def _refuse_unknown(table: dict, known, prefix: str, path) -> None:
    """A key the sweep format does not have is refused, naming the closest known one."""
    from .scenario import _suggestion

    for key in table:
        if key not in known:
            raise _fail(path, f"{prefix}{key}", f"unknown key{_suggestion(key, known)}")


def load_sweep(path) -> SweepSpec:
    """Read and validate a sweep file; every scenario of the grid is loaded once to check it."""
    from .baselines import METHODS
    from .scenario import load_scenario

    path = Path(path)
    if not path.is_file():
        raise _fail(path, "file", "no such file")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise _fail(path, "toml", f"invalid TOML: {exc}") from None
    _refuse_unknown(data, {"name", "grid", "run", "cluster"}, "", path)
    grid = data.get("grid")
    if not isinstance(grid, dict):
        raise _fail(path, "grid", "missing [grid] table")
    _refuse_unknown(grid, _GRID_KEYS, "grid.", path)
    scenarios = _list(grid, "scenarios", str, path, allow_none=False)
    if scenarios is None:
        raise _fail(path, "grid.scenarios", "missing required value")
    scenarios = _scenario_paths(scenarios, path)
    labels = _scenario_labels(scenarios)
    robots = _list(grid, "robots", int, path)
    methods = _choices(grid, "methods", "method", METHODS, "crover", path)
    alphas = _list(grid, "alpha", float, path)
    kappas = _list(grid, "kappa", float, path)
    seeds = _list(grid, "seeds", int, path)
    controllers = _choices(grid, "controllers", "controller", CONTROLLERS, "auto", path)
    faults = []
    for key, _ in FAULT_AXES:
        values = _list(grid, key, float, path) if key in grid else [0.0]
        for v in values:
            problem = fault_problem(key, v)
            if problem:
                raise _fail(path, f"grid.{key}", problem)
        faults.append(values)
    fault_seeds = _list(grid, "fault_seeds", int, path) if "fault_seeds" in grid else [12345]
    run = data.get("run", {})
    cluster = data.get("cluster", {})
    for table, known, prefix in ((run, _RUN_KEYS, "run."), (cluster, _CLUSTER_KEYS, "cluster.")):
        if not isinstance(table, dict):
            raise _fail(path, prefix.rstrip("."), "must be a table")
        _refuse_unknown(table, known, prefix, path)
    bounds = {}
    for key, kind in (("max_time", float), ("max_wall_time", float), ("max_macro_steps", int)):
        if key in run:
            value = run[key]
            if not isinstance(value, (int, float)) or isinstance(value, bool) or value <= 0:
                raise _fail(path, f"run.{key}", f"must be a positive number, got {value!r}")
            bounds[key] = kind(value)
    picture = bool(run.get("pictures", True))
    for name in scenarios:          # refuse a bad grid before any work starts
        for n, a, k, s in itertools.product(robots, alphas, kappas, seeds):
            load_scenario(name, robots=n, alpha=a, kappa=k, seed=s)
    runs = tuple(SweepRun(scenario=sc, method=m, robots=n, alpha=a, kappa=k, seed=s,
                          controller=c, position_noise=pn, stuck_fraction=sf,
                          solver_failure_rate=fr, fault_seed=fs, picture=picture,
                          scenario_label=labels[sc], **bounds)
                 for sc, m, n, a, k, s, c, pn, sf, fr, fs in itertools.product(
                     scenarios, methods, robots, alphas, kappas, seeds, controllers, *faults,
                     fault_seeds))
    workers = int(cluster.get("workers", 2))
    threads = int(cluster.get("threads_per_worker", 1))
    if workers < 1 or threads < 1:
        raise _fail(path, "cluster", "workers and threads_per_worker must be >= 1")
    return SweepSpec(name=str(data.get("name", path.stem)), runs=runs, workers=workers,
                     threads_per_worker=threads)


def run_one(spec: RunSpec, out_dir: str) -> dict:
    """Run ``spec`` into ``out_dir`` (on a Dask worker); returns its table row.

    Never raises: a failure is written to ``failed.json`` and returned as a failed row.
    """
    import traceback

    from .sim.record import atomic_write_json

    out = Path(out_dir)
    row = _spec_row(spec)
    worker_threads()
    try:
        from .runspec import execute

        run = execute(spec, out)
        (out / "failed.json").unlink(missing_ok=True)
        return _row(spec, "done", "", run.metrics)
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # recorded, the sweep goes on
        message = f"{type(exc).__name__}: {exc}"
        atomic_write_json(out / "failed.json", {**row, "status": "failed", "error": message,
                                                "traceback": traceback.format_exc()})
        return {**row, "status": "failed", "error": message}


def worker_threads() -> int:
    """On a Dask worker, numba's parallel loops (the control step's batched QPs) limited to
    the worker's own threads; returns the number numba uses now.

    Dask sets OMP/MKL/OpenBLAS to one thread in its workers but not numba, which takes
    every core: two workers on two cores ran four busy threads, and the planning of one
    run waited for the other's control step.  scenario1 and scenario2 at 1000 robots side
    by side: t_p per macro step 0.263 and 0.217 s with numba's two threads each, 0.082 and
    0.074 s with one (alone: 0.071 and 0.072 s), the loops' t 182 and 220 s against 147
    and 194 s, the trajectories the same.  Outside a worker nothing changes.
    """
    import numba

    try:
        from distributed import get_worker

        threads = get_worker().state.nthreads
    except (ImportError, ValueError):
        return numba.get_num_threads()
    numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))
    return numba.get_num_threads()


def _spec_row(spec: RunSpec) -> dict:
    return {"run_id": spec.run_id, "scenario": spec.scenario, "method": spec.method,
            "n_robots": spec.robots, "alpha": spec.alpha, "kappa": spec.kappa,
            "seed": spec.seed, "status": "pending", "error": ""}


def _row(spec: RunSpec, status: str, error: str, metrics: dict) -> dict:
    row = _spec_row(spec)
    for key, value in metrics.items():
        row[key] = json.dumps(value) if isinstance(value, (list, dict)) else value
    row.update(run_id=spec.run_id, scenario=spec.scenario, status=status, error=error)
    return row


def finished_row(spec: RunSpec, run_dir: Path) -> dict | None:
    """The row of a run already on disk (its metrics.json), or None."""
    path = run_dir / "metrics.json"
    if not path.is_file():
        return None
    try:
        metrics = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return _row(spec, "done", "", metrics)


def _columns(rows: list[dict]) -> list[str]:
    cols = list(TABLE_FIRST_COLUMNS)
    for row in rows:
        cols.extend(k for k in row if k not in cols)
    return cols


def write_table(rows: list[dict], out: Path) -> None:
    """``table.csv`` and ``table.parquet`` of ``rows`` (atomically)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from .sim.record import atomic_write_bytes, atomic_write_text

    rows = sorted(rows, key=lambda r: r["run_id"])
    cols = _columns(rows)
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=cols, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({c: ("" if row.get(c) is None else row.get(c)) for c in cols})
    atomic_write_text(out / "table.csv", text.getvalue())
    columns = {c: _column([row.get(c) for row in rows]) for c in cols}
    buffer = pa.BufferOutputStream()
    pq.write_table(pa.table(columns), buffer)
    atomic_write_bytes(out / "table.parquet", buffer.getvalue().to_pybytes())


def _column(values: list) -> list:
    """One Parquet column: numbers as float (int if all are), bools, else text."""
    kinds = {type(v) for v in values if v is not None}
    if kinds and kinds <= {int, float}:
        return values if kinds == {int} else [None if v is None else float(v) for v in values]
    if kinds <= {bool} or kinds <= {str}:
        return values
    return [None if v is None else str(v) for v in values]


def read_table(out) -> list[dict]:
    """The rows of ``OUT/table.parquet`` as dicts."""
    import pyarrow.parquet as pq

    return pq.read_table(Path(out) / "table.parquet").to_pylist()


def run_sweep(sweep: SweepSpec, out, *, scheduler: str | None = None, progress: bool = True,
              client=None, run_missing: bool = True) -> list[dict]:
    """Run every run of ``sweep`` not yet finished in ``out``; returns all the rows.

    ``client``: an existing ``dask.distributed.Client``; otherwise one is made for
    ``scheduler`` (an address) or for a LocalCluster of ``sweep.workers`` processes.
    ``run_missing`` False: run nothing, only gather the table of what is on disk.
    """
    from .sim.record import atomic_write_json

    out = Path(out)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "sweep.json", {
        "name": sweep.name, "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "runs": [asdict(r) | {"run_id": r.run_id} for r in sweep.runs]})
    rows: dict[str, dict] = {}
    todo = []
    for spec in sweep.runs:
        row = finished_row(spec, out / "runs" / spec.run_id)
        if row is not None:
            rows[spec.run_id] = row
        else:
            todo.append(spec)
    if todo and run_missing:
        compile_exact_dmpcs(todo)
        own = client is None
        cluster = None
        if own:
            from dask.distributed import Client, LocalCluster

            if scheduler:
                client = Client(scheduler)
            else:
                cluster = LocalCluster(n_workers=min(sweep.workers, len(todo)),
                                       threads_per_worker=sweep.threads_per_worker,
                                       processes=True, dashboard_address=":0")
                client = Client(cluster)
        try:
            _execute(client, todo, out, rows, progress)
        finally:
            if own:
                client.close()
                if cluster is not None:
                    cluster.close()
            # After an interrupt a worker may have finished a run while shutting down
            # (a running task is not stopped by cancelling it): table what is on disk.
            # (With an external scheduler a cancelled run may still finish later; the
            # next invocation finds it.)
            for spec in todo:
                if rows.get(spec.run_id, {}).get("status") != "done":
                    row = finished_row(spec, out / "runs" / spec.run_id)
                    if row is not None:
                        rows[spec.run_id] = row
            write_table(list(rows.values()), out)
    else:
        write_table(list(rows.values()), out)
    return [rows[s.run_id] for s in sweep.runs if s.run_id in rows]


def compile_exact_dmpcs(specs) -> int:
    """Compile (or find on disk) the exact DMPC of every run of ``specs`` that uses it,
    before the workers start: otherwise the first lab run of each model compiles it inside
    its set-up (about 2 min for the quadrotor, crover_opt/micro/codegen.py) and its
    neighbour waits for it, both counted in their t.  Returns how many problems.

    A spec that does not load (a bad scenario) is left for its run to report.  A method
    with its own controller settings (PC's) may not use the library built for it.
    """
    from .micro.codegen import codegen_enabled
    from .micro.dmpc import ExactDMPC
    from .micro.models import model_for_robot

    seen: set = set()
    if not codegen_enabled():   # nothing to put on disk
        return 0
    # The swarm's size, seed, alpha and kappa do not change the robot or its DMPC: each
    # scenario's settings are loaded once, not once per run (174 in the reproduction).
    settings = dict.fromkeys(replace(spec, robots=None, seed=None, alpha=None, kappa=None)
                             for spec in specs)
    for spec in settings:
        try:
            scenario = spec.load_scenario()
        except (ScenarioError, OSError, ValueError):
            continue
        control = spec.loop_config(scenario).control
        if control.solver != "exact" or not control.dmpc.codegen:
            continue
        robot = scenario.swarm.robot
        key = (robot.model, robot.radius, robot.v_max, tuple(sorted(robot.params.items())),
               scenario.controller.dt, control.dmpc)
        if key in seen:
            continue
        seen.add(key)
        try:
            ExactDMPC(model_for_robot(scenario.swarm.robot, dt=scenario.controller.dt),
                      control.dmpc)
        except Exception as exc:   # noqa: BLE001  (the run itself will say what is wrong)
            warnings.warn(f"{spec.run_id}: its exact DMPC was not built before the sweep "
                          f"({exc}); the run builds it", stacklevel=2)
    return len(seen)


def _execute(client, todo, out: Path, rows: dict, progress: bool) -> None:
    """Submit ``todo`` and table each run as it ends.

    Ctrl-C (SIGINT) only sets a flag, which the loop checks between polls of the
    futures: a KeyboardInterrupt raised wherever the main thread happens to be (inside a
    Dask callback, say) could be swallowed there, and the sweep would go on or exit 0.
    """
    import signal
    import threading

    from tqdm import tqdm

    futures = {client.submit(run_one, spec, str(out / "runs" / spec.run_id), pure=False,
                             key=f"run-{spec.run_id}", priority=-i): spec
               for i, spec in enumerate(todo)}
    bar = tqdm(total=len(todo), desc="sweep", unit="run", file=sys.stderr,
               disable=not progress)
    interrupted = threading.Event()
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGINT, lambda *_: interrupted.set())
    try:
        pending = list(futures)
        while pending:
            if interrupted.is_set():
                raise KeyboardInterrupt
            done = [f for f in pending if f.done()]
            if not done:
                time.sleep(POLL_SECONDS)
                continue
            finished = {id(f) for f in done}
            pending = [f for f in pending if id(f) not in finished]
            for future in done:
                spec = futures[future]
                try:
                    row = future.result()
                except Exception as exc:  # the worker died: recorded like a failed run
                    row = {**_spec_row(spec), "status": "failed",
                           "error": f"{type(exc).__name__}: {exc}"}
                rows[spec.run_id] = row
                write_table(list(rows.values()), out)
                bar.update(1)
                bar.set_postfix_str(f"{spec.run_id}: {row['status']}")
    except KeyboardInterrupt:
        for future in futures:
            future.cancel()
        raise
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
        bar.close()

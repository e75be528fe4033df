"""The ``crover`` command line (INTERFACE.md section 2).

Exit statuses: 0 success; 1 internal error (and a command not implemented yet);
2 bad input, with a one-line ``error: ...`` on stderr and nothing written; 3 the run
finished but the task failed.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
from pathlib import Path
from typing import NoReturn

from . import __version__
from .errors import InputError

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_BAD_INPUT = 2
EXIT_TASK_FAILED = 3


class _UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    """argparse with the contract's one-line ``error: ...`` and exit status 2."""

    def error(self, message: str) -> NoReturn:
        raise _UsageError(f"{self.prog}: {message}")


def _number(kind: type, minimum: float | None = None, *, strict: bool = False):
    """An argparse ``type`` parsing ``kind`` (int or float) with an optional lower bound."""
    name = "an integer" if kind is int else "a number"

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {name}, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be a finite number, got {text}")
        if minimum is not None and (value < minimum or (strict and value == minimum)):
            raise argparse.ArgumentTypeError(f"must be {'>' if strict else '>='} {minimum}, "
                                             f"got {text}")
        return value

    return parse


_positive_int = _number(int, 1)
_nonnegative_int = _number(int, 0)
_positive_float = _number(float, 0.0, strict=True)
_float = _number(float)
# How long `crover sweep --scheduler` waits for the scheduler to answer.
_SCHEDULER_TIMEOUT_S = 5.0


def _method_choices() -> tuple[str, ...]:
    from .baselines import METHODS

    return METHODS


def _controller_choices() -> tuple[str, ...]:
    from .runspec import CONTROLLERS

    return CONTROLLERS


def _fault(name: str):
    """An argparse ``type`` for a fault setting (finite, >= 0, fractions below 1)."""
    def parse(text: str) -> float:
        from .runspec import fault_problem

        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
        problem = fault_problem(name, value)
        if problem:
            raise argparse.ArgumentTypeError(problem)
        return value

    return parse


def _add_scenario_flags(p: argparse.ArgumentParser) -> None:
    """SCENARIO and the flags that override its file (shared by run and crosscheck)."""
    p.add_argument("scenario", nargs="?", default=None, metavar="SCENARIO",
                   help="a bundled scenario's name (see `crover scenarios`) or a path to a "
                        ".toml file (default: scenario1)")
    p.add_argument("--robots", type=_positive_int, metavar="N",
                   help="swarm size, robots (default: the scenario's swarm.robots)")
    p.add_argument("--seed", type=_nonnegative_int, metavar="S",
                   help="seed of the start positions and of EM (default: the scenario's "
                        "swarm.seed, else 0)")
    p.add_argument("--alpha", type=_float, metavar="A",
                   help="CVaR tail probability (risk tolerance) in (0, 1] (default: the "
                        "scenario's planner.alpha, else 0.05)")
    p.add_argument("--kappa", type=_float, metavar="K",
                   help="weight of the risk term of the GCs, eq. (21), >= 0; 0 gives round "
                        "GCs (default: the scenario's planner.kappa, else 5)")


def _show_progress(args) -> bool:
    """A progress bar on stderr: with --progress, or when stderr is a terminal; never with
    --quiet."""
    return not args.quiet and (args.progress or sys.stderr.isatty())


def _add_progress_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--progress", action="store_true",
                   help="a progress bar even when stderr is not a terminal (default: only on "
                        "a terminal)")


_Formatter = argparse.RawDescriptionHelpFormatter


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="crover", description="C-ROVER: risk-aware swarm motion planning",
                     epilog="Exit status: 0 success; 1 internal error; 2 bad input (one "
                            "line 'error: FILE: FIELD: what is wrong', nothing written); 3 "
                            "the run finished but the task failed.")
    parser.add_argument("--version", action="version", version=f"crover {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    run = sub.add_parser("run", help="plan and simulate a scenario",
                         description="Plan and simulate a scenario in closed loop (the "
                         "paper's Alg. 3) and write trajectories.npz, metrics.json, "
                         "plan.json and trajectories.png.")
    _add_scenario_flags(run)
    run.add_argument("--method", default="crover", choices=_method_choices(),
                     help="crover (default), or a baseline: kappa0, fc, pc, tube, cc-adoc")
    run.add_argument("--controller", default="auto", choices=_controller_choices(),
                     help="the DMPC: exact (CasADi + Ipopt NLP of eq. 12), fast (batched "
                          "linearised QPs), auto (the scenario's default; default)")
    run.add_argument("--position-noise", type=_fault("position_noise"), default=0.0,
                     metavar="SIGMA", help="localisation noise, m (Gaussian per axis, on what "
                     "the controllers and EstGMM see; also told to the controller; default 0)")
    run.add_argument("--stuck-fraction", type=_fault("stuck_fraction"), default=0.0,
                     metavar="F", help="fraction of robots that never move, in [0, 1) "
                     "(default 0)")
    run.add_argument("--solver-failure-rate", type=_fault("solver_failure_rate"), default=0.0,
                     metavar="P", help="probability per robot and control step of an injected "
                     "solver failure, in [0, 1) (default 0)")
    run.add_argument("--fault-seed", type=_nonnegative_int, default=12345, metavar="S",
                     help="seed of the fault draws (default 12345)")
    run.add_argument("--out", type=Path, metavar="DIR",
                     help="folder of the run's files, created; checked writable before the "
                          "run (default: results/runs/<scenario>-n<N>-<UTC time>/)")
    run.add_argument("--force", action="store_true",
                     help="write into a non-empty --out DIR (default: refuse)")
    run.add_argument("--max-macro-steps", type=_positive_int, metavar="K",
                     help="stop after K macro steps, a partial run (default: no bound)")
    run.add_argument("--max-time", type=_positive_float, metavar="T",
                     help="simulated-time bound, s (default: the scenario's swarm.max_time, "
                          "else 600)")
    run.add_argument("--max-wall-time", type=_positive_float, metavar="T",
                     help="wall-clock bound, s; a partial run is written (default: no bound)")
    _add_progress_flags(run)

    cross = sub.add_parser("crosscheck", help="OptiGMM against Ipopt on the macroscopic MPC",
                           description="Solve the macroscopic MPC (P) at K swarm states of a "
                           "macro rollout with OptiGMM and with Ipopt from M starts, and "
                           "compare objectives and CVaR violations (exit 3 when Ipopt finds "
                           "no feasible start, OptiGMM's answer violates the exact CVaR, or "
                           "the relative gap exceeds 1 percent).")
    _add_scenario_flags(cross)
    cross.add_argument("--states", type=_positive_int, default=3, metavar="K",
                       help="swarm states compared, picked along the rollout "
                            "(default 3)")
    cross.add_argument("--starts", type=_positive_int, default=8, metavar="M",
                       help="Ipopt's starting points per state (default 8)")
    cross.add_argument("--json", action="store_true",
                       help="one JSON object per state on stdout (default: a line of text)")
    cross.add_argument("--dump", type=Path, metavar="DIR",
                       help="also write each state's problem and answer to DIR/state_<i>.npz "
                            "(default: none)")

    sub.add_parser("scenarios", help="list the bundled scenarios",
                   description="List the bundled scenarios: name, robots, summary.")

    repro = sub.add_parser("reproduce", help="regenerate the paper's tables and figures",
                           description="Run the paper's experiments (Tables II-V, Figs. 6-8, "
                           "OptiGMM against Ipopt) through the sweep (resumable) and write "
                           "tables with the paper's numbers beside ours, figures, and a "
                           "README with the claims checked.  Finished runs made by code that "
                           "has changed since (git diff of crover_opt/) are stale: flagged, "
                           "or run again with --rerun-stale.")
    repro.add_argument("--quick", action="store_true",
                       help="small swarms and few runs, minutes instead of hours (default: "
                            "the full profile)")
    repro.add_argument("--out", type=Path, default=Path("results"), metavar="DIR",
                       help="output folder, checked writable first (default: results)")
    repro.add_argument("--tables-only", action="store_true",
                       help="run nothing: tables and figures from the runs already in DIR "
                            "(default: run what is missing)")
    repro.add_argument("--only", action="append", metavar="PART",
                       choices=("table2", "table3", "fig7", "table4", "table5",
                                "convergence"),
                       help="run only this part of the grid (repeatable): table2, table3, "
                            "fig7, table4, table5, convergence; every table is still written "
                            "from the runs on disk (default: every part)")
    repro.add_argument("--max-robots", type=_positive_int, metavar="N",
                       help="run only the runs with at most N robots (default: any)")
    repro.add_argument("--rerun-stale", action="store_true",
                       help="move stale runs of the selected parts to DIR/sweep/stale/ and "
                            "run them again (default: keep them, flagged)")
    repro.add_argument("--list", action="store_true",
                       help="print the planned runs of the selection, marking the finished "
                            "and stale ones, and exit (default: run)")
    _add_progress_flags(repro)

    from .sweep import __doc__ as sweep_doc

    sweep = sub.add_parser("sweep", help="a grid of runs on Dask", formatter_class=_Formatter,
                           description=sweep_doc)
    sweep.add_argument("sweep_file", type=Path, metavar="SWEEP.toml",
                       help="the sweep file (format above); relative scenario paths in it "
                            "are relative to the file")
    sweep.add_argument("--scheduler", metavar="ADDRESS",
                       help="a running Dask scheduler, e.g. tcp://host:8786, checked "
                            f"reachable first ({_SCHEDULER_TIMEOUT_S:g} s) (default: a "
                            "LocalCluster of [cluster] workers)")
    sweep.add_argument("--out", type=Path, metavar="DIR",
                       help="output folder, checked writable first (default: "
                            "results/sweeps/<sweep name>)")
    _add_progress_flags(sweep)

    anim = sub.add_parser("animate", help="an animation of a finished run",
                          description="Animate a run folder of `crover run`: the robots and "
                          "the planned GMM ellipses of plan.json over time.  GIF (Pillow), "
                          "or MP4 when FILE ends in .mp4 and ffmpeg is installed.")
    anim.add_argument("run_dir", type=Path, metavar="RUN_DIR",
                      help="a folder written by `crover run` (trajectories.npz, plan.json, "
                           "metrics.json)")
    anim.add_argument("--out", type=Path, metavar="FILE",
                      help="the animation file, .gif or .mp4 (default: RUN_DIR/animation.gif)")
    anim.add_argument("--fps", type=_positive_int, default=10, metavar="F",
                      help="frames per second (default 10)")
    anim.add_argument("--max-frames", type=_positive_int, default=150, metavar="K",
                      help="at most K frames, the run's rows evenly subsampled (default 150)")
    anim.add_argument("--speed", type=_positive_float, metavar="X",
                      help="simulated seconds per second of animation (default: the whole "
                           "run in max-frames / fps s)")
    _add_progress_flags(anim)
    return parser


def _cmd_scenarios(_args) -> int:
    from .scenario import bundled_scenarios, load_scenario

    for name in bundled_scenarios():
        scenario = load_scenario(name)
        print(f"{name:<16} {scenario.n_robots:>5}  {scenario.description}")
    return EXIT_OK


def _check_out_dir(out: Path | None, force: bool, flag: str = "--out") -> None:
    """Refuse, before any work, an output folder that is not empty (unless ``force``) or
    cannot be written; nothing is left behind by the check."""
    if out is None:
        return
    if out.exists():
        if not out.is_dir():
            raise _UsageError(f"{out}: {flag}: exists and is not a directory")
        if any(out.iterdir()) and not force:
            raise _UsageError(f"{out}: {flag}: directory is not empty (use --force to write "
                              "into it)")
    _check_writable(out, flag)


def _check_writable(out: Path, flag: str) -> None:
    """Create ``out`` and a file in it, then remove what the probe made."""
    created = []
    parent = out
    while not parent.exists():
        created.append(parent)
        if parent.parent == parent:
            break
        parent = parent.parent
    if parent.exists() and not parent.is_dir():
        raise _UsageError(f"{out}: {flag}: {parent} is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=out, prefix=".crover-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise _UsageError(f"{out}: {flag}: cannot be written ({exc.strerror or exc})") from None
    finally:
        for folder in created:          # deepest first
            try:
                folder.rmdir()
            except OSError:
                pass


def _load(args):
    """The scenario named on the command line with its flag overrides; warnings to stderr."""
    from .scenario import load_scenario

    scenario = load_scenario(args.scenario, robots=args.robots, seed=args.seed,
                             alpha=args.alpha, kappa=args.kappa)
    for warning in scenario.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    return scenario


def _default_out(scenario) -> Path:
    from datetime import datetime, timezone

    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    out = Path("results") / "runs" / f"{scenario.name}-n{scenario.n_robots}-{stamp}"
    _check_writable(out, "--out (default)")     # before the run, not after it
    return out


def _cmd_run(args, argv) -> int:
    from .runspec import RunSpec, execute
    from .scenario import DEFAULT_SCENARIO

    spec = RunSpec(scenario=str(args.scenario or DEFAULT_SCENARIO), method=args.method,
                   robots=args.robots, alpha=args.alpha, kappa=args.kappa, seed=args.seed,
                   controller=args.controller, position_noise=args.position_noise,
                   stuck_fraction=args.stuck_fraction,
                   solver_failure_rate=args.solver_failure_rate, fault_seed=args.fault_seed,
                   max_time=args.max_time, max_wall_time=args.max_wall_time,
                   max_macro_steps=args.max_macro_steps)
    scenario = _load(args)
    _check_out_dir(args.out, args.force)
    out = args.out or _default_out(scenario)
    run = execute(spec, out, scenario=scenario, command=["crover", *argv],
                  progress=_show_progress(args))
    paths = run.files
    m = run.metrics
    dij = "n/a" if m["min_dij_m"] is None else f"{m['min_dij_m']:.3f} m"
    dio = "n/a" if m["min_dio_m"] is None else f"{m['min_dio_m']:.3f} m"
    exits = m.get("workspace_exits")
    edge = "" if not exits else f", {exits} robots left the workspace"
    print(f"{scenario.name} ({args.method}): {m['n_robots']} robots, {m['stopped']} after "
          f"{m['macro_steps']} macro steps / {m['sim_time_s']:.1f} s simulated, reached "
          f"{100 * m['reached_fraction']:.1f}%, min d_ij {dij}, min d_io {dio}{edge}, "
          f"t {m['t_s']:.1f} s (t_p {m['t_p_s']:.1f} s, t_c {m['t_c_s']:.1f} s), "
          f"solver failures {m['solver_failures']}")
    print(f"results: {out}/ (picture: {paths.get('trajectories.png', 'not drawn')})")
    return EXIT_OK if m["success"] else EXIT_TASK_FAILED


def _cmd_crosscheck(args) -> int:
    import json

    from tqdm import tqdm

    from .macro.crosscheck import GAP_TOLERANCE, crosscheck_step, pick_states
    from .macro.planner import macro_rollout

    scenario = _load(args)
    if args.dump is not None:
        _check_out_dir(args.dump, force=True, flag="--dump")
    steps = macro_rollout(scenario)
    picks = pick_states(steps, args.states)
    all_good = True
    progress = tqdm(picks, desc="crosscheck", unit="state", file=sys.stderr,
                    disable=not sys.stderr.isatty())
    for state, index in enumerate(progress):
        step = steps[index]
        body, ipopt = crosscheck_step(step, starts=args.starts, seed=scenario.swarm.seed + state)
        record = {"state": state, **body}
        gap, opt = record["relative_gap"], record["optigmm"]
        # Exit 3 when Ipopt finds no feasible start, OptiGMM's answer violates the exact
        # CVaR, or the gap exceeds 1 %.
        all_good &= (opt["max_cvar_violation"] == 0.0 and gap is not None
                     and gap <= GAP_TOLERANCE)
        if args.json:
            print(json.dumps(record), flush=True)
        else:
            gap_text = "n/a (Ipopt found no feasible point)" if gap is None else f"{gap:+.2e}"
            print(f"state {state} (macro step {index}): {record['n_flow_vars']} flows, "
                  f"{record['binding_cvar_rows']} binding CVaR rows, "
                  f"OptiGMM {opt['objective']:.6g} in {opt['iterations']} it / "
                  f"{opt['time_s']:.3f} s, Ipopt {record['ipopt']['objective']} "
                  f"({ipopt.feasible_starts}/{ipopt.starts} feasible, {ipopt.time_s:.1f} s), "
                  f"gap {gap_text}, max CVaR violation {opt['max_cvar_violation']:g}",
                  flush=True)
        if args.dump is not None:
            _dump_state(args.dump / f"state_{state}.npz", step, scenario)
    return EXIT_OK if all_good else EXIT_TASK_FAILED


def _dump_state(path: Path, step, scenario) -> None:
    """The GCs in play and OptiGMM's planned weights, for independent checkers."""
    import numpy as np

    from .sim.record import atomic_savez

    problem = step.problem
    in_play = np.unique(np.concatenate(problem.flows.layer_gcs))
    weights = np.zeros((problem.horizon, len(in_play)))
    for p, (ids, omega) in enumerate(zip(problem.flows.layer_gcs,
                                         step.result.planned_weights, strict=True)):
        weights[p, np.searchsorted(in_play, ids)] = omega
    vertices = [o.vertices for o in scenario.convex_obstacles]
    atomic_savez(path, gc_means=problem.gcs.means[in_play],
                 gc_covs=problem.gcs.covariances[in_play], planned_weights=weights,
                 alpha=problem.alpha, epsilon=problem.epsilon,
                 obstacle_vertices=np.concatenate(vertices) if vertices else np.zeros((0, 2)),
                 obstacle_sizes=np.array([len(v) for v in vertices], dtype=int),
                 source_weights=step.state.weights, source_means=step.state.means,
                 source_covs=step.state.covariances)


def _cmd_reproduce(args) -> int:
    from .reproduce import FULL, QUICK, planned_runs, reproduce, stale_runs

    profile = QUICK if args.quick else FULL
    only = tuple(dict.fromkeys(args.only)) if args.only else None
    if args.list:
        runs = planned_runs(profile, only, args.max_robots)
        stale = stale_runs(args.out, runs)
        done = {r.run_id for r in runs
                if (args.out / "sweep" / "runs" / r.run_id / "metrics.json").is_file()}
        for r in runs:
            mark = "stale" if r.run_id in stale else "done" if r.run_id in done else "todo"
            print(f"{mark:5s}  {r.run_id}" + (f"  ({stale[r.run_id]})" if r.run_id in stale
                                              else ""))
        print(f"{len(runs)} runs: {len(done)} finished ({len(stale)} stale), "
              f"{len(runs) - len(done)} to run")
        return EXIT_OK
    _check_writable(args.out, "--out")
    command = "crover reproduce" + (" --quick" if args.quick else "") + \
        (" --tables-only" if args.tables_only else "") + \
        "".join(f" --only {p}" for p in only or ()) + \
        (f" --max-robots {args.max_robots}" if args.max_robots else "") + \
        (" --rerun-stale" if args.rerun_stale else "") + \
        (f" --out {args.out}" if str(args.out) != "results" else "")
    written = reproduce(args.out, profile, command=command, run_missing=not args.tables_only,
                        only=only, max_robots=args.max_robots, rerun_stale=args.rerun_stale,
                        progress=_show_progress(args))
    claims = written["claims"]
    held = sum(c.verdict == "holds" for c in claims)
    print(f"reproduce ({profile.name}): tables and figures in {args.out}/; {held} of "
          f"{len(claims)} claims hold (README: {written['readme']})")
    return EXIT_OK


def _cmd_sweep(args) -> int:
    from .sweep import check_scheduler, load_sweep, run_sweep

    if not args.sweep_file.is_file():
        raise _UsageError(f"{args.sweep_file}: sweep: no such file")
    sweep = load_sweep(args.sweep_file)
    out = args.out or Path("results") / "sweeps" / sweep.name
    if out.exists() and not out.is_dir():
        raise _UsageError(f"{out}: --out: exists and is not a directory")
    _check_writable(out, "--out")        # a sweep resumes into its folder: may be non-empty
    if args.scheduler:
        check_scheduler(args.scheduler, timeout=_SCHEDULER_TIMEOUT_S)
    rows = run_sweep(sweep, out, scheduler=args.scheduler,
                     progress=_show_progress(args))
    failed = [r for r in rows if r["status"] != "done"]
    ok = sum(1 for r in rows if r["status"] == "done" and r.get("success"))
    print(f"sweep {sweep.name}: {len(rows)} runs, {ok} succeeded, "
          f"{len(rows) - ok - len(failed)} finished without success, {len(failed)} failed")
    for r in failed:
        print(f"  failed: {r['run_id']}: {r['error']}")
    print(f"table: {out / 'table.csv'} and {out / 'table.parquet'}")
    return EXIT_TASK_FAILED if failed else EXIT_OK


def _cmd_animate(args) -> int:
    from .animate import animate_run

    out = animate_run(args.run_dir, args.out, fps=args.fps, max_frames=args.max_frames,
                      speed=args.speed,
                      progress=_show_progress(args))
    print(f"animation: {out}")
    return EXIT_OK


_COMMANDS = {
    "animate": _cmd_animate,
    "crosscheck": _cmd_crosscheck,
    "scenarios": _cmd_scenarios,
    "reproduce": _cmd_reproduce,
    "sweep": _cmd_sweep,
}


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``crover`` console script; returns the exit status."""
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = parser.parse_args(argv)
        if args.command == "run":
            return _cmd_run(args, argv)
        return _COMMANDS[args.command](args)
    except _UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except InputError as exc:     # ScenarioError and the other checks made before the work
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except NotImplementedError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_INTERNAL
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:          # `crover scenarios | head`: the reader has gone
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())   # no second error when stdout is flushed
        return 128 + 13                         # as if killed by SIGPIPE, like other tools
    except Exception as exc:  # an internal error: say what happened in one line, status 1
        print(f"error: internal error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

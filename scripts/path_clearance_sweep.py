"""Sweep ``GuidanceConfig.path_clearance``: how far the robots' guided paths keep from walls.

For each path clearance (robot radii), scenario, kappa and seed this runs C-ROVER
(``--method crover``, or ``kappa0`` for kappa 0) through the whole closed loop and prints one
row per run and one per cell (mean over seeds): success, simulated time to arrive, the
median per-robot minimum obstacle clearance (Fig. 7's and Fig. 8's statistic: each robot's
smallest centre-to-surface distance less its radius over the whole run), how many robots
touch the controller's floor (within 1 mm of 0.012 m), the smallest clearance between two
robots, mean path length D until arrival, and the time per robot-step of control.

    .venv/bin/python scripts/path_clearance_sweep.py --scenario narrow_passages \
        --robots 250 --kappa 5 10 --clearance 0 1 2 3 --seeds 0 1 2 --workers 2 \
        [--json OUT.json] [--markdown OUT.md]

Runs go to a process pool of ``--workers``; each run writes nothing but its row
(``--json`` is rewritten after every run).  ``--from-json A.json B.json ... --markdown
OUT.md`` makes one table of earlier sweeps' rows.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

FLOOR = 0.012


def one_run(scenario: str, robots: int | None, kappa: float, seed: int, clearance: float,
            alpha: float | None = None) -> dict:
    from crover_opt.baselines import run_method
    from crover_opt.macro.guidance import GuidanceConfig
    from crover_opt.runspec import RunSpec
    from crover_opt.sim.metrics import obstacle_clearance_per_robot

    method = "kappa0" if kappa == 0 else "crover"
    spec = RunSpec(scenario, method=method, robots=robots, seed=seed, alpha=alpha,
                   kappa=None if kappa == 0 else kappa, picture=False)
    sc = spec.load_scenario()
    config = dataclasses.replace(spec.loop_config(sc),
                                 guidance=GuidanceConfig(path_clearance=clearance))
    run = run_method(sc, method, config)
    m = run.metrics
    per_robot = obstacle_clearance_per_robot(run.positions, run.radius, sc.obstacles)
    return {"scenario": scenario, "robots": int(m["n_robots"]), "kappa": kappa,
            "alpha": float(m["alpha"]), "seed": seed, "clearance": clearance,
            "success": bool(m["success"]), "sim_time_s": float(m["sim_time_s"]),
            "t_dest_s": m.get("t_dest_s"), "median_dio_m": float(np.median(per_robot)),
            "at_floor": int(np.sum(per_robot <= FLOOR + 1e-3)),
            "min_dio_m": float(m["min_dio_m"]), "min_dij_m": float(m["min_dij_m"]),
            "D_mean_m": m.get("D_mean_m"), "macro_steps": int(m["macro_steps"]),
            "t_c_per_robot_step_us": float(m["t_c_per_robot_step_us"])}


def _ignore_sigint() -> None:
    """Workers leave Ctrl-C to the parent (a run of the closed loop would otherwise stop
    early and come back as a partial run)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _mean(rows: list[dict], key: str) -> str:
    values = [r[key] for r in rows if r[key] is not None]
    if not values:
        return "—"
    return f"{np.mean(values):.3f} ± {np.std(values):.3f}" if len(values) > 1 \
        else f"{values[0]:.3f}"


def markdown(rows: list[dict], command: str, *, merged: bool = False) -> str:
    root = Path(__file__).resolve().parents[1]
    commit = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
                            capture_output=True, text=True, check=False).stdout.strip()
    dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--",
                            "crover_opt"], capture_output=True, text=True,
                           check=False).stdout.strip()
    made = (f"Rows merged by `{command}`; each sweep's own .md names the commit it ran at."
            if merged else f"Made by `{command}` at commit {commit or 'unknown'}"
            f"{' (run code edited)' if dirty else ''}.")
    lines = [made + " Mean ± standard deviation over seeds.", "",
             "| scenario | N_r | alpha | kappa | path clearance (radii) | ok / runs | t_dest (s) "
             "| median per-robot min d_io (m) | robots at the floor | min d_ij (m) "
             "| D until arrival (m) | t_c per robot-step (us) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    cells: dict = {}
    for r in rows:
        cells.setdefault((r["scenario"], r["robots"], r["alpha"], r["kappa"],
                          r["clearance"]), []).append(r)
    for key in sorted(cells):
        rs = cells[key]
        ok = [r for r in rs if r["success"]]
        lines.append(
            f"| {key[0]} | {key[1]} | {key[2]:g} | {key[3]:g} | {key[4]:g} | {len(ok)} / "
            f"{len(rs)} | {_mean(ok, 't_dest_s') if ok else '—'} | "
            f"{_mean(rs, 'median_dio_m')} | {_mean(rs, 'at_floor')} | "
            f"{min(r['min_dij_m'] for r in rs):.3f} | {_mean(ok, 'D_mean_m') if ok else '—'} | "
            f"{_mean(rs, 't_c_per_robot_step_us')} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    from tqdm import tqdm

    from crover_opt.atomic import atomic_write_json

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="narrow_passages")
    ap.add_argument("--robots", type=int, default=None)
    ap.add_argument("--alpha", type=float, nargs="+", default=[None])
    ap.add_argument("--kappa", type=float, nargs="+", default=[5.0, 10.0])
    ap.add_argument("--clearance", type=float, nargs="+", default=[0.0, 1.0, 2.0, 3.0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", help="write the rows here")
    ap.add_argument("--markdown", help="write the table here")
    ap.add_argument("--from-json", nargs="+", metavar="JSON",
                    help="run nothing: one table of the rows of these --json files")
    args = ap.parse_args(argv)
    if args.from_json:
        rows = [r for path in args.from_json for r in json.load(open(path))]
        text = markdown(rows, " ".join(["scripts/path_clearance_sweep.py", *sys.argv[1:]]),
                        merged=True)
        print(text)
        if args.markdown:
            with open(args.markdown, "w") as fh:
                fh.write(text)
        return
    jobs = [(args.scenario, args.robots, k, s, c, a) for c in args.clearance
            for k in args.kappa for a in args.alpha for s in args.seeds]
    rows = []
    pool = ProcessPoolExecutor(args.workers, initializer=_ignore_sigint)
    futures = [pool.submit(one_run, *job) for job in jobs]
    try:
        for future in tqdm(as_completed(futures), total=len(futures), unit="run"):
            rows.append(future.result())
            r = rows[-1]
            if args.json:   # after every run: an interrupted sweep keeps what it made
                atomic_write_json(args.json, rows)
            tqdm.write(f"{r['scenario']} alpha {r['alpha']:g} kappa {r['kappa']:g} "
                       f"clearance {r['clearance']:g} seed {r['seed']}: ok {r['success']}"
                       f", t_dest {r['t_dest_s']}, median d_io {r['median_dio_m']:.3f}, "
                       f"{r['at_floor']} at the floor, min d_ij {r['min_dij_m']:.3f}")
    except KeyboardInterrupt:
        print("interrupted: the finished runs are kept", file=sys.stderr)
    finally:
        pool.shutdown(wait=False, cancel_futures=True)
    command = " ".join(["scripts/path_clearance_sweep.py", *sys.argv[1:]])
    if args.json:
        atomic_write_json(args.json, rows)
    text = markdown(rows, command)
    print(text)
    if args.markdown:
        with open(args.markdown, "w") as fh:
            fh.write(text)


if __name__ == "__main__":
    main()

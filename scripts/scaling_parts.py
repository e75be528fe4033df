"""Every part of a run that grows with N_r, measured at several swarm sizes (issue 16).

For each size it times, in a fresh process each (so that peak memory is the run's own):

* set-up: start placement (``load_scenario``) and the first EM (``initial_gmm``);
* one full ``crover run`` (or ``--max-macro-steps K``), read back from its metrics.json:
  t_p per macro step and its EM/EstGMM part, t_c per robot-step split by the controller's
  parts (``control_time_shares``), peak memory, simulated time;
* the files after the run (metrics, ``trajectories.npz``, the picture): the ``crover run``
  process's wall time less the loop's ``t_s``.

Usage (on an idle machine; nothing else running)::

    .venv/bin/python scripts/scaling_parts.py --scenario scenario1 --robots 1000 3000 10000 \\
        --out /tmp/scaling > docs/scaling_parts.md

A size's finished run in ``OUT/n<N>/`` is read, not run again (delete it to re-measure).
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

PARTS = ("dmpc", "apf", "filter", "orca", "polytopes", "neighbours")

SETUP = """
import json, sys, time
import sklearn.mixture  # noqa: F401  (import time is not the EM's)
from crover_opt import load_scenario
from crover_opt.macro.estimation import initial_gmm
t0 = time.perf_counter()
sc = load_scenario(sys.argv[1], robots=int(sys.argv[2]))
t1 = time.perf_counter()
initial_gmm(sc.start_positions, seed=sc.swarm.seed or 0, min_variance=sc.swarm.robot.radius ** 2)
t2 = time.perf_counter()
print(json.dumps({"placement_s": t1 - t0, "em_s": t2 - t1}))
"""


def _run_forwarding_interrupts(cmd: list[str], log, env: dict | None,
                               cwd: Path | None) -> int:
    """Run ``crover run`` and return its exit status; Ctrl-C (or SIGINT to this script) is
    passed on to it once per signal, so that the first one stops the run and lets it write
    its partial files (``sim/loop.py``), as a Ctrl-C of ``crover run`` itself does.

    ``subprocess.run`` would SIGKILL the child on a KeyboardInterrupt and lose the run;
    the child runs in its own session, so that a terminal's Ctrl-C reaches it once, from
    here, and not twice (a second signal aborts the run before its files are written)."""
    child = subprocess.Popen(cmd, stdout=log, env=env, cwd=cwd, start_new_session=True)
    while True:
        try:
            return child.wait()
        except KeyboardInterrupt:
            child.send_signal(signal.SIGINT)


def measure(scenario: str, robots: int, out: Path, macro_steps: int | None,
            max_wall_time: float | None = None, *, env: dict | None = None,
            cwd: Path | None = None, max_time: float | None = None) -> dict:
    """One size's set-up and run, each in a fresh process (``env``, ``cwd``: theirs; e.g.
    ``PYTHONPATH`` of another checkout and a folder outside this one, as
    ``scripts/tc_by_run_code.py`` does)."""
    folder = out / f"n{robots}"
    out.mkdir(parents=True, exist_ok=True)
    setup = json.loads(subprocess.run([sys.executable, "-c", SETUP, scenario, str(robots)],
                                      capture_output=True, text=True, check=True,
                                      env=env, cwd=cwd).stdout)
    wall = None
    if not (folder / "metrics.json").exists():
        cmd = [sys.executable, "-m", "crover_opt.cli", "run", scenario, "--robots", str(robots),
               "--out", str(folder), "--force", "--progress"]
        if macro_steps:
            cmd += ["--max-macro-steps", str(macro_steps)]
        if max_wall_time:
            cmd += ["--max-wall-time", str(max_wall_time)]
        if max_time:
            cmd += ["--max-time", str(max_time)]
        t0 = time.perf_counter()
        with open(out / f"n{robots}.log", "w") as log:   # the table alone on stdout
            code = _run_forwarding_interrupts(cmd, log, env, cwd)
        if code not in (0, 3):     # 3: finished, not every robot arrived (or interrupted)
            raise RuntimeError(f"crover run failed ({code}): {' '.join(cmd)}")
        wall = time.perf_counter() - t0
        (folder / "wall.json").write_text(json.dumps({"wall_s": wall}))
    metrics = json.loads((folder / "metrics.json").read_text())
    wall = json.loads((folder / "wall.json").read_text())["wall_s"] \
        if (folder / "wall.json").exists() else float("nan")
    return {"robots": robots, **setup, "wall_s": wall, "metrics": metrics}


def table(rows: list[dict]) -> str:
    head = ["N_r", "stopped", "simulated (s)", "arrived", "wall (s)", "placement (s)", "EM (s)",
            "t_p per macro step (s)", "of it EM+EstGMM (s)", "t_c per robot-step (us)",
            *(f"{p} (us)" for p in PARTS), "files after the run (s)", "peak memory (MB)",
            "commit"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        m = r["metrics"]
        per = m["t_c_per_robot_step_us"]
        shares = m.get("control_time_shares", {})
        est = m["t_p_estimation_s"] / max(m["macro_steps"], 1)
        after = r["wall_s"] - m["t_s"]
        cells = [r["robots"], m["stopped"], f"{m['sim_time_s']:.1f}",
                 f"{100 * m['reached_fraction']:.1f} %",
                 f"{r['wall_s']:.0f}", f"{r['placement_s']:.2f}", f"{r['em_s']:.2f}",
                 f"{m['t_p_per_macro_step_s']:.3f}", f"{est:.3f}", f"{per:.1f}",
                 *(f"{per * shares.get(p, float('nan')):.1f}" for p in PARTS),
                 f"{after:.0f}", f"{m.get('peak_memory_mb', float('nan')):.0f}",
                 (m.get("git_commit") or "?")[:7] + ("+dirty" if m.get("git_dirty") else "")]
        lines.append("| " + " | ".join(str(c) for c in cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="scenario1")
    ap.add_argument("--robots", type=int, nargs="+", default=[1000, 3000, 10000])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--max-macro-steps", type=int, default=None)
    ap.add_argument("--max-wall-time", type=float, default=None,
                    help="wall seconds per run: a partial run is written and measured")
    ap.add_argument("--max-time", type=float, default=None,
                    help="simulated seconds per run (default: the scenario's bound)")
    args = ap.parse_args(argv)
    rows = []
    for n in args.robots:
        rows.append(measure(args.scenario, n, args.out, args.max_macro_steps,
                            args.max_wall_time, max_time=args.max_time))
        if rows[-1]["metrics"]["stopped"] == "interrupted":   # measured so far; no more sizes
            break
    print(f"{args.scenario}, one process per size (`scripts/scaling_parts.py`); the controller's"
          " parts are t_c per robot-step times `control_time_shares`.\n")
    print(table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

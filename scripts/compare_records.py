"""Compare re-made runs' compact records with those a git revision holds.

After a change that should move no answer (a refactoring, a compiled solver), the re-made
reproduction's records must agree with the old ones in everything but timings and
provenance::

    .venv/bin/python scripts/compare_records.py results/sweep --rev HEAD

For each finished run under ``DIR/runs`` whose ``metrics.json`` the revision also holds, it
compares metrics.json without its timing and provenance keys, and plan.json without its
timings (``bit_identity.untimed``), and prints the runs that differ with the
keys that differ.

With ``--values KEY ...`` it prints, per run, the old and new value of each metrics.json key
and, for the numeric ones, the range of the changes over the runs.

With ``--motion`` it compares instead the robots' motion: each re-made run's
``trajectories.npz`` against the one ``crover reproduce --rerun-stale`` moved aside
(``DIR/stale/<run>@<the old record's commit>/``), and prints which runs moved the same
(bit for bit) and, for the others, the first row at which they part.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from bit_identity import untimed  # scripts/ is on sys.path

# metrics.json keys that are wall-clock figures or provenance: they differ from make to make.
UNTIMED_SKIP = frozenset((
    "t_s", "t_p_s", "t_c_s", "t_p_per_macro_step_s", "t_p_estimation_s",
    "t_c_per_control_step_s", "t_c_per_robot_step_us", "dmpc_time_per_robot_ms", "t_setup_s",
    "peak_memory_mb", "control_time_shares", "version", "git_commit", "git_dirty", "command",
    "dmpc_compiled", "started_utc", "host"))


def _at_revision(rev: str, path: Path):
    done = subprocess.run(["git", "show", f"{rev}:{path.as_posix()}"], capture_output=True,
                          text=True)
    return json.loads(done.stdout) if done.returncode == 0 else None


def compare(sweep_dir: Path, rev: str) -> tuple[int, int, list[str]]:
    """Return (compared, identical, lines describing each difference)."""
    compared = identical = 0
    lines = []
    for run in sorted((sweep_dir / "runs").iterdir()):
        metrics_path = run / "metrics.json"
        if not metrics_path.is_file():
            continue
        old_metrics = _at_revision(rev, metrics_path)
        if old_metrics is None:
            continue
        new_metrics = json.loads(metrics_path.read_text())
        compared += 1
        keys = sorted((set(old_metrics) | set(new_metrics)) - UNTIMED_SKIP)
        differ = [k for k in keys if old_metrics.get(k) != new_metrics.get(k)]
        old_plan = _at_revision(rev, run / "plan.json")
        if old_plan is not None and (run / "plan.json").is_file():
            new_plan = json.loads((run / "plan.json").read_text())
            if untimed(old_plan) != untimed(new_plan):
                differ.append("plan.json")
        if differ:
            lines.append(f"{run.name}: " + ", ".join(differ))
        else:
            identical += 1
    return compared, identical, lines


def compare_motion(sweep_dir: Path, rev: str) -> tuple[int, int, list[str]]:
    """Return (compared, identical, lines): the runs whose motion equals the old one's."""
    import numpy as np

    compared = identical = 0
    lines = []
    for run in sorted((sweep_dir / "runs").iterdir()):
        old_metrics = _at_revision(rev, run / "metrics.json")
        new_path = run / "trajectories.npz"
        if old_metrics is None or not new_path.is_file() or not old_metrics.get("git_commit"):
            continue
        old_path = sweep_dir / "stale" / f"{run.name}@{old_metrics['git_commit'][:7]}" / \
            "trajectories.npz"
        if not old_path.is_file():
            continue
        with np.load(new_path) as new, np.load(old_path) as old:
            a, b = new["positions"], old["positions"]
        compared += 1
        rows = min(len(a), len(b))
        apart = np.flatnonzero(np.any(a[:rows] != b[:rows], axis=(1, 2)))
        if len(a) == len(b) and not len(apart):
            identical += 1
        else:
            first = int(apart[0]) if len(apart) else rows
            lines.append(f"{run.name}: parts at row {first} of {len(b)} (now {len(a)} rows)")
    return compared, identical, lines


def compare_values(sweep_dir: Path, rev: str, keys) -> list[str]:
    """Markdown rows ``run | old -> new ...`` and a last row with each numeric key's range
    of ``new - old`` over the runs (``flips`` for booleans: how many changed)."""
    lines, changes = [], {k: [] for k in keys}
    for run in sorted((sweep_dir / "runs").iterdir()):
        old = _at_revision(rev, run / "metrics.json")
        if old is None or not (run / "metrics.json").is_file():
            continue
        new = json.loads((run / "metrics.json").read_text())
        cells = []
        for k in keys:
            a, b = old.get(k), new.get(k)
            cells.append(f"{_short(a)} -> {_short(b)}")
            if isinstance(a, bool) or isinstance(b, bool):
                changes[k].append(a != b)
            elif isinstance(a, (int, float)) and isinstance(b, (int, float)):
                changes[k].append(b - a)
        lines.append(f"| {run.name} | " + " | ".join(cells) + " |")
    summary = []
    for d in changes.values():
        if d and all(isinstance(v, bool) for v in d):
            summary.append(f"{sum(d)} flips")
        elif d:
            summary.append(f"{min(d):+.3g} to {max(d):+.3g}")
        else:
            summary.append("")
    lines.append(f"| change over {len(lines)} runs | " + " | ".join(summary) + " |")
    return lines


def _short(v):
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sweep_dir", type=Path)
    parser.add_argument("--rev", default="HEAD", help="the revision holding the old records")
    parser.add_argument("--motion", action="store_true",
                        help="compare the trajectories with the stale runs' instead")
    parser.add_argument("--values", nargs="+", metavar="KEY",
                        help="print these metrics.json keys, old -> new, per run")
    args = parser.parse_args(argv)
    if args.values:
        print("| run | " + " | ".join(args.values) + " |")
        print("|---|" + "---|" * len(args.values))
        for line in compare_values(args.sweep_dir, args.rev, args.values):
            print(line)
        return 0
    if args.motion:
        compared, identical, lines = compare_motion(args.sweep_dir, args.rev)
    else:
        compared, identical, lines = compare(args.sweep_dir, args.rev)
    for line in lines:
        print(line)
    what = "the same motion" if args.motion else "identical but timings and provenance"
    print(f"{compared} runs compared, {identical} {what}, {compared - identical} differ")
    return 0 if compared == identical else 1


if __name__ == "__main__":
    sys.exit(main())

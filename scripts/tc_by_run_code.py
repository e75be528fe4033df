"""The control step's cost at 1000 robots (scenario1) by run code: is a slower run the
code's doing or the machine's?  Run alone on an idle machine::

    .venv/bin/python scripts/tc_by_run_code.py --out /tmp/tc --max-macro-steps 3 \\
        af0b143 861f77d ca01993

Each commit is checked out in a worktree beside the repository (``../wt_<commit>``, kept)
and run by this checkout's interpreter with ``PYTHONPATH`` set to it, from a folder outside
the repository (so that the worktree's ``crover_opt`` is the one imported).  Every
worktree's numba kernels are compiled first; then the commits run in turn, twice (the
first round also builds each worktree's GC cache, so compare the second).  Each run is
``scaling_parts.measure``; a table per round (``scaling_parts.table``, whose commit column
names the run code) goes to stdout.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from scaling_parts import measure, table

ROOT = Path(__file__).resolve().parents[1]
ROUNDS = 2


def worktree(commit: str) -> Path:
    """``../wt_<commit>``, added on first use."""
    path = ROOT.parent / f"wt_{commit}"
    if not path.is_dir():
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "-f", str(path), commit],
                       check=True, capture_output=True)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("commits", nargs="+")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--max-macro-steps", type=int, default=None)
    args = ap.parse_args(argv)
    out = args.out.resolve()
    outside = Path(tempfile.gettempdir())
    envs = {c: {**os.environ, "PYTHONPATH": str(worktree(c))} for c in args.commits}
    for commit, env in envs.items():
        subprocess.run([sys.executable, str(worktree(commit) / "scripts" / "compile_kernels.py")],
                       check=True, env=env, cwd=outside)
    for round_ in range(1, ROUNDS + 1):
        rows = [measure("scenario1", 1000, out / f"{commit}_r{round_}", args.max_macro_steps,
                        env=env, cwd=outside) for commit, env in envs.items()]
        print(f"round {round_} of {ROUNDS}:\n\n{table(rows)}\n", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Execute notebooks in place so that they carry their outputs (``make notebooks``).

    python scripts/execute_notebooks.py notebooks/*.ipynb [--small]

Each notebook runs top to bottom in a fresh ``python3`` kernel from its own folder, with
matplotlib's inline backend (figures become PNG outputs); cell timings are not recorded,
so a re-run changes only what the computation changes.  ``--small`` sets
``CROVER_NOTEBOOK_SIZE=small`` (what the test suite runs).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import nbformat
from nbclient import NotebookClient


def execute(path: Path, *, small: bool = False, timeout: int = 3600,
            allow_errors: bool = False) -> nbformat.NotebookNode:
    """Run the notebook at ``path`` and return it with its outputs (the file is untouched).

    A failing cell raises, unless ``allow_errors``: then its traceback is kept as the cell's
    output and the cells after it run too."""
    nb = nbformat.read(path, as_version=4)
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}   # inline figures
    env["CROVER_NOTEBOOK_SIZE"] = "small" if small else "full"
    # A cell's outputs (its figures) arrive on IOPub after the execute reply; nbclient's
    # default waits 4 s for them and then drops them with a warning, which a loaded machine
    # can exceed: wait up to a minute, and raise rather than keep a notebook without them.
    client = NotebookClient(nb, timeout=timeout, kernel_name="python3", record_timing=False,
                            allow_errors=allow_errors, iopub_timeout=60,
                            raise_on_iopub_timeout=True,
                            resources={"metadata": {"path": str(path.parent)}})
    client.execute(env=env)
    return nb


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("notebooks", nargs="+", type=Path)
    parser.add_argument("--small", action="store_true", help="CROVER_NOTEBOOK_SIZE=small")
    parser.add_argument("--allow-errors", action="store_true",
                        help="keep a failing cell's traceback as its output and go on")
    args = parser.parse_args(argv)
    for path in args.notebooks:
        print(f"executing {path} ...", file=sys.stderr, flush=True)
        nbformat.write(execute(path, small=args.small, allow_errors=args.allow_errors), path)
    return 0


if __name__ == "__main__":
    sys.exit(main())

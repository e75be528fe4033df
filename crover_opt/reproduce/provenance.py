"""Which code made a result, and whether the code as it stands would make the same.

A finished run is *stale* when the code that makes runs (``crover_opt/`` but this
``reproduce/`` package) changed after the commit that made it (``git diff --quiet <commit>
HEAD -- RUN_CODE`` fails), when it was made from
uncommitted changes (``git_dirty``), or when it names no commit at all.  Outside a git
checkout nothing can be told and nothing is called stale.
"""

from __future__ import annotations

import functools
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

from ..provenance import (
    RUN_CODE,
    VECTOR_FEATURES,
    blas_kernels,
    cpu_description,
    host,
    source_commit,
    source_dirty,
)

__all__ = ["staleness", "code_changed_since", "last_code_commit", "reproduction_meta",
           "cpu_description", "blas_kernels", "VECTOR_FEATURES"]

_ROOT = Path(__file__).resolve().parents[2]      # the checkout holding crover_opt/


def _git(*args: str) -> subprocess.CompletedProcess | None:
    try:
        return subprocess.run(["git", *args], capture_output=True, text=True, check=False,
                              cwd=_ROOT, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None


@functools.lru_cache(maxsize=None)
def code_changed_since(commit: str) -> bool | None:
    """Whether the code that makes a run (``crover_opt/`` but its ``reproduce/``,
    :data:`crover_opt.provenance.RUN_CODE`) differs between ``commit`` and HEAD (None: git
    cannot tell, e.g. an unknown commit)."""
    out = _git("diff", "--quiet", commit, "HEAD", "--", *RUN_CODE)
    if out is None or out.returncode not in (0, 1):
        return None
    return out.returncode == 1


def last_code_commit() -> str | None:
    """The last commit that changed a file under ``crover_opt/``: results made at it or any
    later commit come from the code as it stands at HEAD."""
    out = _git("log", "-1", "--format=%H", "--", *RUN_CODE)
    return out.stdout.strip() or None if out is not None and out.returncode == 0 else None


def staleness(metrics: dict, *, changed=code_changed_since) -> str | None:
    """Why a run (its metrics.json) is stale, or None when the code at HEAD made it.

    ``changed`` : ``commit -> bool | None`` (tests pass their own).
    """
    if source_commit() is None:
        return None                 # not a checkout: nothing to compare with
    commit = metrics.get("git_commit")
    if not commit:
        return "no commit recorded"
    if metrics.get("git_dirty"):
        return f"made from uncommitted changes on {commit[:7]}"
    moved = changed(commit)
    if moved is None:
        return f"commit {commit[:7]} unknown to git"
    if moved:
        return f"crover_opt/ changed since {commit[:7]}"
    return None


# The packages whose compiled code computes a run (requirements.lock pins them all).
_STACK = ("drake", "casadi", "numpy", "scipy", "dask", "numba", "llvmlite", "scikit-learn",
          "shapely", "threadpoolctl")

def reproduction_meta(command: str, profile_name: str, seconds: float, records,
                      planned: int, failed: list[str]) -> dict:
    """``provenance.json``: command, date, commits (HEAD, the last one that changed the
    code, those of the runs), versions, machine, and which runs are stale or failed."""
    from importlib.metadata import PackageNotFoundError, version

    def _version(p):
        try:
            return version(p)
        except PackageNotFoundError:
            return None

    return {
        "command": command, "profile": profile_name,
        "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "commit": source_commit(), "code_commit": last_code_commit(),
        "code_dirty": source_dirty(), "seconds": round(seconds, 1),
        "run_seconds": round(sum(float(r.metrics.get("t_s") or 0) +
                                 float(r.metrics.get("t_setup_s") or 0) for r in records), 1),
        "python": sys.version.split()[0], "machine": platform.platform(),
        "cpus": os.cpu_count(),
        **host(),                       # "cpu" and "blas", as every run records them
        "versions": {p: _version(p) for p in _STACK},
        "run_commits": sorted({str(r.metrics.get("git_commit")) for r in records
                               if r.metrics.get("git_commit")}),
        "runs": len(records), "planned_runs": planned,
        "stale_runs": {r.run_id: r.stale for r in records if r.stale},
        "failed_runs": sorted(failed),
    }

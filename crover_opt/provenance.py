"""Where a result came from: the package version, the git commit, the command line, the
day and the host.

Every run's ``metrics.json`` carries these (INTERFACE.md section 4), so that a table made
from runs can say which code made each of them.
"""

from __future__ import annotations

import functools
import platform
import subprocess
import sys
import time
from pathlib import Path

__all__ = ["source_commit", "source_dirty", "provenance", "RUN_CODE", "host",
           "cpu_description", "blas_kernels", "VECTOR_FEATURES"]

# The code that makes a run (a git pathspec): the package but the reproduction's tables and
# figures (crover_opt/reproduce/), which no run executes; a change there leaves every run's
# numbers as they are, so it makes no run stale.
RUN_CODE = (":(top)crover_opt/", ":(top,exclude)crover_opt/reproduce/")

_SOURCE = Path(__file__).resolve().parent


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(["git", *args], capture_output=True, text=True, check=False,
                             cwd=_SOURCE, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


@functools.lru_cache(maxsize=1)
def source_commit() -> str | None:
    """The git commit of the package's source tree (None outside a git checkout)."""
    return _git("rev-parse", "HEAD") or None


def source_dirty() -> bool | None:
    """Whether the code that makes a run (:data:`RUN_CODE`) differs from the commit (None
    outside a git checkout)."""
    if source_commit() is None:
        return None
    status = _git("status", "--porcelain", "--", *RUN_CODE)
    return None if status is None else bool(status)


# The CPU features by which compiled floating-point code is chosen: numba compiles its
# kernels for the host CPU, OpenBLAS and numpy pick their kernels by these at run time.  Of
# the three only OpenBLAS's choice was seen to change a run (results/NOTES.md, session 28).
VECTOR_FEATURES = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512dq", "avx512vl")


def cpu_description(cpuinfo: str | None = None) -> dict:
    """The host CPU as Linux names it (``model name``) and which of
    :data:`VECTOR_FEATURES` it has (``flags``), from ``/proc/cpuinfo`` (or the text given).

    A run is the same to the bit when made again on one host (docs: results/NOTES.md,
    session 28), not across hosts whose CPUs differ: the closed loop carries a rounding
    difference on to other paths.  So the reproduction records the host it ran on.
    """
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text()
        except OSError:
            return {"model": platform.processor() or None, "vector_features": None}
    model, flags = None, set()
    for line in cpuinfo.splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key == "model name" and model is None:
            model = value.strip()
        elif key == "flags" and not flags:
            flags = set(value.split())
    return {"model": model,
            "vector_features": [f for f in VECTOR_FEATURES if f in flags] if flags else None}


def blas_kernels() -> list[dict]:
    """The BLAS libraries this process has loaded, each with the kernels it picked for the
    host (OpenBLAS's ``architecture``, set by ``OPENBLAS_CORETYPE`` or found from the CPU)
    and its version, from threadpoolctl.  With OpenBLAS's kernels forced to another type
    (``OPENBLAS_CORETYPE=Prescott``) a run differs on the same host; with numba's target
    or numpy's vector paths changed it does not (results/NOTES.md, session 28)."""
    import numpy  # noqa: F401  (its BLAS, and scipy's, loaded before the libraries are listed)
    import scipy.linalg  # noqa: F401
    import threadpoolctl

    return [{"api": i.get("internal_api"), "architecture": i.get("architecture"),
             "version": i.get("version")}
            for i in threadpoolctl.threadpool_info() if i.get("user_api") == "blas"]


@functools.lru_cache(maxsize=1)
def host() -> dict:
    """The host's CPU (:func:`cpu_description`) and BLAS kernels (:func:`blas_kernels`):
    what a run's numbers depend on beside the code, the seeds and the locked packages."""
    return {"cpu": cpu_description(), "blas": blas_kernels()}


def provenance(command: list[str] | None = None) -> dict:
    """``version``, ``git_commit``, ``git_dirty``, ``command`` (default: this process's
    command line), ``started_utc`` (now, ISO 8601: the day tells which machine speed a
    run's t met) and ``host`` (:func:`host`)."""
    from . import __version__

    return {"version": __version__, "git_commit": source_commit(),
            "git_dirty": source_dirty(),
            "command": list(command) if command is not None else list(sys.argv),
            "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "host": host()}

"""The exact DMPC's NLP compiled to C once per machine, kept on disk.

Ipopt evaluates the NLP's functions (cost, constraints, their Jacobian and Hessian) in
CasADi's SX virtual machine unless they are compiled.  For the quadrotor the constraint
Jacobian (RK4 through the rotation) is about a fifth of a solve.  :func:`compiled_nlpsol`
generates the C code of an ``nlpsol``'s functions (``generate_dependencies``), compiles it
with the system's C compiler into a shared library and loads Ipopt on it
(``nlpsol(name, "ipopt", "lib.so")``, CasADi's code-generation workflow).  The library is
kept in the cache directory (``CROVER_CACHE_DIR``, else ``$XDG_CACHE_HOME/crover_opt``),
named by a digest of the generated C, the machine, the compiler and its flags, so that
every robot of a model, every run and every process of a sweep loads the one library.
The C is generated in a child process (``generate_dependencies`` writes into the working
directory, which a thread of this process must not see change); an index keyed by the
NLP's serialised expression graph finds the library without generating it again.

The compiled functions do the same floating-point operations in the same order as the
virtual machine (``-ffp-contract=off``: no fused multiply-adds), so the solver's answers are
the same to the bit (``tests/unit/test_codegen.py``).

``CROVER_CODEGEN=0`` (or a missing compiler, or a failed compile: warned, then counted in
:data:`FAILURES`) keeps the interpreted functions.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

from ..atomic import atomic_write_text, cache_root

__all__ = ["CFLAGS", "FAILURES", "cache_dir", "codegen_enabled", "compiled_nlpsol"]

# -O1: the quadrotor's 5 MB of C compiles in about 60 s and its solve's functions take a
# quarter of the interpreter's time; -O0 compiles in 22 s, with functions 1.6x slower than
# -O1 (docs/perf_control_step.md, session 30).
CFLAGS = ("-O1", "-ffp-contract=off", "-fPIC", "-shared")
# Bumped when the library's naming or contents change in a way the digest cannot see.
CACHE_VERSION = 2
FAILURES: dict[str, int] = {"compile": 0}
# The generated file's name, a C identifier ("nlp" itself clashes with the oracle's name).
SOURCE = "crover_nlp.c"


def cache_dir() -> Path:
    """Where compiled libraries are kept, in the package's cache root (absolute, for the
    loader)."""
    return (cache_root() / "dmpc").resolve()


def codegen_enabled() -> bool:
    """False when ``CROVER_CODEGEN`` is ``0``/``off``/``false``/``no``."""
    return os.environ.get("CROVER_CODEGEN", "1").strip().lower() not in (
        "0", "off", "false", "no")


def _compiler() -> tuple[str, ...] | None:
    cc = os.environ.get("CC", "gcc")
    path = shutil.which(cc.split()[0]) if cc.strip() else None
    return (path, *cc.split()[1:]) if path else None


@functools.lru_cache(maxsize=8)
def _compiler_version(cc: tuple[str, ...]) -> str:
    try:
        return subprocess.run([*cc, "--version"], capture_output=True, text=True,
                              timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        return ""


@functools.lru_cache(maxsize=8)
def _toolchain(cc: tuple[str, ...]) -> tuple[str, ...]:
    """What besides the C decides the library: the machine, libc, the whole compile
    command (``CC="gcc -ffast-math"`` is another library) and the compiler's version
    (asked once per process: ``libc_ver`` reads the interpreter's binary)."""
    return (platform.machine(), " ".join(platform.libc_ver()), " ".join([*cc, *CFLAGS]),
            _compiler_version(cc))


def _digest(parts) -> str:
    h = hashlib.sha256()
    for part in parts:
        h.update(part.encode() if isinstance(part, str) else part)
        h.update(b"\0")
    return h.hexdigest()[:24]


@contextlib.contextmanager
def _locked(path: Path):
    """An exclusive lock beside ``path``: two sweep workers needing one library compile it
    once; the second waits and loads it."""
    import fcntl

    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_suffix(".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def compiled_nlpsol(name: str, nlp: dict, options: dict, *, label: str = "",
                    stream=None):
    """Ipopt on ``nlp`` with its functions compiled, or None (interpreted: the caller's).

    Parameters
    ----------
    name : the solver's name (part of the library's digest)
    nlp : ``{"x", "p", "f", "g"}`` (MX or SX expressions)
    options : ``nlpsol`` options with ``"ipopt"`` inside; ``hess_lag`` (a Function) is
        compiled with the rest.  ``expand`` is implied for the generated code.
    label : what is compiled, for the message (e.g. ``"quadrotor DMPC"``)
    stream : where the one-line message of a compile goes (default ``sys.stderr``)

    Returns
    -------
    casadi.Function or None
        None when code generation is switched off, no compiler is found or the compile
        failed (a warning says which; :data:`FAILURES` counts failures).
    """
    import casadi as ca

    if not codegen_enabled():
        return None
    cc = _compiler()
    if cc is None:
        warnings.warn("no C compiler (CC, gcc) found: the exact DMPC's functions stay "
                      "interpreted (set CROVER_CODEGEN=0 to silence this)", stacklevel=2)
        return None
    # (hess_lag stays: the library holds the functions Ipopt calls, but the loader still
    # asks for the custom Hessian's sparsity and derivatives)
    load_options = {k: v for k, v in options.items() if k != "expand"}
    stream = sys.stderr if stream is None else stream
    label = label or name
    try:
        root = cache_dir()
        root.mkdir(parents=True, exist_ok=True)
        hess = options.get("hess_lag")
        graph = ca.Function("nlp", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]]).serialize()
        # The index: the NLP's expression graph (its symbols' names included, so another
        # Opti instance count is only a miss) -> the library its C was compiled into.
        graph_key = _digest([str(CACHE_VERSION), ca.__version__, name, graph,
                             hess.serialize() if hess is not None else "", *_toolchain(cc)])
        index = root / f"{name}-g{graph_key}.txt"
        library = root / index.read_text().strip() if index.is_file() else None
        if library is None or not library.is_file():
            library = _library(ca.nlpsol(name, "ipopt", nlp, {**options, "expand": True}),
                               root, name, cc, label, stream)
            atomic_write_text(index, library.name)
    except (OSError, RuntimeError, subprocess.SubprocessError) as exc:
        FAILURES["compile"] += 1
        detail = getattr(exc, "stderr", None)
        detail = f": {detail[-400:]}" if detail else ""
        warnings.warn(f"compiling the {label} failed ({exc}{detail}): its functions stay "
                      "interpreted", stacklevel=2)
        return None
    try:
        return ca.nlpsol(name, "ipopt", str(library), load_options)
    except RuntimeError as exc:   # a damaged library: removed, compiled again next time
        with _locked(library):
            library.unlink(missing_ok=True)
        FAILURES["compile"] += 1
        warnings.warn(f"loading {library.name} failed ({exc}); removed, the {label}'s "
                      "functions stay interpreted", stacklevel=2)
        return None


def _library(solver, root: Path, name: str, cc: tuple[str, ...], label: str, stream) -> Path:
    """The library of ``solver``'s functions, named by a digest of their C; compiled
    (under a lock, once for all processes) when it is not there yet."""
    import casadi as ca

    with tempfile.TemporaryDirectory(dir=root, prefix=".build-") as tmp:
        source = _generate(solver, Path(tmp))
        key = _digest([str(CACHE_VERSION), ca.__version__, name, source.read_bytes(),
                       *_toolchain(cc)])
        library = root / f"{name}-{key}.so"
        with _locked(library):
            if not library.is_file():
                _compile(source, library, cc, label, stream)
    return library


def _generate(solver, directory: Path) -> Path:
    """The C code of ``solver``'s functions, by ``generate_dependencies`` in a child
    process working in ``directory`` (it writes into the working directory, and this
    process's must not change under its threads)."""
    code = ("import sys, casadi; casadi.Function.deserialize(sys.stdin.read())"
            f".generate_dependencies({SOURCE!r})")
    subprocess.run([sys.executable, "-c", code], input=solver.serialize(), text=True,
                   cwd=directory, check=True, capture_output=True, timeout=3600)
    return directory / SOURCE


def _compile(source: Path, library: Path, cc: tuple[str, ...], label: str, stream) -> None:
    """Compile beside the library and move it in place when complete: an interrupted or
    failed compile leaves no library."""
    t0 = time.perf_counter()
    print(f"compiling the {label} to C (once per machine): {library} ...", end="",
          file=stream, flush=True)
    built = source.with_suffix(".so")
    try:
        subprocess.run([*cc, *CFLAGS, str(source), "-o", str(built), "-lm"], check=True,
                       capture_output=True, text=True, timeout=3600)
    except BaseException:
        print(" failed", file=stream, flush=True)
        raise
    os.replace(built, library)
    print(f" {time.perf_counter() - t0:.0f} s", file=stream, flush=True)

"""Atomic file writers: a reader never sees a half-written file; and where the package's
on-disk caches live (:func:`cache_root`).

Each writer writes a temporary file in the target's folder and renames it over the target
(``os.replace`` is atomic on POSIX).  This module imports nothing of the package, so that
every layer (the run's outputs in :mod:`crover_opt.sim.record`, the figures of
:mod:`crover_opt.viz`, sweeps, the reproduction) can use it.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["atomic_write_bytes", "atomic_write_text", "atomic_write_json", "atomic_savez",
           "cache_root"]


def cache_root() -> Path:
    """The folder of the package's caches (the GC sets, the compiled DMPCs):
    ``CROVER_CACHE_DIR``, else ``$XDG_CACHE_HOME/crover_opt`` (``~/.cache/crover_opt``)."""
    base = os.environ.get("CROVER_CACHE_DIR")
    if base:
        return Path(base)
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "crover_opt"


def _umask() -> int:
    """The process's umask, read without changing it (``os.umask`` can only set it, which
    would race with other threads creating files)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write_bytes(path, data: bytes) -> None:
    """Write to a temporary file in the same folder, then rename over ``path``.

    The file gets the mode a plain ``open`` would give it (0666 less the umask: 0644 under
    022), not mkstemp's private 0600.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def atomic_write_json(path, obj) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, allow_nan=False) + "\n")


def atomic_savez(path, **arrays) -> None:
    """``np.savez`` to ``path`` atomically."""
    import io

    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    atomic_write_bytes(path, buffer.getvalue())

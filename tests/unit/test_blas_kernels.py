"""Importing crover_opt before numpy fixes OpenBLAS's kernels (crover_opt.BLAS_CORETYPE) on
a host that has them, and leaves a user's own choice alone."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

PROBE = ("import crover_opt, numpy, scipy.linalg, threadpoolctl, json; print(json.dumps("
         "[i.get('architecture') for i in threadpoolctl.threadpool_info() "
         "if i.get('internal_api') == 'openblas']))")


def _kernels(env_extra: dict, code: str = PROBE) -> list:
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_CORETYPE"}
    env.update(env_extra)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def _has_avx2_fma() -> bool:
    try:
        text = open("/proc/cpuinfo").read()
    except OSError:
        return False
    flags = next((ln.split(":", 1)[1].split() for ln in text.splitlines()
                  if ln.startswith("flags")), [])
    return {"avx2", "fma"} <= set(flags)


@pytest.mark.skipif(not _has_avx2_fma(), reason="the host has no AVX2 and FMA")
def test_importing_crover_opt_first_pins_the_kernels():
    import crover_opt

    kernels = _kernels({})
    assert kernels and set(kernels) == {crover_opt.BLAS_CORETYPE}


def test_a_users_choice_is_kept():
    kernels = _kernels({"OPENBLAS_CORETYPE": "Sandybridge"})
    assert kernels and set(kernels) == {"Sandybridge"}


def test_numpy_imported_first_is_left_as_it_is():
    """Too late to choose: crover_opt does not set the variable then."""
    code = ("import os, numpy, crover_opt; print(repr(os.environ.get('OPENBLAS_CORETYPE')))")
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_CORETYPE"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=True).stdout.strip()
    assert out == "None"

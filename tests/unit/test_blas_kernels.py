"""Importing crover_opt before numpy fixes OpenBLAS's kernels (crover_opt.BLAS_CORETYPE) on
a host that has them, and leaves a user's own choice alone."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from crover_opt.provenance import cpu_description

PROBE = ("import crover_opt, numpy, scipy.linalg, threadpoolctl, json; print(json.dumps("
         "[i.get('architecture') for i in threadpoolctl.threadpool_info() "
         "if i.get('internal_api') == 'openblas']))")


def _environment(**extra: str) -> dict:
    """This process's environment without a kernel choice, plus ``extra``."""
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_CORETYPE"}
    env.update(extra)
    return env


def _kernels(env_extra: dict, code: str = PROBE) -> list:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=_environment(**env_extra), check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def _has_avx2_fma() -> bool:
    return {"avx2", "fma"} <= set(cpu_description()["vector_features"] or ())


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
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=_environment(), check=True).stdout.strip()
    assert out == "None"

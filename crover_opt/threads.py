"""One BLAS or OpenMP thread inside a block, for small arrays on the few-core machine.

Two hot paths work on arrays too small for threads to share out, on a machine whose two
cores are already busy: the first EM's fits (``gmm.fit_gmm``: a few thousand points by
2, scikit-learn's k-means start under OpenMP and its M-step's 2 x 2 BLAS calls) and the
batched products between the fast DMPC's parallel kernels (``micro.active_set``).  Both
limit the thread pools with threadpoolctl, through the one controller here.

The limit matters in ``crover run`` and the tests.  A sweep's workers start with one thread
already: Dask's nanny sets ``OMP_NUM_THREADS``, ``MKL_NUM_THREADS`` and
``OPENBLAS_NUM_THREADS`` to 1 before it spawns them (distributed's
``nanny.pre-spawn-environ``; a worker of ``crover sweep``'s LocalCluster lists every pool
at one thread, session 33), which is why the first EM's halving did not show in the
reproduction's runs (``results/NOTES.md``, session 33).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from functools import cache

import threadpoolctl

__all__ = ["thread_pools", "one_thread"]


@cache
def thread_pools() -> threadpoolctl.ThreadpoolController:
    """The BLAS and OpenMP pools of numpy, scipy and scikit-learn, listed once.

    The libraries are imported before the listing so that their pools are in it: scipy's
    OpenBLAS and the OpenMP runtime that scikit-learn's compiled k-means loads.
    """
    import scipy.linalg  # noqa: F401  (its BLAS, loaded before the pools are listed)
    import sklearn.mixture  # noqa: F401  (its OpenMP runtime, likewise)

    return threadpoolctl.ThreadpoolController()


@contextmanager
def one_thread(user_api: str | None = None) -> Iterator[None]:
    """One thread in every pool (``user_api=None``) or in ``"blas"`` or ``"openmp"`` only,
    inside the block; the pools as they were after it."""
    with thread_pools().limit(limits=1, user_api=user_api):
        yield

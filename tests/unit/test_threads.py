"""crover_opt.threads: one thread inside the block, in the pools asked for, restored after."""

from crover_opt.threads import one_thread, thread_pools
from tests.conftest import pool_threads


def test_the_controller_lists_blas_and_openmp():
    apis = {pool.user_api for pool in thread_pools().lib_controllers}
    assert {"blas", "openmp"} <= apis


def test_one_thread_in_every_pool_then_as_before():
    before = pool_threads()
    with one_thread():
        inside = pool_threads()
    assert set(inside.values()) == {1}
    assert pool_threads() == before


def test_one_blas_thread_leaves_openmp_alone():
    before = pool_threads()
    with one_thread("blas"):
        inside = pool_threads()
    for (api, path), n in inside.items():
        assert n == (1 if api == "blas" else before[(api, path)])
    assert pool_threads() == before

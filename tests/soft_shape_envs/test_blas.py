"""BLAS threads: one inside an agent's step, a worker's share of the cores in a pool."""

from __future__ import annotations

import os

import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from soft_shape_envs.blas import limit_blas_threads, single_blas_thread, worker_blas_threads
from soft_shape_envs.executors import make_executor, run_jobs


def _blas_threads() -> list[int]:
    import scipy.linalg  # noqa: F401  (scipy's own OpenBLAS too)

    return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]


def _worker_threads(_: int) -> list[int]:
    return _blas_threads()


CALLER_THREADS = 2
"""The callers' BLAS threads in these tests: more than one, whatever
``OPENBLAS_NUM_THREADS`` the test command set (``make test`` sets 1)."""


def test_single_blas_thread_limits_every_blas_library_and_restores_it() -> None:
    with threadpool_limits(limits=CALLER_THREADS, user_api="blas"):
        before = _blas_threads()
        assert before and set(before) == {CALLER_THREADS}  # numpy's OpenBLAS at least
        with single_blas_thread():
            assert _blas_threads() == [1] * len(before)
        assert _blas_threads() == before


def test_pool_workers_share_the_cores_between_their_blas_threads() -> None:
    cores = os.cpu_count() or 1
    with threadpool_limits(limits=4 * cores, user_api="blas"):  # what a forked worker inherits
        pool = make_executor("process", max_workers=2)
        try:
            seen = run_jobs(_worker_threads, [(0,), (1,)], pool)
        finally:
            pool.shutdown()
    expected = worker_blas_threads(2, cores)
    assert expected == max(1, cores // 2)
    assert all(threads and set(threads) == {expected} for threads in seen)


def test_worker_threads_and_limits_refuse_nonsense() -> None:
    assert worker_blas_threads(4, 2) == 1 and worker_blas_threads(1, 8) == 8
    with pytest.raises(ValueError, match="threads must be at least 1"):
        limit_blas_threads(0)

"""Where independent jobs run: a local process pool (the default), Ray, or in turn here;
and :func:`run_jobs`, the one job runner of every grid.

Every grid of the suite (``softarm collect``, ``softarm robustness``, the leaderboard's
training and evaluation, ``softarm reproduce``'s data) hands a module-level function and
its jobs to :func:`run_jobs`, which submits them to a ``concurrent.futures.Executor``,
shows progress and ETA (tqdm) and skips the jobs whose result files are complete; each
job writes its result to its own file atomically, so the same grid gives the same files
on any executor and an interrupted grid resumes on any.

:class:`RayExecutor` runs each submitted call as a Ray task (``num_cpus=1``) and hands
back the task's ``concurrent.futures.Future``; on an existing cluster pass its address
(``ray_address="auto"`` or ``"ray://HOST:10001"``), otherwise a local Ray is started on
demand and stopped at ``shutdown``. Ray is an optional extra:
``pip install soft-shape-envs[ray]``.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
from typing import Any, Literal

ExecutorKind = Literal["process", "ray"]
EXECUTOR_KINDS: tuple[str, ...] = ("process", "ray")


class RayMissingError(ImportError, ValueError):
    """``executor="ray"`` without Ray installed (a ``ValueError`` too: a bad option)."""


def _import_ray() -> Any:
    try:
        import ray
    except ImportError as error:
        raise RayMissingError(
            "executor 'ray' needs Ray: pip install 'soft-shape-envs[ray]' "
            "(or use the default executor 'process')"
        ) from error
    return ray


class RayExecutor(Executor):
    """A ``concurrent.futures.Executor`` whose jobs are Ray tasks.

    Args:
        address: an existing Ray cluster (``"auto"``, ``"ray://HOST:PORT"``); None
            starts a local Ray unless one is already running in this process.
        num_cpus: CPUs of a locally started Ray (default: every core).
    """

    def __init__(self, address: str | None = None, num_cpus: int | None = None) -> None:
        ray = _import_ray()
        self._ray = ray
        self._started = False
        if not ray.is_initialized():
            ray.init(
                address=address,
                num_cpus=num_cpus if address is None else None,
                include_dashboard=False,
                log_to_driver=False,
            )
            self._started = True
        self._remotes: dict[Callable[..., Any], Any] = {}

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        remote = self._remotes.get(fn)
        if remote is None:
            remote = self._ray.remote(num_cpus=1)(fn)
            self._remotes[fn] = remote
        future: Future[Any] = remote.remote(*args, **kwargs).future()
        return future

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """Stop the local Ray this executor started (a cluster it joined stays up)."""
        if self._started:
            self._ray.shutdown()
            self._started = False


def make_executor(
    kind: ExecutorKind = "process",
    max_workers: int | None = None,
    ray_address: str | None = None,
) -> Executor:
    """The executor of a grid: ``"process"`` (a local process pool of ``max_workers``,
    default every core) or ``"ray"`` (:class:`RayExecutor`).

    Raises:
        ValueError: an unknown kind, or ``ray_address`` without ``kind="ray"``.
        RayMissingError: ``"ray"`` without Ray installed (names the extra).
    """
    if kind not in EXECUTOR_KINDS:
        raise ValueError(f"executor must be one of {EXECUTOR_KINDS}, got {kind!r}")
    if kind == "ray":
        return RayExecutor(ray_address, num_cpus=max_workers)
    if ray_address is not None:
        raise ValueError("ray_address needs executor 'ray'")
    return process_pool(max_workers or os.cpu_count() or 1)


def _start_worker(blas_threads: int) -> None:
    from soft_shape_envs.blas import limit_blas_threads

    limit_blas_threads(blas_threads)


def process_pool(workers: int) -> ProcessPoolExecutor:
    """A local pool of ``workers`` processes, each limited to its share of the cores'
    BLAS threads (:mod:`soft_shape_envs.blas`)."""
    from soft_shape_envs.blas import worker_blas_threads

    threads = worker_blas_threads(workers, os.cpu_count() or 1)
    return ProcessPoolExecutor(workers, initializer=_start_worker, initargs=(threads,))


class InlineExecutor(Executor):
    """A ``concurrent.futures.Executor`` that runs each job at ``submit``, in this
    process (no pickling, no worker): "here, in turn"."""

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        future: Future[Any] = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as error:  # handed to the caller by result(), as a pool does
            future.set_exception(error)
        return future


ProgressCallback = Callable[[int, int, float], None]
"""``progress(done, total, eta_s)``: jobs finished (resumed ones included), all jobs,
and the estimated time left [s] from this call's own jobs."""


def run_jobs(
    fn: Callable[..., Any],
    jobs: Sequence[Sequence[Any]],
    executor: Executor | None = None,
    *,
    finished: Callable[[Sequence[Any]], bool] | None = None,
    progress: bool | ProgressCallback = False,
    label: str = "jobs",
) -> list[Any]:
    """Run ``fn(*job)`` for every job of a grid that is not finished yet: the suite's one
    job runner (``softarm collect``, ``robustness``, ``leaderboard``, ``reproduce``).

    Jobs are independent and each writes its own result file atomically, so a grid
    interrupted at any point resumes by skipping the jobs whose files are complete
    (``finished``). The first failing job raises here; the jobs not yet started are
    cancelled.

    Args:
        fn: a module-level function (process pools and Ray pickle it by name).
        jobs: the positional arguments of each call.
        executor: where the calls run (a process pool, :class:`RayExecutor`,
            :class:`InlineExecutor`); default a process pool of at most one worker per
            core and per pending job, shut down on return.
        finished: ``finished(job)`` is True when the job's files are complete (it is
            skipped; its result is None).
        progress: True draws a tqdm bar with the ETA on stderr; a callable is called as
            ``progress(done, total, eta_s)`` after each job (for a log); False is silent.
        label: the bar's description.

    Returns:
        ``fn``'s results in the order of ``jobs`` (None for a skipped job).
    """
    results: list[Any] = [None] * len(jobs)
    pending = [i for i, job in enumerate(jobs) if finished is None or not finished(job)]
    if not pending:
        return results
    own = executor is None
    pool = executor or process_pool(min(os.cpu_count() or 1, len(pending)))
    bar = _progress_bar(progress, label, len(jobs), len(jobs) - len(pending))
    start = time.perf_counter()
    futures: list[Future[Any]] = []
    try:
        for ran, (index, result) in enumerate(_completed(pool, fn, jobs, pending, futures), 1):
            results[index] = result
            if bar is not None:
                bar.update(1)
            elif callable(progress):
                eta_s = (time.perf_counter() - start) / ran * (len(pending) - ran)
                progress(len(jobs) - len(pending) + ran, len(jobs), eta_s)
    finally:
        for future in futures:
            future.cancel()
        if bar is not None:
            bar.close()
        if own:
            pool.shutdown(cancel_futures=True)
    return results


def _completed(
    pool: Executor,
    fn: Callable[..., Any],
    jobs: Sequence[Sequence[Any]],
    pending: Sequence[int],
    futures: list[Future[Any]],
) -> Iterator[tuple[int, Any]]:
    """``(index, result)`` of each pending job as it finishes; the submitted futures are
    appended to ``futures`` (for cancelling). An :class:`InlineExecutor` runs the jobs
    one by one as they are asked for, so progress is reported after each."""
    if isinstance(pool, InlineExecutor):
        for i in pending:
            yield i, fn(*jobs[i])
        return
    index = {}
    for i in pending:
        future = pool.submit(fn, *jobs[i])
        futures.append(future)
        index[future] = i
    for future in as_completed(futures):
        yield index[future], future.result()


def progress_bar_callback(label: str) -> ProgressCallback:
    """A ``progress(done, total, eta_s)`` callback drawing a tqdm bar on stderr, for
    loops that report their own progress (the tuner's trials); it closes at ``total``."""
    bar: Any = None

    def report(done: int, total: int, eta_s: float) -> None:
        nonlocal bar
        if bar is None:
            bar = _progress_bar(True, label, total, 0)
        bar.n = done
        bar.refresh()
        if done >= total:
            bar.close()

    return report


def _progress_bar(progress: bool | ProgressCallback, label: str, total: int, done: int) -> Any:
    """A tqdm bar over ``total`` jobs of which ``done`` finished before (None unless
    ``progress`` is True)."""
    if progress is not True:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=done, desc=label, unit="job", file=sys.stderr)

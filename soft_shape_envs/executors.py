"""Where independent jobs run: a local process pool (the default) or Ray.

Every grid of the suite (``softarm collect``, ``softarm robustness``, the leaderboard's
training and evaluation) submits module-level functions to a
``concurrent.futures.Executor`` and writes each job's result to its own file
atomically, so the same grid gives the same files on either executor and an
interrupted grid resumes on either.

:class:`RayExecutor` runs each submitted call as a Ray task (``num_cpus=1``) and hands
back the task's ``concurrent.futures.Future``; on an existing cluster pass its address
(``ray_address="auto"`` or ``"ray://HOST:10001"``), otherwise a local Ray is started on
demand and stopped at ``shutdown``. Ray is an optional extra:
``pip install soft-shape-envs[ray]``.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import Executor, Future, ProcessPoolExecutor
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
    return ProcessPoolExecutor(max_workers=max_workers or os.cpu_count() or 1)

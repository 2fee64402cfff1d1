"""BLAS threads: one where the matrices are small, a share of the cores in a worker.

numpy's and scipy's OpenBLAS start a thread per core for every product above a tiny
size, and their threads spin while they wait. On matrices of the size of a Koopman-MPC
step (the Kalman filter's 110 x 110 covariance of the strain lift) that buys nothing on
an idle machine, and on a busy one the spinning threads wait for cores that other
processes hold: one filter step took 162 ms with OpenBLAS's default 2 threads beside
two busy processes on the 2-core machine, and 1.66 ms with 1 thread (the same products
timed in one process). So

- an agent's per-step linear algebra runs under :func:`single_blas_thread`, and
- a process-pool worker of :mod:`soft_shape_envs.executors` limits BLAS to its share of
  the cores (:func:`limit_blas_threads`, ``cores // workers``, at least 1), as joblib's
  workers do, since the pool already puts a process on every core.

Neither changed a result where compared: a strain-lift Koopman-MPC episode with 1 mm
sensor noise (its Kalman filter on) ended at the same final error to the last bit
with 1 and 2 threads, at 3.5 against 157 ms per control step on the busy machine.
Both use threadpoolctl, which
finds the BLAS libraries loaded in the process and sets their thread counts at run
time, whatever ``OPENBLAS_NUM_THREADS`` said at import.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from functools import cache
from typing import Any


@cache
def _controller() -> Any:
    """The BLAS libraries of this process (numpy's and scipy's), found once."""
    import scipy.linalg  # noqa: F401  (loads scipy's own OpenBLAS, so it is found too)
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


@contextmanager
def single_blas_thread() -> Iterator[None]:
    """Run the block with one BLAS thread, then restore the previous counts (about
    20 us per use)."""
    with _controller().limit(limits=1, user_api="blas"):
        yield


def limit_blas_threads(threads: int) -> None:
    """Limit every BLAS library of this process to ``threads`` threads from now on (a
    worker's start; a library loaded later keeps its default)."""
    if threads < 1:
        raise ValueError(f"threads must be at least 1, got {threads!r}")
    _controller().limit(limits=threads, user_api="blas")


def worker_blas_threads(workers: int, cores: int) -> int:
    """The BLAS threads of each of ``workers`` processes on ``cores`` cores."""
    return max(1, cores // max(1, workers))


def numeric_platform() -> dict[str, str]:
    """What decides this process's floating-point results beyond the packages' versions:
    the CPU and the kernels each BLAS chose for it, e.g. ``{"machine": "x86_64", "cpu":
    "Intel(R) Xeon(R) Processor (GenuineIntel family 6 model 167)", "blas": "openblas
    SkylakeX"}``.

    A closed-loop episode is reproducible to the bit only where these match: OpenBLAS's
    SkylakeX and Haswell kernels round a product differently, and a policy's episode
    amplifies that. ``OPENBLAS_CORETYPE`` picks the kernels, so it shows here.
    """
    import platform

    cpu = platform.processor() or platform.machine()
    try:  # Linux: the first core's model, with its vendor, family and model numbers
        with open("/proc/cpuinfo", encoding="utf-8") as info:
            fields: dict[str, str] = {}
            for line in info:
                if not line.strip():
                    break
                key, _, value = line.partition(":")
                fields[key.strip()] = value.strip()
        cpu = (
            f"{fields['model name']} ({fields['vendor_id']} family {fields['cpu family']} "
            f"model {fields['model']})"
        )
    except (OSError, KeyError):
        pass
    libraries = _controller().select(user_api="blas").info()
    blas = sorted({f"{lib['internal_api']} {lib.get('architecture') or '?'}" for lib in libraries})
    return {"machine": platform.machine(), "cpu": cpu, "blas": ", ".join(blas) or "none"}

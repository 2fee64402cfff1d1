"""``softarm bench env``: env throughput with each physics backend against a bare
PyElastica loop of the same rod; ``softarm bench vector``: the native vector env (both
backends) against gymnasium's Sync/AsyncVectorEnv; ``softarm bench vector --threads``:
the native vector env and its physics on each thread count.

Both are measured in the same process, interleaved, repeated; the table gives medians
and the spread (min-max) over repeats. Not a test: the machine is shared and noisy,
so read the ratio, not the absolute numbers.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from soft_shape_envs.arm_shape_v0 import SoftArmShapeEnv
from soft_shape_envs.config import PHYSICS_BACKENDS, PhysicsBackend, RodConfig
from soft_shape_envs.physics import bare_pyelastica_loop
from soft_shape_envs.tables import markdown_table


def bench_env(
    element_counts: tuple[int, ...] = (20, 50, 100), repeats: int = 7, steps: int = 20
) -> list[dict[str, float]]:
    """One row per element count: ``SoftArmShape-v0`` with each physics backend against
    a bare PyElastica loop of the same rod.

    Each repeat times, in turn, ``steps`` env steps with the fused backend, the same
    with the reference backend (PyElastica's stepper) and the bare loop for the same
    number of substeps, so machine load hits all three alike.

    Returns:
        Per element count: median cost per substep [us] and spread (max - min over
        repeats) of each, fused env steps per second, the median per-repeat ratio
        reference / fused (the fused backend's speed-up) and the reference env's
        overhead over the bare loop [%].
    """
    rows = []
    action = np.full(10, 0.02, np.float32)
    for n_elements in element_counts:
        config = RodConfig(n_elements=n_elements)
        substeps = config.substeps_per_control
        envs = {
            backend: SoftArmShapeEnv(rod_config=replace(config, physics_backend=backend))
            for backend in PHYSICS_BACKENDS
        }
        for env in envs.values():
            env.reset(seed=0)
            env.step(action)  # warm up (and compile, the first time)
        bare_pyelastica_loop(config, substeps)  # warm up
        times: dict[str, list[float]] = {name: [] for name in (*PHYSICS_BACKENDS, "bare")}
        for _ in range(repeats):
            for backend, env in envs.items():
                start = time.perf_counter()
                for _ in range(steps):
                    env.step(action)
                times[backend].append((time.perf_counter() - start) / steps)
            times["bare"].append(bare_pyelastica_loop(config, steps * substeps) * substeps)
        for env in envs.values():
            env.close()
        step_s = {name: np.array(values) for name, values in times.items()}
        row: dict[str, float] = {"n_elements": n_elements}
        for name, values in step_s.items():
            row[f"{name}_us_per_substep"] = float(np.median(values) / substeps * 1e6)
            row[f"{name}_us_spread"] = float((values.max() - values.min()) / substeps * 1e6)
        row["fused_env_steps_per_s"] = float(np.median(1.0 / step_s["fused"]))
        row["fused_speedup"] = float(np.median(step_s["pyelastica"] / step_s["fused"]))
        row["reference_overhead_pct"] = float(
            (np.median(step_s["pyelastica"] / step_s["bare"]) - 1.0) * 100.0
        )
        rows.append(row)
    return rows


def format_env_table(rows: list[dict[str, float]]) -> str:
    """The Markdown table of :func:`bench_env`'s rows."""
    headers = (
        "elements",
        "fused env steps/s",
        "fused env us/substep (spread)",
        "reference env us/substep (spread)",
        "bare PyElastica us/substep (spread)",
        "fused speed-up",
        "reference env overhead",
    )
    table = [
        [
            f"{row['n_elements']:.0f}",
            f"{row['fused_env_steps_per_s']:.0f}",
            *(
                f"{row[f'{name}_us_per_substep']:.1f} ({row[f'{name}_us_spread']:.1f})"
                for name in ("fused", "pyelastica", "bare")
            ),
            f"{row['fused_speedup']:.2f}x",
            f"{row['reference_overhead_pct']:+.1f} %",
        ]
        for row in rows
    ]
    return markdown_table(headers, table, ["right"] * len(headers))


def time_physics_substeps(
    config: RodConfig,
    n_substeps: int,
    repeats: int,
    backend: PhysicsBackend = "pyelastica",
) -> list[float]:
    """Wall times [s] of ``n_substeps`` PositionVerlet steps of the env's arm, per repeat
    (a fresh rest state each time, a constant small torque).

    The default backend is PyElastica's own stepper: Table II of the paper compares the
    Koopman model with PyElastica itself.
    """
    from soft_shape_envs.actuation import SplineTorqueMap
    from soft_shape_envs.physics import ArmSimulator

    sim = ArmSimulator(replace(config, physics_backend=backend), n_arms=1)
    torque_map = SplineTorqueMap(config.n_elements, config.length_m, 40.0)
    sim.advance(1)  # warm up
    times = []
    for _ in range(repeats):
        sim.reset()
        torque_map.element_torques(np.full(10, 0.5), sim.element_torques[0])
        start = time.perf_counter()
        sim.advance(n_substeps)
        times.append(time.perf_counter() - start)
    return times


# -- softarm bench vector ----------------------------------------------------------------


def bench_vector(
    num_envs: tuple[int, ...] = (1, 4, 16, 64),
    element_counts: tuple[int, ...] = (20, 50),
    repeats: int = 5,
    env_steps: int = 128,
    async_max_envs: int = 16,
) -> list[dict[str, float | None]]:
    """Env steps per second of the native vector env (fused and reference physics)
    against gymnasium's ``SyncVectorEnv`` and ``AsyncVectorEnv`` of the single env
    (fused physics, the default), measured in the same run.

    Every vector env is built by ``gym.make_vec`` (what a user calls) with SAME_STEP
    autoreset, the tip task and the same actions. Each repeat times them in turn
    (interleaved, so machine load hits them alike) over ``max(2, env_steps // K)``
    vector steps. ``AsyncVectorEnv`` starts one process per sub-env (with shared
    memory for the observations), so it only runs for ``K <= async_max_envs``.

    Returns:
        One row per (elements, K): median env steps/s and spread (min-max over
        repeats) of each, and the median per-repeat ratios native fused / native
        reference, native / sync and native / async (native = fused).
    """
    rows: list[dict[str, float | None]] = []
    for n_elements in element_counts:
        for k in num_envs:
            envs = _vector_envs(k, n_elements, async_max_envs)
            actions = np.random.default_rng(0).uniform(-0.05, 0.05, (k, 10)).astype(np.float32)
            try:
                rates = _interleaved_rates(envs, actions, max(2, env_steps // k), repeats)
            finally:
                for env in envs.values():
                    env.close()
            rows.append(_vector_row(n_elements, k, rates))
    return rows


def _vector_envs(k: int, n_elements: int, async_max_envs: int) -> dict[str, Any]:
    """:func:`bench_vector`'s vector envs of ``k`` arms, built by ``gym.make_vec``."""
    import gymnasium as gym
    from gymnasium.vector import AutoresetMode

    import soft_shape_envs  # noqa: F401  (registers the env id)

    kwargs: dict[str, Any] = {"n_elements": n_elements, "target": "tip"}
    same_step: dict[str, Any] = {"autoreset_mode": AutoresetMode.SAME_STEP}
    native: dict[str, Any] = {"vectorization_mode": "vector_entry_point"}
    envs: dict[str, Any] = {
        "native": gym.make_vec("SoftArmShape-v0", k, **native, **kwargs),
        "reference": gym.make_vec(
            "SoftArmShape-v0", k, **native, physics_backend="pyelastica", **kwargs
        ),
        "sync": gym.make_vec(
            "SoftArmShape-v0", k, vectorization_mode="sync", vector_kwargs=same_step, **kwargs
        ),
    }
    if k <= async_max_envs:
        envs["async"] = gym.make_vec(
            "SoftArmShape-v0",
            k,
            vectorization_mode="async",
            vector_kwargs={**same_step, "shared_memory": True},
            **kwargs,
        )
    return envs


def _interleaved_rates(
    envs: dict[str, Any], actions: NDArray[np.float32], steps: int, repeats: int
) -> dict[str, list[float]]:
    """Env steps per second of each vector env, ``repeats`` times, timed in turn."""
    k = len(actions)
    for env in envs.values():
        env.reset(seed=0)
        env.step(actions)  # warm up
    rates: dict[str, list[float]] = {name: [] for name in envs}
    for _ in range(repeats):
        for name, env in envs.items():
            start = time.perf_counter()
            for _ in range(steps):
                env.step(actions)
            rates[name].append(steps * k / (time.perf_counter() - start))
    return rates


def _vector_row(n_elements: int, k: int, rates: dict[str, list[float]]) -> dict[str, float | None]:
    """One row of :func:`bench_vector`: medians, spreads and median per-repeat ratios."""
    row: dict[str, float | None] = {"n_elements": n_elements, "num_envs": k}
    for name in ("native", "reference", "sync", "async"):
        if name in rates:
            values = np.array(rates[name])
            row[f"{name}_steps_per_s"] = float(np.median(values))
            row[f"{name}_spread"] = float(values.max() - values.min())
        else:
            row[f"{name}_steps_per_s"] = row[f"{name}_spread"] = None
    native = np.array(rates["native"])
    row["fused_over_reference"] = float(np.median(native / np.array(rates["reference"])))
    row["native_over_sync"] = float(np.median(native / np.array(rates["sync"])))
    row["native_over_async"] = (
        float(np.median(native / np.array(rates["async"]))) if "async" in rates else None
    )
    return row


def format_vector_table(rows: list[dict[str, float | None]]) -> str:
    def rate(row: dict[str, float | None], name: str) -> str:
        value, spread = row[f"{name}_steps_per_s"], row[f"{name}_spread"]
        return "-" if value is None or spread is None else f"{value:.0f} ({spread:.0f})"

    def ratio(value: float | None) -> str:
        return "-" if value is None else f"{value:.2f}x"

    headers = (
        "elements",
        "K",
        "native fused steps/s (spread)",
        "native reference",
        "SyncVectorEnv",
        "AsyncVectorEnv",
        "fused / reference",
        "native / sync",
        "native / async",
    )
    table = [
        [
            f"{row['n_elements']:.0f}",
            f"{row['num_envs']:.0f}",
            *(rate(row, name) for name in ("native", "reference", "sync", "async")),
            ratio(row["fused_over_reference"]),
            ratio(row["native_over_sync"]),
            ratio(row["native_over_async"]),
        ]
        for row in rows
    ]
    return markdown_table(headers, table, ["right"] * len(headers))


# -- softarm bench vector --threads -------------------------------------------------------


def bench_threads(
    threads: tuple[int, ...] = (1, 2),
    num_envs: tuple[int, ...] = (16, 64),
    element_counts: tuple[int, ...] = (20, 50),
    repeats: int = 5,
    env_steps: int = 256,
) -> list[dict[str, float]]:
    """The native vector env (fused physics) on each thread count, and its physics alone.

    For each (elements, K), one native vector env per thread count (``gym.make_vec``
    with ``physics_threads``) and one :class:`~soft_shape_envs.physics.ArmSimulator` per
    thread count; each repeat times them all in turn (interleaved, so machine load hits
    them alike): ``max(2, env_steps // K)`` vector steps of the env, and as many control
    steps of the simulator alone (its ``advance``, no observations or rewards).

    Returns:
        One row per (elements, K, threads): median env steps/s and spread (min-max over
        repeats), median physics cost per rod and substep [us] and its spread, and the
        median per-repeat speed-up over the first thread count of ``threads`` (usually 1)
        of the env and of the physics, and the physics' parallel efficiency (speed-up
        over one thread / threads).
    """
    import gymnasium as gym

    import soft_shape_envs  # noqa: F401  (registers the env id)
    from soft_shape_envs.physics import ArmSimulator

    if not threads:
        raise ValueError("threads must name at least one thread count")
    rows: list[dict[str, float]] = []
    for n_elements in element_counts:
        config = RodConfig(n_elements=n_elements)
        substeps = config.substeps_per_control
        for k in num_envs:
            envs = {
                t: gym.make_vec(
                    "SoftArmShape-v0",
                    k,
                    vectorization_mode="vector_entry_point",
                    n_elements=n_elements,
                    physics_threads=t,
                )
                for t in threads
            }
            sims = {t: ArmSimulator(config, k, physics_threads=t) for t in threads}
            actions = np.random.default_rng(0).uniform(-0.05, 0.05, (k, 10)).astype(np.float32)
            steps = max(2, env_steps // k)
            for t in threads:
                envs[t].reset(seed=0)
                envs[t].step(actions)  # warm up (and compile, the first time)
                sims[t].element_torques[...] = 20.0 * config.element_length_m
                sims[t].advance(substeps)
            env_rates: dict[int, list[float]] = {t: [] for t in threads}
            physics_us: dict[int, list[float]] = {t: [] for t in threads}
            for _ in range(repeats):
                for t in threads:
                    start = time.perf_counter()
                    for _ in range(steps):
                        envs[t].step(actions)
                    env_rates[t].append(steps * k / (time.perf_counter() - start))
                    start = time.perf_counter()
                    sims[t].advance(steps * substeps)
                    elapsed = time.perf_counter() - start
                    physics_us[t].append(elapsed / (steps * substeps * k) * 1e6)
            for env in envs.values():
                env.close()
            rows.extend(_thread_rows(n_elements, k, threads, env_rates, physics_us))
    return rows


def _thread_rows(
    n_elements: int,
    num_envs: int,
    threads: tuple[int, ...],
    env_rates: dict[int, list[float]],
    physics_us: dict[int, list[float]],
) -> list[dict[str, float]]:
    """:func:`bench_threads`'s rows of one (elements, K) from its per-repeat times."""
    base = threads[0]
    base_rates, base_us = np.array(env_rates[base]), np.array(physics_us[base])
    rows = []
    for t in threads:
        rates, us = np.array(env_rates[t]), np.array(physics_us[t])
        physics_speedup = float(np.median(base_us / us))
        rows.append(
            {
                "n_elements": n_elements,
                "num_envs": num_envs,
                "threads": t,
                "env_steps_per_s": float(np.median(rates)),
                "env_spread": float(rates.max() - rates.min()),
                "physics_us_per_rod_substep": float(np.median(us)),
                "physics_us_spread": float(us.max() - us.min()),
                "env_speedup": float(np.median(rates / base_rates)),
                "physics_speedup": physics_speedup,
                "physics_efficiency": physics_speedup * base / t,
            }
        )
    return rows


def format_threads_table(rows: list[dict[str, float]]) -> str:
    """The Markdown table of :func:`bench_threads`' rows."""
    headers = (
        "elements",
        "K",
        "threads",
        "env steps/s (spread)",
        "physics us per rod-substep (spread)",
        "env speed-up",
        "physics speed-up",
        "parallel efficiency",
    )
    table = [
        [
            f"{row['n_elements']:.0f}",
            f"{row['num_envs']:.0f}",
            f"{row['threads']:.0f}",
            f"{row['env_steps_per_s']:.0f} ({row['env_spread']:.0f})",
            f"{row['physics_us_per_rod_substep']:.2f} ({row['physics_us_spread']:.2f})",
            f"{row['env_speedup']:.2f}x",
            f"{row['physics_speedup']:.2f}x",
            f"{row['physics_efficiency'] * 100:.0f} %",
        ]
        for row in rows
    ]
    return markdown_table(headers, table, ["right"] * len(headers))


# -- softarm bench compile -----------------------------------------------------------------

_FIRST_STEP_SCRIPT = """
import time
start = time.perf_counter()
import gymnasium as gym
import soft_shape_envs
env = gym.make("SoftArmShape-v0", n_elements=10, physics_backend={backend!r})
env.reset(seed=0)
env.step(env.action_space.sample())
print(time.perf_counter() - start)
"""


def bench_compile(repeats: int = 1) -> list[dict[str, float | str]]:
    """Seconds from a fresh interpreter to the first env step, per backend, with an
    empty numba cache (what the first process on a new machine pays) and with the
    cache that run left (what every later process pays).

    Each measurement runs in its own subprocess; the empty cache is a fresh
    ``NUMBA_CACHE_DIR``, so the installed cache is neither read nor touched.
    """
    import os
    import subprocess
    import sys
    import tempfile

    rows: list[dict[str, float | str]] = []
    for backend in PHYSICS_BACKENDS:
        cold: list[float] = []
        warm: list[float] = []
        for _ in range(repeats):
            with tempfile.TemporaryDirectory() as cache:
                environment = {**os.environ, "NUMBA_CACHE_DIR": cache}
                script = _FIRST_STEP_SCRIPT.format(backend=backend)
                for times in (cold, warm):
                    result = subprocess.run(
                        [sys.executable, "-c", script],
                        env=environment,
                        capture_output=True,
                        text=True,
                        check=True,
                    )
                    times.append(float(result.stdout.strip().splitlines()[-1]))
        rows.append(
            {
                "backend": backend,
                "empty_cache_s": float(np.median(cold)),
                "warm_cache_s": float(np.median(warm)),
            }
        )
    return rows


def format_compile_table(rows: list[dict[str, float | str]]) -> str:
    """The Markdown table of the first-step compile times."""
    headers = ("backend", "first env step, empty numba cache [s]", "first env step, warm cache [s]")
    table = [
        [row["backend"], f"{row['empty_cache_s']:.1f}", f"{row['warm_cache_s']:.1f}"]
        for row in rows
    ]
    return markdown_table(headers, table, ["left", "right", "right"])

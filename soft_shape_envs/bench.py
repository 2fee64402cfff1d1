"""``softarm bench env``: env throughput with each physics backend against a bare
PyElastica loop of the same rod; ``softarm bench vector``: the native vector env (both
backends) against gymnasium's Sync/AsyncVectorEnv.

Both are measured in the same process, interleaved, repeated; the table gives medians
and the spread (min-max) over repeats. Not a test: the machine is shared and noisy,
so read the ratio, not the absolute numbers.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

import numpy as np

from soft_shape_envs.arm_shape_v0 import SoftArmShapeEnv
from soft_shape_envs.config import PHYSICS_BACKENDS, PhysicsBackend, RodConfig
from soft_shape_envs.physics import bare_pyelastica_loop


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
    lines = [
        "| elements | fused env steps/s | fused env us/substep (spread) | reference env "
        "us/substep (spread) | bare PyElastica us/substep (spread) | fused speed-up | "
        "reference env overhead |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for row in rows:
        cells = [
            f"{row[f'{name}_us_per_substep']:.1f} ({row[f'{name}_us_spread']:.1f})"
            for name in ("fused", "pyelastica", "bare")
        ]
        lines.append(
            f"| {row['n_elements']:.0f} | {row['fused_env_steps_per_s']:.0f} | "
            + " | ".join(cells)
            + f" | {row['fused_speedup']:.2f}x | {row['reference_overhead_pct']:+.1f} % |"
        )
    return "\n".join(lines)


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
    import gymnasium as gym
    from gymnasium.vector import AutoresetMode

    import soft_shape_envs  # noqa: F401  (registers the env id)

    rows: list[dict[str, float | None]] = []
    for n_elements in element_counts:
        for k in num_envs:
            kwargs: dict[str, Any] = {"n_elements": n_elements, "target": "tip"}
            same_step: dict[str, Any] = {"autoreset_mode": AutoresetMode.SAME_STEP}
            envs: dict[str, Any] = {
                "native": gym.make_vec(
                    "SoftArmShape-v0", k, vectorization_mode="vector_entry_point", **kwargs
                ),
                "reference": gym.make_vec(
                    "SoftArmShape-v0",
                    k,
                    vectorization_mode="vector_entry_point",
                    physics_backend="pyelastica",
                    **kwargs,
                ),
                "sync": gym.make_vec(
                    "SoftArmShape-v0",
                    k,
                    vectorization_mode="sync",
                    vector_kwargs=same_step,
                    **kwargs,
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
            actions = np.random.default_rng(0).uniform(-0.05, 0.05, (k, 10)).astype(np.float32)
            steps = max(2, env_steps // k)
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
            for env in envs.values():
                env.close()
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
            rows.append(row)
    return rows


def format_vector_table(rows: list[dict[str, float | None]]) -> str:
    def rate(row: dict[str, float | None], name: str) -> str:
        value, spread = row[f"{name}_steps_per_s"], row[f"{name}_spread"]
        return "-" if value is None or spread is None else f"{value:.0f} ({spread:.0f})"

    def ratio(value: float | None) -> str:
        return "-" if value is None else f"{value:.2f}x"

    lines = [
        "| elements | K | native fused steps/s (spread) | native reference | SyncVectorEnv | "
        "AsyncVectorEnv | fused / reference | native / sync | native / async |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for row in rows:
        lines.append(
            f"| {row['n_elements']:.0f} | {row['num_envs']:.0f} | {rate(row, 'native')} | "
            f"{rate(row, 'reference')} | {rate(row, 'sync')} | {rate(row, 'async')} | "
            f"{ratio(row['fused_over_reference'])} | {ratio(row['native_over_sync'])} | "
            f"{ratio(row['native_over_async'])} |"
        )
    return "\n".join(lines)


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
    lines = [
        "| backend | first env step, empty numba cache [s] | first env step, warm cache [s] |",
        "|---|---:|---:|",
    ]
    for row in rows:
        lines.append(
            f"| {row['backend']} | {row['empty_cache_s']:.1f} | {row['warm_cache_s']:.1f} |"
        )
    return "\n".join(lines)

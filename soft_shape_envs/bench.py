"""``softarm bench env``: env throughput against a bare PyElastica loop of the same rod;
``softarm bench vector``: the native vector env against gymnasium's Sync/AsyncVectorEnv.

Both are measured in the same process, interleaved, repeated; the table gives medians
and the spread (min-max) over repeats. Not a test: the machine is shared and noisy,
so read the ratio, not the absolute numbers.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from soft_shape_envs.arm_shape_v0 import SoftArmShapeEnv
from soft_shape_envs.config import RodConfig
from soft_shape_envs.physics import bare_pyelastica_loop


def bench_env(
    element_counts: tuple[int, ...] = (20, 50, 100), repeats: int = 7, steps: int = 20
) -> list[dict[str, float]]:
    """One row per element count: env and bare-loop cost per substep, overhead."""
    rows = []
    for n_elements in element_counts:
        config = RodConfig(n_elements=n_elements)
        env = SoftArmShapeEnv(rod_config=config)
        env.reset(seed=0)
        action = np.full(10, 0.02, np.float32)
        env.step(action)  # warm up
        bare_loop = bare_pyelastica_loop(config, 100)  # warm up
        env_times, bare_times = [], []
        for _ in range(repeats):
            start = time.perf_counter()
            for _ in range(steps):
                env.step(action)
            env_times.append((time.perf_counter() - start) / steps)
            bare_times.append(
                bare_pyelastica_loop(config, steps * config.substeps_per_control)
                * config.substeps_per_control
            )
        env.close()
        env_step = np.array(env_times)
        bare_step = np.array(bare_times)
        substeps = config.substeps_per_control
        rows.append(
            {
                "n_elements": n_elements,
                "env_steps_per_s": float(np.median(1.0 / env_step)),
                "env_us_per_substep": float(np.median(env_step) / substeps * 1e6),
                "env_us_spread": float((env_step.max() - env_step.min()) / substeps * 1e6),
                "bare_us_per_substep": float(np.median(bare_step) / substeps * 1e6),
                "bare_us_spread": float((bare_step.max() - bare_step.min()) / substeps * 1e6),
                "overhead_pct": float((np.median(env_step / bare_step) - 1.0) * 100.0),
            }
        )
        del bare_loop
    return rows


def format_env_table(rows: list[dict[str, float]]) -> str:
    lines = [
        "| elements | env steps/s | env us/substep (spread) | bare PyElastica us/substep "
        "(spread) | env overhead |",
        "|---:|---:|---:|---:|---:|",
    ]
    for row in rows:
        lines.append(
            f"| {row['n_elements']:.0f} | {row['env_steps_per_s']:.0f} | "
            f"{row['env_us_per_substep']:.1f} ({row['env_us_spread']:.1f}) | "
            f"{row['bare_us_per_substep']:.1f} ({row['bare_us_spread']:.1f}) | "
            f"{row['overhead_pct']:+.1f} % |"
        )
    return "\n".join(lines)


def time_physics_substeps(config: RodConfig, n_substeps: int, repeats: int) -> list[float]:
    """Wall times [s] of ``n_substeps`` PositionVerlet steps of the env's arm, per repeat
    (a fresh rest state each time, a constant small torque)."""
    from soft_shape_envs.actuation import SplineTorqueMap
    from soft_shape_envs.physics import ArmSimulator

    sim = ArmSimulator(config)
    torque_map = SplineTorqueMap(config.n_elements, config.length_m, 40.0)
    sim.advance(1)  # warm up
    times = []
    for _ in range(repeats):
        sim.reset()
        torque_map.element_torques(np.full(10, 0.5), sim.element_torques)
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
    """Env steps per second of the native vector env against gymnasium's
    ``SyncVectorEnv`` and ``AsyncVectorEnv`` of the single env, measured in the same run.

    Every vector env is built by ``gym.make_vec`` (what a user calls) with SAME_STEP
    autoreset, the tip task and the same actions. Each repeat times the three in turn
    (interleaved, so machine load hits them alike) over ``max(2, env_steps // K)``
    vector steps. ``AsyncVectorEnv`` starts one process per sub-env (with shared
    memory for the observations), so it only runs for ``K <= async_max_envs``.

    Returns:
        One row per (elements, K): median env steps/s and spread (min-max over
        repeats) of each, and the median per-repeat ratios native / sync and native /
        async.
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
            for name in ("native", "sync", "async"):
                if name in rates:
                    values = np.array(rates[name])
                    row[f"{name}_steps_per_s"] = float(np.median(values))
                    row[f"{name}_spread"] = float(values.max() - values.min())
                else:
                    row[f"{name}_steps_per_s"] = row[f"{name}_spread"] = None
            native = np.array(rates["native"])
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
        "| elements | K | native steps/s (spread) | SyncVectorEnv | AsyncVectorEnv | "
        "native / sync | native / async |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for row in rows:
        lines.append(
            f"| {row['n_elements']:.0f} | {row['num_envs']:.0f} | {rate(row, 'native')} | "
            f"{rate(row, 'sync')} | {rate(row, 'async')} | {ratio(row['native_over_sync'])} | "
            f"{ratio(row['native_over_async'])} |"
        )
    return "\n".join(lines)

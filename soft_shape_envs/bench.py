"""``softarm bench env``: env throughput against a bare PyElastica loop of the same rod.

Both are measured in the same process, interleaved, repeated; the table gives medians
and the spread (min-max) over repeats. Not a test: the machine is shared and noisy,
so read the ratio, not the absolute numbers.
"""

from __future__ import annotations

import time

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

"""The fused backend on several threads: bitwise the same as one thread and as the
reference backend, and the thread-count setting's rule and errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import gymnasium as gym
import numba
import pytest

from soft_shape_envs import physics
from soft_shape_envs.config import RodConfig
from soft_shape_envs.physics import ArmSimulator, default_physics_threads

# Three threads even on a smaller machine (numba's pool may exceed the cores), numpy's
# AVX512 paths off so that the reference backend is bitwise comparable too.
THREADED_SCRIPT = """
import json
import numba
import numpy as np
from dataclasses import replace
from soft_shape_envs.config import RodConfig
from soft_shape_envs.physics import ArmSimulator

config = RodConfig(n_elements=10, gravity=True)
n_arms = 5
sims = {str(t): ArmSimulator(config, n_arms, physics_threads=t) for t in (1, 2, 3)}
sims["reference"] = ArmSimulator(replace(config, physics_backend="pyelastica"), n_arms)
rng = np.random.default_rng(0)
bias = rng.uniform(-80.0, 80.0, (n_arms, 3, 1))
for step in range(12):
    # a different torque on every rod, rods 1 and 3 reset half way
    density = bias + rng.uniform(-20.0, 20.0, (n_arms, 3, 10))
    torques = density * config.element_length_m
    for sim in sims.values():
        if step == 6:
            sim.reset([1, 3])
        sim.element_torques[...] = torques
        sim.advance(100)
def bits(sim):
    states = [sim.state(k) for k in range(n_arms)]
    return [
        np.stack([getattr(s, name) for s in states]).view(np.uint64)
        for name in ("positions_m", "directors", "velocities_m_per_s", "omegas_rad_per_s")
    ]
one = bits(sims["1"])
equal = {
    name: all(np.array_equal(a, b) for a, b in zip(bits(sim), one))
    for name, sim in sims.items()
}
tips = np.stack([sims["1"].state(k).positions_m[:, -1] for k in range(n_arms)])
print(json.dumps({
    "equal_to_one_thread": equal,
    "threads": {name: sim.physics_threads for name, sim in sims.items()},
    "layer": numba.threading_layer(),
    "tip_spread_m": float(np.ptp(tips[:, 0])),
}))
"""


def test_threads_are_bitwise_one_thread_and_the_reference():
    environment = {
        **os.environ,
        "NUMBA_NUM_THREADS": "3",
        "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
    }
    result = subprocess.run(
        [sys.executable, "-c", THREADED_SCRIPT], env=environment, capture_output=True, text=True
    )
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout.strip().splitlines()[-1])
    assert report["threads"] == {"1": 1, "2": 2, "3": 3, "reference": 1}
    assert report["layer"] in ("omp", "tbb", "workqueue")  # a parallel layer really ran
    # positions, directors, velocities and angular velocities of every rod, to the bit
    assert report["equal_to_one_thread"] == {"1": True, "2": True, "3": True, "reference": True}
    assert report["tip_spread_m"] > 0.02  # the rods differ: rods were not mixed up unseen


def test_thread_count_is_checked_with_clear_errors():
    config = RodConfig(n_elements=5)
    limit = physics.physics_thread_limit()
    assert limit == numba.config.NUMBA_NUM_THREADS
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(ValueError, match="physics_threads must be a positive integer"):
            ArmSimulator(config, 2, physics_threads=bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=rf"physics_threads={limit + 1}.*NUMBA_NUM_THREADS"):
        ArmSimulator(config, 2, physics_threads=limit + 1)
    with pytest.raises(ValueError, match="physics_threads"):
        gym.make_vec(
            "SoftArmShape-v0", 2, vectorization_mode="vector_entry_point", physics_threads=0
        )
    venv = gym.make_vec(
        "SoftArmShape-v0",
        2,
        vectorization_mode="vector_entry_point",
        n_elements=5,
        physics_threads=limit,
    )
    assert venv.unwrapped._sim.physics_threads == limit
    venv.close()


def test_default_thread_count_follows_the_documented_rule(monkeypatch):
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    cores = numba.get_num_threads()
    assert default_physics_threads(1) == 1  # the single env
    assert default_physics_threads(7) == 1  # a small block
    assert default_physics_threads(8) == min(2, cores)
    assert default_physics_threads(64) == min(16, cores)
    assert ArmSimulator(RodConfig(n_elements=5), 1).physics_threads == 1
    monkeypatch.setenv("OMP_NUM_THREADS", "1")  # e.g. a Ray task of one CPU
    assert default_physics_threads(64) == 1
    monkeypatch.delenv("OMP_NUM_THREADS")
    # inside a process-pool worker the pool already uses the cores
    monkeypatch.setattr("multiprocessing.parent_process", lambda: object())
    assert default_physics_threads(64) == 1

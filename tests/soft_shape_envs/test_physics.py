"""The fused physics backend against PyElastica's own stepper (the reference backend).

Both step the same memory block; the fused one runs every substep of a control step
in one numba call. They must give the same trajectories (1e-12 m here, about 1e-15 m
measured), through the single env and the native vector env alike.
"""

from __future__ import annotations

import os
import subprocess
import sys
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from soft_shape_envs import physics
from soft_shape_envs.config import RodConfig
from soft_shape_envs.physics import ArmSimulator, PhysicsBackendError, PlainPyElasticaArm

CUSTOM = np.array([[0.0, 0.05 * k, 0.2 * k] for k in range(1, 6)])
BACKENDS = ("fused", "pyelastica")
TOLERANCE_M = 1e-12
# every target kind, each with a damping model and gravity setting, so that both
# damping models and both gravity settings are covered twice or more
CASES = [
    ("tip", "analytical_linear", False),
    ("C", "uniform", True),
    ("S", "analytical_linear", True),
    ("U", "uniform", False),
    ("random", "analytical_linear", False),
    ("custom", "uniform", True),
]


def _target(kind: str) -> Any:
    return CUSTOM if kind == "custom" else kind


def _arm_states(env: Any) -> tuple[np.ndarray, np.ndarray]:
    """(K, 3, n + 1) positions and (K, 3, 3, n) directors of every arm of an env."""
    sim = env.unwrapped._sim
    states = [sim.state(k) for k in range(sim.n_arms)]
    return (
        np.stack([s.positions_m for s in states]),
        np.stack([s.directors for s in states]),
    )


@pytest.mark.parametrize(("kind", "damping_model", "gravity"), CASES)
def test_single_env_fused_equals_reference_over_an_episode(kind, damping_model, gravity):
    kwargs = {
        "target": _target(kind),
        "n_elements": 10,
        "damping_model": damping_model,
        "gravity": gravity,
    }
    envs = {b: gym.make("SoftArmShape-v0", physics_backend=b, **kwargs) for b in BACKENDS}
    assert envs["fused"].unwrapped._sim.backend == "fused"
    assert envs["pyelastica"].unwrapped._sim.backend == "pyelastica"
    first = {b: env.reset(seed=5) for b, env in envs.items()}
    np.testing.assert_array_equal(
        first["fused"][0]["desired_goal"], first["pyelastica"][0]["desired_goal"]
    )
    rng = np.random.default_rng(1)
    bias = rng.uniform(-0.3, 0.3, 10)
    worst_position = worst_director = worst_obs = 0.0
    steps = 0
    truncated = False
    while not truncated:  # the registration's 300 steps
        action = (bias + rng.uniform(-0.1, 0.1, 10)).astype(np.float32)
        results = {b: env.step(action) for b, env in envs.items()}
        (obs_f, reward_f, term_f, truncated, info_f) = results["fused"]
        (obs_r, reward_r, term_r, trunc_r, info_r) = results["pyelastica"]
        assert (term_f, truncated) == (term_r, trunc_r) and not term_f
        positions_f, directors_f = _arm_states(envs["fused"])
        positions_r, directors_r = _arm_states(envs["pyelastica"])
        worst_position = max(worst_position, float(np.abs(positions_f - positions_r).max()))
        worst_director = max(worst_director, float(np.abs(directors_f - directors_r).max()))
        worst_obs = max(worst_obs, float(np.abs(obs_f["observation"] - obs_r["observation"]).max()))
        assert reward_f == pytest.approx(reward_r, abs=1e-9)
        assert info_f["time_s"] == info_r["time_s"]
        steps += 1
    assert steps == 300
    assert worst_position <= TOLERANCE_M and worst_director <= TOLERANCE_M
    assert worst_obs <= 1e-6  # float32 observations: at most one float32 ulp apart
    # the arm really moved (else the comparison would be vacuous)
    assert np.linalg.norm(positions_f[0, :, -1] - [0.0, 0.0, 1.0]) > 0.1
    for env in envs.values():
        env.close()


@pytest.mark.parametrize(("kind", "damping_model", "gravity"), CASES)
def test_vector_env_fused_equals_reference_with_reset_and_divergence(kind, damping_model, gravity):
    """K = 4 arms: a user reset of one sub-env and a blow-up of another (which the
    vector env terminates and resets alone) hit both backends alike."""
    kwargs = {
        "target": _target(kind),
        "n_elements": 10,
        "damping_model": damping_model,
        "gravity": gravity,
        # action 1 on arm 2 blows it up within a step; the others get up to 300 N*m/m
        "max_torque_density": 1e8,
        "max_episode_steps": 40,
    }
    envs = {
        b: gym.make_vec(
            "SoftArmShape-v0",
            num_envs=4,
            vectorization_mode="vector_entry_point",
            physics_backend=b,
            **kwargs,
        )
        for b in BACKENDS
    }
    for env in envs.values():
        env.reset(seed=3)
    rng = np.random.default_rng(2)
    bias = rng.uniform(-2e-6, 2e-6, (4, 10))
    worst = 0.0
    diverged_steps = []
    for step in range(60):  # truncation autoresets every sub-env at step 40
        actions = (bias + rng.uniform(-1e-6, 1e-6, (4, 10))).astype(np.float32)
        if step == 12:
            actions[2] = 1.0
        if step == 20:
            mask = np.array([False, True, False, False])
            for env in envs.values():
                env.reset(seed=[None, 9, None, None], options={"reset_mask": mask})
        results = {b: env.step(actions) for b, env in envs.items()}
        _, rewards_f, term_f, trunc_f, info_f = results["fused"]
        _, rewards_r, term_r, trunc_r, info_r = results["pyelastica"]
        np.testing.assert_array_equal(term_f, term_r)
        np.testing.assert_array_equal(trunc_f, trunc_r)
        np.testing.assert_array_equal(info_f["time_s"], info_r["time_s"])
        if term_f.any():
            diverged_steps.append((step, np.flatnonzero(term_f).tolist()))
        positions_f, directors_f = _arm_states(envs["fused"])
        positions_r, directors_r = _arm_states(envs["pyelastica"])
        worst = max(
            worst,
            float(np.abs(positions_f - positions_r).max()),
            float(np.abs(directors_f - directors_r).max()),
        )
        np.testing.assert_allclose(rewards_f, rewards_r, rtol=0, atol=1e-9)
    assert diverged_steps == [(12, [2])]
    assert worst <= TOLERANCE_M
    # the arms moved: the comparison is not between two resting rods
    assert np.abs(positions_f[:, :, -1] - [0.0, 0.0, 1.0]).max() > 1e-3
    for env in envs.values():
        env.close()


def test_fused_and_reference_are_bitwise_equal_without_numpy_avx512():
    """The remaining 1e-15 m differences come from numpy's AVX512 ``np.power`` in the
    reference damper; with those code paths off the backends agree to the last bit."""
    script = """
import numpy as np
from dataclasses import replace
from soft_shape_envs.config import RodConfig
from soft_shape_envs.physics import ArmSimulator
config = RodConfig(n_elements=20)
sims = [ArmSimulator(replace(config, physics_backend=b), 2) for b in ("fused", "pyelastica")]
rng = np.random.default_rng(0)
for _ in range(20):
    torques = rng.uniform(20, 60, (2, 3, 20)) * config.element_length_m
    torques[:, 2] = 0.0
    for sim in sims:
        sim.element_torques[...] = torques
        sim.advance(100)
a, b = (sim.state(1) for sim in sims)
assert np.abs(a.positions_m[:, -1] - [0, 0, 1]).max() > 0.02
print(np.array_equal(a.positions_m, b.positions_m) and np.array_equal(a.directors, b.directors))
"""
    environment = {**os.environ, "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR"}
    result = subprocess.run(
        [sys.executable, "-c", script], env=environment, capture_output=True, text=True
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "True"


def test_single_env_reference_backend_is_plain_pyelastica_to_the_bit():
    """The single env steps a block of one rod; with the reference backend its arm is
    the rod a PyElastica user sets up, bit for bit (the trajectories of earlier
    releases, which stepped that rod)."""
    config = RodConfig(n_elements=10, gravity=True, physics_backend="pyelastica")
    env = gym.make("SoftArmShape-v0", rod_config=config, target="C")
    env.reset(seed=0)
    plain = PlainPyElasticaArm(config)
    torque_map = env.unwrapped._torque_map
    rng = np.random.default_rng(4)
    for _ in range(50):
        action = rng.uniform(-0.3, 0.3, 10).astype(np.float32)
        env.step(action)
        torque_map.element_torques(np.asarray(action, np.float64), plain.element_torques)
        plain.advance(config.substeps_per_control)
    ours, theirs = env.unwrapped._sim.state(0), plain.state()
    np.testing.assert_array_equal(ours.positions_m, theirs.positions_m)
    np.testing.assert_array_equal(ours.directors, theirs.directors)
    np.testing.assert_array_equal(ours.velocities_m_per_s, theirs.velocities_m_per_s)
    assert np.abs(ours.positions_m[:2, -1]).max() > 0.02


def test_backend_is_an_env_argument_with_clear_errors(monkeypatch):
    with pytest.raises(ValueError, match="physics_backend"):
        gym.make("SoftArmShape-v0", physics_backend="numpy")
    with pytest.raises(ValueError, match="physics_backend"):
        RodConfig(physics_backend="cuda")  # type: ignore[arg-type]
    monkeypatch.setattr(physics, "PYELASTICA_VERSION", "0.3.2")
    with pytest.raises(PhysicsBackendError, match=r"0\.3\.2.*physics_backend='pyelastica'"):
        ArmSimulator(RodConfig(n_elements=5))
    # the reference backend does not depend on the fused code's version support
    reference = ArmSimulator(RodConfig(n_elements=5, physics_backend="pyelastica"))
    assert reference.backend == "pyelastica"


def test_benchmarks_time_both_backends_and_format_their_tables():
    from soft_shape_envs.bench import bench_env, bench_vector, format_env_table, format_vector_table

    rows = bench_env((5,), repeats=2, steps=2)
    assert [row["n_elements"] for row in rows] == [5]
    for name in ("fused", "pyelastica", "bare"):
        assert rows[0][f"{name}_us_per_substep"] > 0
    assert rows[0]["fused_speedup"] > 0
    assert len(format_env_table(rows).splitlines()) == 3
    vector_rows = bench_vector((2,), (5,), repeats=1, env_steps=4, async_max_envs=0)
    assert vector_rows[0]["reference_steps_per_s"] is not None
    assert vector_rows[0]["async_steps_per_s"] is None
    assert "| 5 | 2 |" in format_vector_table(vector_rows)


def test_thread_benchmark_compares_each_thread_count_with_the_first():
    from soft_shape_envs.bench import bench_threads, format_threads_table

    threads = (1, min(2, physics.physics_thread_limit()))
    rows = bench_threads(threads, num_envs=(3,), element_counts=(5,), repeats=2, env_steps=6)
    assert [(row["num_envs"], row["threads"]) for row in rows] == [(3, t) for t in threads]
    first = rows[0]
    assert first["env_speedup"] == first["physics_speedup"] == first["physics_efficiency"] == 1.0
    for row in rows:
        assert row["env_steps_per_s"] > 0 and row["physics_us_per_rod_substep"] > 0
        efficiency = row["physics_speedup"] / row["threads"]
        assert row["physics_efficiency"] == pytest.approx(efficiency)
    table = format_threads_table(rows).splitlines()
    assert len(table) == 2 + len(threads) and table[2].startswith("| 5 | 3 | 1 |")
    with pytest.raises(ValueError, match="threads"):
        bench_threads(())

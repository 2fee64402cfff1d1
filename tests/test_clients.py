"""Client libraries at their defaults: TorchRL's ``GymEnv``, Gymnasium's JSON spec and
Minari's ``DataCollector`` / ``recover_environment`` (all real, in the ``[dev]`` extra)."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.registration import EnvSpec

import soft_shape_envs  # noqa: F401  (registers the envs)
from soft_shape_envs.config import RodConfig
from soft_shape_envs.settings import EnvSettings

CUSTOM = np.array([[0.02 * k, 0.0, 0.2 * k] for k in range(1, 6)])
"""A (5, 3) array target [m], as a user passes it."""


def test_torchrl_gym_env_at_its_defaults_passes_check_env_specs() -> None:
    from torchrl.envs import GymEnv
    from torchrl.envs.utils import check_env_specs

    # GymEnv first tries gym.make(..., frameskip=1) and drops it only on a TypeError
    env = GymEnv("soft_shape_envs:SoftArmShape-v0", n_elements=5)
    check_env_specs(env)
    rollout = env.rollout(4)
    step = rollout["next"]
    achieved, desired = step["achieved_goal"].numpy(), step["desired_goal"].numpy()
    np.testing.assert_allclose(desired, np.tile([0.1, 0.2, 0.3], (4, 1)), atol=1e-7)
    actions = np.clip(rollout["action"].numpy().astype(np.float64), -1.0, 1.0)
    expected = -((achieved - desired.astype(np.float64)) ** 2).sum(axis=1)
    expected -= 1e-4 * (actions**2).sum(axis=1)
    np.testing.assert_allclose(step["reward"].numpy()[:, 0], expected, rtol=1e-5)
    env.close()


def _rebuilt_target(spec: EnvSpec) -> np.ndarray:
    env = gym.make(spec)
    try:
        return np.asarray(env.unwrapped.target.points_m)
    finally:
        env.close()


def test_a_custom_array_target_leaves_a_json_spec_that_rebuilds_the_env() -> None:
    env = gym.make("SoftArmShape-v0", target=CUSTOM, n_elements=5)
    spec = env.spec
    assert spec.kwargs["target"] == CUSTOM.tolist()  # nested lists, not an array
    restored = EnvSpec.from_json(spec.to_json())
    assert restored.kwargs == spec.kwargs and restored.max_episode_steps == 300
    np.testing.assert_array_equal(_rebuilt_target(restored), CUSTOM)
    np.testing.assert_array_equal(_rebuilt_target(spec), CUSTOM)  # gym.make(env.spec)
    env.close()


def test_a_settings_object_is_stored_in_the_spec_as_its_keywords() -> None:
    settings = EnvSettings(target=CUSTOM, ctrl_cost_weight=0.0, rod_config=RodConfig(n_elements=5))
    env = gym.make("SoftArmShape-v0", settings=settings, gravity=True)
    kwargs = env.spec.kwargs
    assert kwargs == {
        "target": CUSTOM.tolist(),
        "ctrl_cost_weight": 0.0,
        "n_elements": 5,
        "gravity": True,
    }
    rebuilt = gym.make(EnvSpec.from_json(env.spec.to_json()))
    assert rebuilt.unwrapped.settings == env.unwrapped.settings
    assert rebuilt.unwrapped.rod_config.gravity
    for made in (env, rebuilt):
        made.close()


def test_the_vector_env_spec_is_json_too() -> None:
    envs = gym.make_vec(
        "SoftArmShape-v0",
        num_envs=2,
        vectorization_mode="vector_entry_point",
        target=CUSTOM,
        n_elements=5,
    )
    restored = EnvSpec.from_json(envs.spec.to_json())
    assert restored.kwargs["target"] == CUSTOM.tolist()
    envs.close()


def test_minari_recovers_the_env_with_its_custom_target(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import minari
    from minari import DataCollector

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "datasets"))
    env = DataCollector(gym.make("SoftArmShape-v0", target=CUSTOM, n_elements=5))
    rng = np.random.default_rng(0)
    for seed in (0, 1):
        env.reset(seed=seed)
        for _ in range(3):
            env.step(rng.uniform(-0.5, 0.5, 10).astype(np.float32))
    env.create_dataset(
        dataset_id="softarm/custom-target-v0",
        algorithm_name="uniform random actions",
        author="soft-shape-envs tests",
        author_email="tests@example.org",
        code_permalink="tests/test_clients.py",
        description="three steps on a (5, 3) array target",
    )
    env.close()

    dataset = minari.load_dataset("softarm/custom-target-v0")
    recovered = dataset.recover_environment()
    np.testing.assert_array_equal(recovered.unwrapped.target.points_m, CUSTOM)
    # the recovered env replays the recorded episodes exactly
    for seed, episode in zip((0, 1), dataset.iterate_episodes(), strict=True):
        obs, _ = recovered.reset(seed=seed)
        replayed = [obs["observation"]]
        for action in episode.actions:
            obs, *_ = recovered.step(action)
            replayed.append(obs["observation"])
        np.testing.assert_array_equal(np.array(replayed), episode.observations["observation"])
        np.testing.assert_array_equal(
            episode.observations["desired_goal"][0], CUSTOM.ravel().astype(np.float32)
        )
    recovered.close()

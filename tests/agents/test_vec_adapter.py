"""SB3 adapters of the native vector env: conventions, process split, PPO smoke test."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv

from agents.rl import _vec_env, make_env, make_native_vec_env
from agents.vec_adapter import GymnasiumVecEnvAdapter, ProcessSplitVecEnv

torch.set_num_threads(1)

ENV_KWARGS = {"n_elements": 5, "max_episode_steps": 6}


def test_adapter_matches_dummy_vec_env_of_single_envs_including_autoreset():
    ours = make_native_vec_env("random", ENV_KWARGS, 3)
    reference = make_vec_env(
        make_env, n_envs=3, env_kwargs={"target": "random", "env_kwargs": ENV_KWARGS}
    )
    assert isinstance(reference, DummyVecEnv)
    ours.seed(5)
    reference.seed(5)
    obs, ref_obs = ours.reset(), reference.reset()
    for key in ref_obs:
        np.testing.assert_array_equal(obs[key], ref_obs[key])
    rng = np.random.default_rng(0)
    done_steps = 0
    for _ in range(14):
        actions = rng.uniform(-0.5, 0.5, (3, 10)).astype(np.float32)
        obs, rewards, dones, infos = ours.step(actions)
        ref_obs, ref_rewards, ref_dones, ref_infos = reference.step(actions)
        for key in ref_obs:
            np.testing.assert_array_equal(obs[key], ref_obs[key])
        np.testing.assert_array_equal(rewards, ref_rewards)
        np.testing.assert_array_equal(dones, ref_dones)
        for info, ref_info in zip(infos, ref_infos, strict=True):
            assert set(info) == set(ref_info)
            if "episode" in ref_info:  # Monitor's episode statistics
                assert info["episode"]["r"] == pytest.approx(ref_info["episode"]["r"], abs=1e-5)
                assert info["episode"]["l"] == ref_info["episode"]["l"]
            if "terminal_observation" in ref_info:
                done_steps += 1
                assert info["TimeLimit.truncated"] is True
                for key, value in ref_info["terminal_observation"].items():
                    np.testing.assert_array_equal(info["terminal_observation"][key], value)
            assert info["tracking_error_m"] == ref_info["tracking_error_m"]
    assert done_steps == 6  # three envs truncated at steps 6 and 12
    ours.close()
    reference.close()


def test_adapter_rejects_next_step_autoreset():
    venv = gym.make_vec("CartPole-v1", num_envs=2, vectorization_mode="sync")
    with pytest.raises(ValueError, match="SAME_STEP"):
        GymnasiumVecEnvAdapter(venv)


def test_process_split_equals_one_native_batch():
    kwargs: dict[str, Any] = {"n_elements": 5, "max_episode_steps": 4}
    split = ProcessSplitVecEnv(
        [lambda: make_native_vec_env("C", kwargs, 1), lambda: make_native_vec_env("C", kwargs, 2)]
    )
    native = make_native_vec_env("C", kwargs, 3)
    try:
        assert split.num_envs == 3
        assert split.get_attr("max_torque_density") == [1000.0] * 3
        assert split.observation_space == native.observation_space
        assert split.observation_space["observation"].shape == (118,)
        split.seed(0)
        native.seed(0)
        np.testing.assert_array_equal(split.reset()["observation"], native.reset()["observation"])
        rng = np.random.default_rng(1)
        for _ in range(5):
            actions = rng.uniform(-1, 1, (3, 10)).astype(np.float32)
            obs, rewards, dones, infos = split.step(actions)
            ref_obs, ref_rewards, ref_dones, ref_infos = native.step(actions)
            np.testing.assert_array_equal(obs["observation"], ref_obs["observation"])
            np.testing.assert_array_equal(rewards, ref_rewards)
            np.testing.assert_array_equal(dones, ref_dones)
            assert [set(i) for i in infos] == [set(i) for i in ref_infos]
    finally:
        split.close()
        native.close()


def test_ppo_trains_on_the_native_vector_env_and_sees_its_episodes():
    env = _vec_env("S", ENV_KWARGS, 4, seed=0, vector="native")
    try:
        model = PPO(
            "MultiInputPolicy",
            env,
            n_steps=16,
            batch_size=32,
            n_epochs=1,
            policy_kwargs={"net_arch": [16]},
            seed=0,
            device="cpu",
        )
        model.learn(256)
        assert model.num_timesteps == 256
        assert len(model.ep_info_buffer) > 0  # the adapter reports finished episodes
        action, _ = model.predict(env.reset(), deterministic=True)
        assert action.shape == (4, 10)
    finally:
        env.close()

"""SB3's hindsight relabelling at its defaults on the goal-conditioned task."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import soft_shape_envs  # noqa: F401  (registers the env)


def test_compute_reward_takes_every_info_form_sb3_and_robotics_pass():
    env = gym.make("SoftArmShape-v0", target="random", n_elements=5)
    obs, _ = env.reset(seed=0)
    obs, reward, _, _, info = env.step(env.action_space.sample())
    unwrapped = env.unwrapped
    achieved, desired = obs["achieved_goal"], obs["desired_goal"]
    assert unwrapped.compute_reward(achieved, desired, info) == pytest.approx(reward)
    tracking = info["reward_tracking"]
    for no_ctrl in (None, {}, [{}], np.array([{}], dtype=object)):
        got = unwrapped.compute_reward(achieved, desired, no_ctrl)
        assert np.asarray(got).ravel()[0] == pytest.approx(tracking)
    batch = np.stack([achieved, desired])
    goals = np.stack([desired, desired])
    mixed = unwrapped.compute_reward(batch, goals, [info, {}])
    assert mixed[0] == pytest.approx(reward)  # the step's own info: both terms
    assert mixed[1] == 0.0  # on its goal, and no control term to add


def test_sb3_sac_with_her_replay_buffer_at_its_defaults_trains_on_random_targets():
    from stable_baselines3 import SAC, HerReplayBuffer

    env = gym.make("SoftArmShape-v0", target="random", n_elements=5, max_episode_steps=20)
    model = SAC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,  # defaults: future, 4 goals, no info copy
        learning_starts=40,
        batch_size=32,
        policy_kwargs={"net_arch": [16]},
        seed=0,
    )
    model.learn(120)
    buffer = model.replay_buffer
    assert isinstance(buffer, HerReplayBuffer) and not buffer.copy_info_dict
    assert buffer.size() == 120
    # relabelled samples carry the tracking reward of the relabelled goal
    sample = buffer.sample(64)
    rewards = sample.rewards.cpu().numpy().ravel()
    achieved = sample.next_observations["achieved_goal"].cpu().numpy()
    desired = sample.next_observations["desired_goal"].cpu().numpy()
    expected = -np.sum((achieved - desired) ** 2, axis=-1)
    relabelled = np.isclose(rewards, expected, atol=1e-5)
    assert relabelled.mean() > 0.5  # most samples are relabelled (n_sampled_goal = 4)

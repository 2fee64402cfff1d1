"""Perturbations of SoftArmShape-v0: each changes what it should, by the amount physics
or its definition gives, and nothing else; the vector env has them too."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from test_vector import assert_same

from soft_shape_envs.config import RodConfig
from soft_shape_envs.layout import OBSERVATION_LAYOUT
from soft_shape_envs.statics import steady_tracking_points

SMALL = {"n_elements": 10, "damping_model": "uniform"}  # uniform damping settles in ~1.5 s


def _settle(env: gym.Env, action: np.ndarray, steps: int) -> np.ndarray:
    """Hold ``action`` for ``steps`` control steps; the final (6, 3) tracking points."""
    env.reset(seed=0)
    for _ in range(steps):
        env.step(action)
    return env.unwrapped._sim.tracking()[0][0]


def test_stiffer_arm_bends_less_by_the_closed_form_statics():
    action = np.random.default_rng(0).uniform(-0.1, 0.1, 10).astype(np.float32)
    deflections = {}
    for factor in (1.0, 1.3):
        stiffness = factor * 1.0e7
        env = gym.make("SoftArmShape-v0", youngs_modulus_pa=stiffness, **SMALL)
        simulated = _settle(env, action, 400)
        config = RodConfig(youngs_modulus_pa=stiffness, **SMALL)
        predicted = steady_tracking_points(config, action.astype(np.float64), 1000.0)
        np.testing.assert_allclose(simulated, predicted, atol=2e-6)
        deflections[factor] = float(np.linalg.norm(simulated[-1] - [0.0, 0.0, 1.0]))
    assert deflections[1.0] > 0.05
    # linear range: 1.3x the stiffness, about 1/1.3 of the deflection
    assert deflections[1.3] / deflections[1.0] == pytest.approx(1 / 1.3, rel=0.05)


def test_payload_weight_compresses_the_arm_by_m_g_l_over_e_a():
    tips = {}
    for mass_kg in (0.0, 2.0):
        env = gym.make("SoftArmShape-v0", gravity=True, tip_mass_kg=mass_kg, **SMALL)
        tips[mass_kg] = _settle(env, np.zeros(10, np.float32), 300)[-1]
    config = RodConfig()
    axial_stiffness_n = config.youngs_modulus_pa * math.pi * config.radius_m**2
    expected_m = 2.0 * 9.81 * config.length_m / axial_stiffness_n  # 0.25 mm
    assert tips[0.0][2] - tips[2.0][2] == pytest.approx(expected_m, rel=0.01)
    np.testing.assert_allclose(tips[2.0][:2], 0.0, atol=1e-12)  # straight down, no sway


def test_payload_inertia_slows_the_arm_without_gravity_and_keeps_its_statics():
    action = np.full(10, 0.05, np.float32)
    early, late = {}, {}
    for mass_kg in (0.0, 0.5):
        env = gym.make("SoftArmShape-v0", tip_mass_kg=mass_kg, **SMALL)
        early[mass_kg] = _settle(env, action, 5)[-1]
        late[mass_kg] = _settle(env, action, 400)[-1]
    moved = {m: np.linalg.norm(tip - [0.0, 0.0, 1.0]) for m, tip in early.items()}
    assert moved[0.5] < 0.9 * moved[0.0]  # the heavier tip lags at 0.05 s
    np.testing.assert_allclose(late[0.5], late[0.0], atol=2e-6)  # same steady state


def test_observation_noise_is_seeded_and_leaves_goal_reward_and_info_alone():
    sigma = 1e-3
    kwargs = {"target": "random", **SMALL}
    clean = gym.make("SoftArmShape-v0", **kwargs)
    noisy = gym.make("SoftArmShape-v0", observation_noise_std=sigma, **kwargs)
    again = gym.make("SoftArmShape-v0", observation_noise_std=sigma, **kwargs)
    other = gym.make("SoftArmShape-v0", observation_noise_std=sigma, **kwargs)
    rng = np.random.default_rng(0)
    position_noise = []
    for episode in range(2):
        obs_c, info_c = clean.reset(seed=10 + episode)
        obs_n, info_n = noisy.reset(seed=10 + episode)
        obs_a, _ = again.reset(seed=10 + episode)
        obs_o, _ = other.reset(seed=99 + episode)
        # the noise does not consume np_random: the same random target is drawn
        np.testing.assert_array_equal(obs_n["desired_goal"], obs_c["desired_goal"])
        for _ in range(60):
            action = rng.uniform(-0.2, 0.2, 10).astype(np.float32)
            obs_c, reward_c, _, _, info_c = clean.step(action)
            obs_n, reward_n, _, _, info_n = noisy.step(action)
            obs_a, *_ = again.step(action)
            other.step(action)
            assert reward_n == reward_c
            assert info_n.keys() == info_c.keys()
            for key in info_c:
                np.testing.assert_array_equal(info_n[key], info_c[key])
            np.testing.assert_array_equal(obs_n["achieved_goal"], obs_c["achieved_goal"])
            np.testing.assert_array_equal(obs_n["observation"], obs_a["observation"])
            difference = obs_n["observation"].astype(np.float64) - obs_c["observation"]
            position_noise.append(difference[OBSERVATION_LAYOUT.slices["positions"]])
            action_block = OBSERVATION_LAYOUT.slices["previous_action"]
            np.testing.assert_array_equal(difference[action_block], 0.0)
    noise = np.concatenate(position_noise)
    assert noise.std() == pytest.approx(sigma, rel=0.05)
    assert abs(noise.mean()) < 0.1 * sigma
    # another seed, other noise
    assert not np.array_equal(obs_o["observation"], obs_a["observation"])


@pytest.mark.parametrize("delay", [1, 3])
def test_action_delay_shifts_the_response_by_exactly_k_steps(delay):
    actions = np.random.default_rng(1).uniform(-0.3, 0.3, (40, 10)).astype(np.float32)
    prompt = gym.make("SoftArmShape-v0", **SMALL)
    late = gym.make("SoftArmShape-v0", action_delay_steps=delay, **SMALL)
    prompt.reset(seed=0)
    obs, _ = late.reset(seed=0)
    rest = obs["achieved_goal"].copy()
    prompt_goals, late_goals = [], []
    for action in actions:
        prompt_goals.append(prompt.step(action)[0]["achieved_goal"])
        obs, _, _, _, info = late.step(action)
        late_goals.append(obs["achieved_goal"])
        # the observation's previous action is the command, not what the arm got
        previous = obs["observation"][OBSERVATION_LAYOUT.slices["previous_action"]]
        np.testing.assert_array_equal(previous, action)
    for step in range(delay):  # zero torque before the first action arrives
        np.testing.assert_allclose(late_goals[step], rest, atol=1e-9)
    np.testing.assert_allclose(
        np.array(late_goals[delay:]), np.array(prompt_goals[:-delay]), rtol=0, atol=1e-9
    )
    assert np.abs(np.array(prompt_goals) - rest).max() > 0.01  # the arm really moved
    # a reset forgets the pending actions
    late.reset(seed=0)
    np.testing.assert_allclose(late.step(actions[0])[0]["achieved_goal"], rest, atol=1e-9)


def test_vector_env_has_the_perturbations_of_the_single_env():
    kwargs = {
        "target": "random",
        "n_elements": 10,
        "gravity": True,
        "tip_mass_kg": 0.05,
        "observation_noise_std": 2e-3,
        "action_delay_steps": 2,
        "max_episode_steps": 25,
    }
    native = gym.make_vec(
        "SoftArmShape-v0", num_envs=3, vectorization_mode="vector_entry_point", **kwargs
    )
    reference = SyncVectorEnv(
        [lambda: gym.make("SoftArmShape-v0", **kwargs) for _ in range(3)],
        autoreset_mode=AutoresetMode.SAME_STEP,
    )
    assert_same(native.reset(seed=[1, 2, 3]), reference.reset(seed=[1, 2, 3]))
    rng = np.random.default_rng(5)
    for step in range(60):  # autoresets at 25 and 50
        actions = rng.uniform(-0.3, 0.3, (3, 10)).astype(np.float32)
        assert_same(native.step(actions), reference.step(actions))
        if step == 10:
            options = {"reset_mask": np.array([True, False, False])}
            ours = native.reset(seed=[7, None, None], options=options)
            assert_same(ours, reference.reset(seed=[7, None, None], options=dict(options)))
    native.close()
    reference.close()


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("observation_noise_std", -1e-3),
        ("observation_noise_std", float("nan")),
        ("observation_noise_std", "1mm"),
        ("action_delay_steps", -1),
        ("action_delay_steps", 1.5),
        ("action_delay_steps", True),
        ("tip_mass_kg", -0.1),
        ("tip_mass_kg", float("inf")),
    ],
)
def test_bad_perturbations_raise_value_errors_naming_them(name, value):
    with pytest.raises(ValueError, match=name):
        gym.make("SoftArmShape-v0", n_elements=5, **{name: value})
    with pytest.raises(ValueError, match=name):
        gym.make_vec(
            "SoftArmShape-v0",
            num_envs=2,
            vectorization_mode="vector_entry_point",
            n_elements=5,
            **{name: value},
        )


def test_random_targets_have_a_training_split_and_20_heldout_targets():
    from soft_shape_envs.targets import (
        HELDOUT_TARGET_STRIDE,
        heldout_target_ids,
        pool_target,
        split_target_id,
    )

    rng = np.random.default_rng(0)
    train_ids = [split_target_id("train", rng) for _ in range(2000)]
    assert all(i % HELDOUT_TARGET_STRIDE for i in train_ids)  # never a held-out id
    assert len(set(train_ids)) == 2000
    heldout = heldout_target_ids()
    assert heldout == list(range(0, 200, 10))
    config = RodConfig(n_elements=10)
    heldout_goals = {pool_target(config, 1000.0, 0.3, i).goal.tobytes(): i for i in heldout}
    assert len(heldout_goals) == 20
    kwargs = {"target": "random", "n_elements": 10}
    train_env = gym.make("SoftArmShape-v0", random_target_split="train", **kwargs)
    heldout_env = gym.make("SoftArmShape-v0", random_target_split="heldout", **kwargs)
    seen = set()
    for seed in range(40):
        goal = train_env.reset(seed=seed)[0]["desired_goal"]
        assert goal.tobytes() not in heldout_goals
        np.testing.assert_array_equal(goal, train_env.reset(seed=seed)[0]["desired_goal"])
        seen.add(heldout_goals[heldout_env.reset(seed=seed)[0]["desired_goal"].tobytes()])
    assert len(seen) > 10  # the held-out env draws among the 20
    with pytest.raises(ValueError, match="random_target_split"):
        gym.make("SoftArmShape-v0", random_target_split="test", **kwargs)
    # the vector env draws the same targets as single envs with the same seeds
    vector = gym.make_vec(
        "SoftArmShape-v0",
        num_envs=2,
        vectorization_mode="vector_entry_point",
        random_target_split="heldout",
        **kwargs,
    )
    goals = vector.reset(seed=[3, 4])[0]["desired_goal"]
    for goal, seed in zip(goals, (3, 4), strict=True):
        np.testing.assert_array_equal(goal, heldout_env.reset(seed=seed)[0]["desired_goal"])

"""The native vector env and its batched simulator against K single envs / arms."""

from __future__ import annotations

import inspect
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from soft_shape_envs.arm_shape_v0 import SoftArmShapeEnv
from soft_shape_envs.config import RodConfig
from soft_shape_envs.physics import ArmSimulator, PlainPyElasticaArm
from soft_shape_envs.tasks import TASKS
from soft_shape_envs.vector import SoftArmShapeVectorEnv

CUSTOM = np.array([[0.0, 0.05 * k, 0.2 * k] for k in range(1, 6)])


def assert_same(ours: Any, reference: Any, path: str = "") -> None:
    """Recursive bit-for-bit equality of gymnasium step results (dicts, object arrays)."""
    if isinstance(reference, tuple):
        assert isinstance(ours, tuple) and len(ours) == len(reference), path
        for i, (mine, theirs) in enumerate(zip(ours, reference, strict=True)):
            assert_same(mine, theirs, f"{path}[{i}]")
    elif isinstance(reference, dict):
        assert set(ours) == set(reference), (path, set(ours) ^ set(reference))
        for key in reference:
            assert_same(ours[key], reference[key], f"{path}/{key}")
    elif isinstance(reference, np.ndarray) and reference.dtype == object:
        assert isinstance(ours, np.ndarray) and ours.dtype == object, path
        for mine, theirs in zip(ours, reference, strict=True):
            if theirs is None:
                assert mine is None, path
            else:
                assert_same(mine, theirs, path)
    else:
        mine, theirs = np.asarray(ours), np.asarray(reference)
        assert (mine.dtype, mine.shape) == (theirs.dtype, theirs.shape), path
        np.testing.assert_array_equal(mine, theirs, err_msg=path)


def make_pair(num_envs: int, **kwargs: Any) -> tuple[gym.vector.VectorEnv, SyncVectorEnv]:
    """The native vector env and the reference: K ``gym.make`` envs in a SyncVectorEnv
    with the same autoreset mode."""
    native = gym.make_vec(
        "SoftArmShape-v0",
        num_envs=num_envs,
        vectorization_mode="vector_entry_point",
        **kwargs,
    )
    reference = SyncVectorEnv(
        [lambda: gym.make("SoftArmShape-v0", **kwargs) for _ in range(num_envs)],
        autoreset_mode=AutoresetMode.SAME_STEP,
    )
    return native, reference


# -- the batched simulator ------------------------------------------------------------------


@pytest.mark.parametrize("backend", ["fused", "pyelastica"])
@pytest.mark.parametrize(
    ("damping_model", "gravity", "control_steps"),
    [("analytical_linear", False, 300), ("uniform", True, 60)],
)
def test_block_of_arms_follows_plain_pyelastica_rods_with_resets(
    backend, damping_model, gravity, control_steps
):
    """K arms in one block equal K rods set up the PyElastica way, one at a time."""
    config = RodConfig(
        n_elements=10, damping_model=damping_model, gravity=gravity, physics_backend=backend
    )
    batched = ArmSimulator(config, 3)
    singles = [PlainPyElasticaArm(config) for _ in range(3)]
    rng = np.random.default_rng(0)
    bias = rng.uniform(-60.0, 60.0, (3, 3, 1))
    worst = 0.0
    for step in range(control_steps):  # 100 substeps each: 30 000 substeps in the first case
        if step == control_steps // 2:  # reset one arm mid-run
            batched.reset([1])
            singles[1] = PlainPyElasticaArm(config)
        # random torque densities [N*m/m] around a per-arm constant, so the arms bend
        density = bias + rng.uniform(-20.0, 20.0, (3, 3, 10))
        torques = density * config.element_length_m
        torques[:, 2] = 0.0
        for k, single in enumerate(singles):
            batched.element_torques[k] = torques[k]
            single.element_torques[...] = torques[k]
        batched.advance(config.substeps_per_control)
        for single in singles:
            single.advance(config.substeps_per_control)
        for k, single in enumerate(singles):
            ours, theirs = batched.state(k), single.state()
            worst = max(
                worst,
                float(np.abs(ours.positions_m - theirs.positions_m).max()),
                float(np.abs(ours.directors - theirs.directors).max()),
            )
    assert worst <= 1e-12
    positions = batched.tracking()[0]
    nodes = config.tracking_nodes()
    for k, single in enumerate(singles):
        np.testing.assert_allclose(
            positions[k], single.state().positions_m[:, nodes].T, rtol=0, atol=1e-12
        )
    assert batched.time_s.tolist() == [single.time_s for single in singles]
    assert not batched.is_diverged().any()
    # the arms really moved (else the comparison would be vacuous)
    assert np.abs(positions[:, 5, :2]).max() > 0.05


def test_batched_simulator_reset_restores_only_the_chosen_arms():
    config = RodConfig(n_elements=5)
    sim = ArmSimulator(config, 2)
    rest = sim.tracking()[0]
    sim.element_torques[:, 0] = 5.0
    sim.advance(200)
    moved = sim.tracking()[0]
    sim.reset([0])
    after = sim.tracking()[0]
    np.testing.assert_array_equal(after[0], rest[0])
    np.testing.assert_array_equal(after[1], moved[1])
    assert (sim.element_torques[0] == 0).all() and (sim.element_torques[1, 0] == 5.0).all()
    assert sim.time_s.tolist() == [0.0, pytest.approx(0.02)]


# -- the vector env against K single envs -----------------------------------------------------


def test_vector_env_equals_single_envs_over_episodes_with_resets():
    native, reference = make_pair(3, n_elements=10, target="random", max_episode_steps=120)
    assert_same(native.reset(seed=[11, 12, 13]), reference.reset(seed=[11, 12, 13]))
    rng = np.random.default_rng(3)
    truncations = 0
    for step in range(300):  # 300 steps: autoresets at 120 and 240 (truncation)
        actions = rng.uniform(-0.3, 0.3, (3, 10)).astype(np.float32)
        result = native.step(actions)
        assert_same(result, reference.step(actions))
        truncations += int(result[3].sum())
        if step == 50:  # a user reset of one sub-env mid-run
            options = {"reset_mask": np.array([False, True, False])}
            ours = native.reset(seed=[None, 99, None], options=options)
            assert_same(ours, reference.reset(seed=[None, 99, None], options=dict(options)))
    assert truncations == 6
    # the random targets of the three sub-envs differ, and the seed decides them
    goals = result[0]["desired_goal"]
    assert len({tuple(goal) for goal in goals}) == 3
    native.close()
    reference.close()


@pytest.mark.parametrize("kind", [*TASKS, "custom"])
def test_every_target_kind_matches_single_envs(kind):
    target: Any = CUSTOM if kind == "custom" else kind
    native, reference = make_pair(2, n_elements=5, target=target, max_episode_steps=4)
    assert_same(native.reset(seed=4), reference.reset(seed=4))
    rng = np.random.default_rng(0)
    for _ in range(6):
        actions = rng.uniform(-0.5, 0.5, (2, 10)).astype(np.float32)
        assert_same(native.step(actions), reference.step(actions))


def test_one_diverged_sub_env_terminates_and_resets_alone():
    # 1e8 N*m/m at action 1 blows an arm up within one control step; the others get
    # tiny actions and must be unaffected (their rods share the memory block)
    native, reference = make_pair(3, n_elements=10, target="C", max_torque_density=1e8)
    assert_same(native.reset(seed=0), reference.reset(seed=0))
    rng = np.random.default_rng(0)
    terminated_steps = []
    for step in range(12):
        actions = rng.uniform(-3e-6, 3e-6, (3, 10)).astype(np.float32)
        if step in (3, 4, 8):
            actions[1] = 1.0
        result = native.step(actions)
        assert_same(result, reference.step(actions))
        obs, _, terminated, truncated, info = result
        if terminated.any():
            terminated_steps.append(step)
            assert terminated.tolist() == [False, True, False] and not truncated.any()
            assert info["final_info"]["diverged"].tolist() == [False, True, False]
            assert info["_final_obs"].tolist() == [False, True, False]
            assert np.isfinite(info["final_obs"][1]["observation"]).all()
            # the returned observation is the new episode's: the straight rest shape
            np.testing.assert_allclose(obs["achieved_goal"][1][-3:], [0, 0, 1], atol=1e-7)
            assert not info["diverged"].any()  # top-level infos are the reset's
    assert terminated_steps == [3, 4, 8]


# -- API -------------------------------------------------------------------------------------


def test_vector_env_api_and_spaces():
    env = gym.make_vec("SoftArmShape-v0", num_envs=4, vectorization_mode="vector_entry_point")
    unwrapped = env.unwrapped
    assert isinstance(unwrapped, SoftArmShapeVectorEnv)
    assert env.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    assert unwrapped.max_episode_steps == 300  # the registration's
    assert unwrapped.rod_config.n_elements == 50  # the single env's default
    single = SoftArmShapeEnv(n_elements=5)
    assert env.single_observation_space == single.observation_space
    assert env.single_action_space == single.action_space
    assert env.action_space.shape == (4, 10)
    env.close()

    env = SoftArmShapeVectorEnv(num_envs=3, n_elements=5, target="S")
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert set(info) >= {"tracking_error_m", "_tracking_error_m", "is_success", "time_s"}
    env.action_space.seed(0)
    obs, rewards, terminated, truncated, info = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs)
    assert rewards.shape == (3,) and rewards.dtype == np.float64
    assert terminated.dtype == np.bool_ and truncated.shape == (3,)
    assert info["point_errors_m"].shape == (3, 5) and info["_point_errors_m"].all()
    obs["observation"][...] = np.nan  # returned arrays are copies
    assert np.isfinite(env.step(np.zeros((3, 10)))[0]["observation"]).all()
    # gymnasium's vector wrappers accept it
    stats = gym.wrappers.vector.RecordEpisodeStatistics(env)
    stats.reset(seed=1)
    stats.step(np.zeros((3, 10), np.float32))


def test_vector_env_takes_the_single_env_arguments():
    single = inspect.signature(SoftArmShapeEnv.__init__).parameters
    vector = inspect.signature(SoftArmShapeVectorEnv.__init__).parameters
    for name, parameter in single.items():
        assert name in vector, name
        assert vector[name].default == parameter.default, name


def test_vector_env_rejects_bad_arguments_and_actions():
    with pytest.raises(ValueError, match="num_envs"):
        SoftArmShapeVectorEnv(num_envs=0)
    with pytest.raises(ValueError, match="max_torque_density"):
        SoftArmShapeVectorEnv(num_envs=2, max_torque_density=-1.0)
    with pytest.raises(ValueError, match="n_elementz"):
        SoftArmShapeVectorEnv(num_envs=2, n_elementz=5)
    with pytest.raises(ValueError, match="human"):
        SoftArmShapeVectorEnv(num_envs=2, render_mode="human")
    env = SoftArmShapeVectorEnv(num_envs=2, n_elements=5)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros((2, 10)))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(10))
    bad = np.zeros((2, 10))
    bad[1, 3] = np.nan
    with pytest.raises(ValueError, match=r"\[1\]"):
        env.step(bad)
    with pytest.raises(ValueError, match="seeds"):
        env.reset(seed=[1, 2, 3])


def test_batched_compute_reward_equals_step_rewards():
    env = SoftArmShapeVectorEnv(num_envs=3, n_elements=5, target="U")
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (3, 10))
    obs, rewards, _, _, info = env.step(actions)
    recomputed = env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
    np.testing.assert_array_equal(recomputed, rewards)
    singles = [{"reward_ctrl": value} for value in info["reward_ctrl"]]
    np.testing.assert_array_equal(
        env.compute_reward(obs["achieved_goal"], obs["desired_goal"], singles), rewards
    )
    tracking = env.compute_reward(obs["achieved_goal"], obs["desired_goal"], None)
    np.testing.assert_array_equal(tracking, info["reward_tracking"])
    assert (info["reward_ctrl"] < 0).all()


def test_render_gives_one_frame_per_sub_env():
    env = SoftArmShapeVectorEnv(num_envs=2, n_elements=5, render_mode="rgb_array")
    env.reset(seed=0)
    frames = env.render()
    assert frames is not None and len(frames) == 2
    assert frames[0].ndim == 3 and frames[0].dtype == np.uint8
    env.close()

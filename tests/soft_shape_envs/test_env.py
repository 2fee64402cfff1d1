from __future__ import annotations

import dataclasses
import inspect
import re
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from gymnasium.wrappers import FlattenObservation
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from soft_shape_envs.arm_shape_v0 import SoftArmShapeEnv
from soft_shape_envs.config import RodConfig
from soft_shape_envs.layout import OBSERVATION_LAYOUT
from soft_shape_envs.settings import EnvSettings, UnknownArgumentError
from soft_shape_envs.tasks import TASKS, get_task
from soft_shape_envs.vector import SoftArmShapeVectorEnv

TARGETS = [*TASKS, "custom"]
CUSTOM = np.array([[0.0, 0.05 * k, 0.2 * k] for k in range(1, 6)])


def _target(kind: str) -> str | np.ndarray:
    return CUSTOM if kind == "custom" else kind


def _rollout(env: gym.Env, actions: np.ndarray, seed: int) -> np.ndarray:
    obs, _ = env.reset(seed=seed)
    out = [obs["observation"]]
    for action in actions:
        obs, *_ = env.step(action)
        out.append(obs["observation"])
    return np.array(out)


@pytest.mark.parametrize("kind", TARGETS)
def test_gymnasium_and_sb3_checkers_pass(make_env, kind):
    env = make_env(target=_target(kind))
    gym_check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=False)


def test_goal_shapes_follow_the_task(make_env):
    tip = make_env(target="tip")
    shape = make_env(target="S")
    assert tip.observation_space["achieved_goal"].shape == (3,)
    assert shape.observation_space["desired_goal"].shape == (15,)
    obs, _ = tip.reset(seed=0)
    np.testing.assert_allclose(obs["desired_goal"], [0.1, 0.2, 0.3], atol=1e-7)
    np.testing.assert_allclose(obs["achieved_goal"], [0.0, 0.0, 1.0], atol=1e-7)
    assert obs["observation"].shape == (OBSERVATION_LAYOUT.size,)


def test_same_seed_gives_identical_trajectories(make_env):
    actions = np.random.default_rng(1).uniform(-0.2, 0.2, (20, 10)).astype(np.float32)
    first = _rollout(make_env(target="random"), actions, seed=7)
    second = _rollout(make_env(target="random"), actions, seed=7)
    np.testing.assert_array_equal(first, second)
    env = make_env(target="random")
    goals = {tuple(env.reset(seed=s)[0]["desired_goal"]) for s in (1, 2, 1)}
    assert len(goals) == 2  # seeds 1 and 2 differ, seed 1 repeats


def test_zero_action_keeps_the_arm_straight(make_env):
    env = make_env()
    env.reset(seed=0)
    for _ in range(30):
        obs, *_ = env.step(np.zeros(10, np.float32))
    positions = OBSERVATION_LAYOUT.positions(obs["observation"])
    np.testing.assert_allclose(positions[:, :2], 0.0, atol=1e-6)
    np.testing.assert_allclose(positions[:, 2], np.linspace(0, 1, 6), atol=1e-6)


def test_negated_action_gives_mirror_image(make_env):
    action = np.random.default_rng(3).uniform(-0.05, 0.05, 10).astype(np.float32)
    plus = _rollout(make_env(), np.repeat(action[None], 20, 0), seed=0)[-1]
    minus = _rollout(make_env(), np.repeat(-action[None], 20, 0), seed=0)[-1]
    p_plus = OBSERVATION_LAYOUT.positions(plus)
    p_minus = OBSERVATION_LAYOUT.positions(minus)
    assert np.abs(p_plus[-1, :2]).max() > 1e-3  # the action did bend the arm
    np.testing.assert_allclose(p_minus[:, :2], -p_plus[:, :2], atol=1e-6)
    np.testing.assert_allclose(p_minus[:, 2], p_plus[:, 2], atol=1e-6)


def test_small_action_steady_state_scales_linearly(make_env):
    """A 2x larger small action moves the arm 2x as far at steady state (within 2 %)."""
    action = np.array([0.01, 0.0, 0.02, 0.0, 0.01, 0.0, 0.01, 0.0, 0.0, 0.01], np.float32)
    displacements = []
    for scale in (1.0, 2.0):
        # uniform damping settles in ~1.5 s; the steady state does not depend on damping
        env = make_env(damping_model="uniform")
        steps = np.repeat(scale * action[None], 300, 0)
        final = OBSERVATION_LAYOUT.positions(_rollout(env, steps, seed=0)[-1])
        displacements.append(final[1:] - np.linspace(0, 1, 6)[1:, None] * [0, 0, 1])
    tip_move = np.linalg.norm(displacements[0][-1])
    assert 0.005 < tip_move < 0.05
    ratio = np.linalg.norm(displacements[1]) / np.linalg.norm(displacements[0])
    assert ratio == pytest.approx(2.0, rel=0.02)


def test_blow_up_terminates_with_finite_observation(make_env):
    env = make_env(max_torque_density=1e9)
    obs, _ = env.reset(seed=0)
    for _ in range(50):
        obs, reward, terminated, truncated, info = env.step(np.ones(10, np.float32))
        assert all(np.isfinite(v).all() for v in obs.values())
        assert np.isfinite(reward)
        if terminated:
            break
    assert terminated and info["diverged"] is True


def test_episode_truncates_at_300_steps(make_env):
    env = make_env()
    env.reset(seed=0)
    n_steps, truncated = 0, False
    while not truncated:
        _, _, terminated, truncated, info = env.step(np.zeros(10, np.float32))
        assert not terminated
        n_steps += 1
    assert n_steps == 300 and info["time_s"] == pytest.approx(3.0)


def test_reward_terms_and_compute_reward_agree(make_env):
    env = make_env(target="C", ctrl_cost_weight=0.01)
    env.reset(seed=0)
    infos, achieved, rewards = [], [], []
    for action in (np.full(10, 0.5, np.float32), np.full(10, 2.0, np.float32)):
        obs, reward, _, _, info = env.step(action)
        assert reward == pytest.approx(info["reward_tracking"] + info["reward_ctrl"])
        infos.append(info)
        achieved.append(obs["achieved_goal"])
        rewards.append(reward)
    # the second action was clipped to 1: its control cost is that of ones(10)
    assert infos[1]["reward_ctrl"] == pytest.approx(-0.01 * 10)
    batch = env.unwrapped.compute_reward(
        np.array(achieved), np.repeat(obs["desired_goal"][None], 2, 0), infos
    )
    assert batch.shape == (2,)
    np.testing.assert_allclose(batch, rewards, rtol=1e-5)
    error = np.linalg.norm(
        obs["achieved_goal"].reshape(5, 3) - obs["desired_goal"].reshape(5, 3), axis=1
    ).mean()
    assert infos[1]["tracking_error_m"] == pytest.approx(error, rel=1e-5)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"n_elements": -5}, "n_elements"),
        ({"n_elements": 12}, "n_elements"),
        ({"n_elements": 200}, "n_elements"),
        ({"length_m": 0.0}, "length_m"),
        ({"radius_m": -0.1}, "radius_m"),
        ({"damping_model": "rayleigh"}, "damping_model"),
        ({"max_torque_density": 0.0}, "max_torque_density"),
        ({"target": "Z"}, "target"),
        ({"target": np.zeros((4, 3))}, "target"),
        ({"tip_target": (0.1, 0.2)}, "tip_target"),
        ({"young_modulus": 1e7}, "young_modulus"),
        ({"render_mode": "ascii"}, "render_mode"),
    ],
)
def test_bad_arguments_raise_value_error_naming_them(kwargs, name):
    with pytest.raises(ValueError, match=name):
        gym.make("SoftArmShape-v0", **{"n_elements": 10, **kwargs})


@pytest.mark.parametrize(
    ("action", "message"),
    [
        (np.full(10, np.nan), "finite"),
        (np.full(10, np.inf), "finite"),
        (np.zeros(9), "shape"),
        (np.zeros((2, 10)), "shape"),
    ],
)
def test_bad_actions_raise_value_error(make_env, action, message):
    env = make_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(action)


def test_rgb_frames_draw_the_arm_and_the_target(make_env):
    env = make_env(render_mode="rgb_array", target="U")
    env.reset(seed=0)
    rest = env.render()
    assert rest.dtype == np.uint8 and rest.shape == (480, 480, 3)
    env.reset(seed=0)
    np.testing.assert_array_equal(env.render(), rest)  # a state renders one way
    for _ in range(20):
        env.step(np.full(10, 0.3, np.float32))
    bent = env.render()
    changed = np.abs(rest.astype(int) - bent).sum(axis=2) > 0
    assert changed.mean() > 0.002  # the arm moved: about 0.6 % of the pixels (1300)
    other = make_env(render_mode="rgb_array", target="C")
    other.reset(seed=0)
    assert (other.render() != rest).any(axis=2).mean() > 0.001  # the target is drawn


def test_flatten_observation_gives_a_flat_vector(make_env):
    env = FlattenObservation(make_env(target="S"))
    obs, _ = env.reset(seed=0)
    assert obs.shape == (118 + 15 + 15,)
    obs, *_ = env.step(np.zeros(10, np.float32))
    assert env.observation_space.contains(obs)


def _documented_arguments(cls: type) -> dict[str, str]:
    """The Arguments table of ``cls``'s docstring: parameter -> its Default cell."""
    table = inspect.getdoc(cls).split("## Arguments")[1].split("##")[0]
    return dict(re.findall(r"^\| `(\w+)`\s*\|[^|]*\|\s*`([^`]*)`\s*\|", table, re.MULTILINE))


def test_documented_arguments_are_the_settings_fields_with_their_defaults():
    documented = _documented_arguments(SoftArmShapeEnv)
    settings_fields = {f.name: f for f in dataclasses.fields(EnvSettings)}
    signature = inspect.signature(SoftArmShapeEnv.__init__).parameters
    own = {n: p.default for n, p in signature.items() if p.default is not inspect.Parameter.empty}
    assert set(documented) == set(settings_fields) | set(own)
    assert set(own) == {"settings", "render_mode"}  # every other argument is a field
    for name, text in documented.items():
        value = eval(text, {"RodConfig": RodConfig})  # literals only  # noqa: S307
        if name in own:
            assert value == own[name], name
            continue
        item = settings_fields[name]
        default = item.default_factory() if item.default is dataclasses.MISSING else item.default
        assert value == default, name
    # the vector env takes the same settings and keywords plus its own, documented ones
    vector = inspect.signature(SoftArmShapeVectorEnv.__init__).parameters
    assert {"settings", "render_mode", "kwargs"} <= set(vector)
    assert vector["kwargs"].kind is inspect.Parameter.VAR_KEYWORD
    vector_own = {n: p.default for n, p in vector.items() if n not in ("self", "kwargs")}
    del vector_own["settings"], vector_own["render_mode"]
    vector_documented = _documented_arguments(SoftArmShapeVectorEnv)
    assert set(vector_documented) == set(vector_own) >= {"num_envs", "max_episode_steps"}
    for name, text in vector_documented.items():
        assert eval(text) == vector_own[name], name  # literals only  # noqa: S307


def test_keywords_and_a_settings_object_build_the_same_env():
    keywords = {"target": "S", "n_elements": 10, "ctrl_cost_weight": 1e-3, "gravity": True}
    settings = EnvSettings(
        target="S", ctrl_cost_weight=1e-3, rod_config=RodConfig(n_elements=10, gravity=True)
    )
    assert EnvSettings.from_kwargs(**keywords) == settings
    assert EnvSettings.from_kwargs(**settings.to_kwargs()) == settings
    assert settings.to_kwargs() == keywords  # only what differs from the defaults
    by_keywords = gym.make("SoftArmShape-v0", **keywords)
    by_object = gym.make("SoftArmShape-v0", settings=settings)
    assert by_keywords.unwrapped.settings == by_object.unwrapped.settings == settings
    actions = np.random.default_rng(2).uniform(-0.3, 0.3, (5, 10)).astype(np.float32)
    np.testing.assert_array_equal(
        _rollout(by_keywords, actions, seed=0), _rollout(by_object, actions, seed=0)
    )
    # keywords beside settings replace its fields; the vector env takes the same names
    replaced = gym.make("SoftArmShape-v0", settings=settings, target="U", n_elements=5)
    assert replaced.unwrapped.task.name == "U"
    assert replaced.unwrapped.rod_config == RodConfig(n_elements=5, gravity=True)
    vector = gym.make_vec(
        "SoftArmShape-v0", num_envs=2, vectorization_mode="vector_entry_point", **keywords
    )
    assert vector.unwrapped.settings == settings
    for env in (by_keywords, by_object, replaced, vector):
        env.close()


@pytest.mark.parametrize("make", ["single", "vector"])
def test_an_unknown_keyword_is_a_type_error_worded_as_pythons(make):
    # TorchRL's GymEnv passes frameskip= and drops it only on a TypeError saying so
    if make == "single":
        call, owner = (lambda: gym.make("SoftArmShape-v0", frameskip=2)), "SoftArmShapeEnv"
    else:
        call = lambda: gym.make_vec(  # noqa: E731
            "SoftArmShape-v0", num_envs=2, vectorization_mode="vector_entry_point", frameskip=2
        )
        owner = "SoftArmShapeVectorEnv"
    with pytest.raises(TypeError) as error:
        call()
    assert f"{owner}.__init__() got an unexpected keyword argument 'frameskip'" in str(error.value)
    assert isinstance(error.value, ValueError) and isinstance(error.value, UnknownArgumentError)


@pytest.mark.parametrize("name", list(TASKS))
def test_the_env_declares_the_task_it_runs(make_env, name):
    env = make_env(target=name)
    task = env.unwrapped.task
    assert task is get_task(name) and env.unwrapped.tracked_points == task.tracked_points
    assert env.spec.kwargs["target"] == name
    obs, _ = env.reset(seed=0)
    tracked = list(task.tracked_points)
    assert obs["desired_goal"].shape == (3 * len(tracked),)
    positions = OBSERVATION_LAYOUT.positions(obs["observation"][None])[0]
    np.testing.assert_array_equal(obs["achieved_goal"], positions[tracked].ravel())


def test_an_array_target_is_a_custom_points_task(make_env):
    env = make_env(target=CUSTOM)
    assert env.unwrapped.task.name == "custom" and env.unwrapped.tracked_points == (1, 2, 3, 4, 5)
    np.testing.assert_allclose(env.reset(seed=0)[0]["desired_goal"], CUSTOM.ravel(), atol=1e-7)
    assert env.spec.kwargs["target"] == CUSTOM.tolist()  # nested lists, JSON-ready


def test_agents_package_never_imports_pyelastica():
    code = "import sys, agents; print('elastica' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "False"

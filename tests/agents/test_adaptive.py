"""Adaptive Koopman-MPC: the model learns from the closed loop, episodes restart from
the identified model, and on a real arm it holds an equilibrium that is unstable in
open loop and that the fixed model cannot hold."""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

import soft_shape_envs  # noqa: F401  (registers the env)
from agents.koopman.edmd import KoopmanModel
from agents.mpc.adaptive import AdaptiveKoopmanMPCAgent, AdaptiveStrainKoopmanMPCAgent
from agents.mpc.agent import SHAPE_OUTPUTS, KoopmanMPCAgent
from agents.mpc.settings import MPCSettings
from agents.mpc.strain_agent import StrainKoopmanMPCAgent, fit_target_action
from soft_shape_envs.config import RodConfig
from soft_shape_envs.targets import PAPER_TIP_TARGET_M

SCALE = 200.0  # conftest.MAX_TORQUE


def _closed_loop(agent: Any, plant: Any, reference: np.ndarray, steps: int, factory: Callable):
    y_prev = y = plant.y_rest.copy()
    u_prev = np.zeros(10)
    for k in range(steps):
        obs = factory(y, u_prev / SCALE, reference)
        action, _ = agent.predict(obs, episode_start=np.array([k == 0]))
        u = action.astype(np.float64) * SCALE
        y_prev, y, u_prev = y, plant.step(y, y_prev, u, u_prev), u
    return y


def test_adaptive_agent_learns_a_wrong_input_gain_away(
    arm_model: KoopmanModel, arm_plant: Any, observation_factory: Callable
) -> None:
    """The model's input gain is 30 % low; without the offset-free estimate the fixed
    MPC settles 1.4 cm off target, the adaptive one learns enough of the gain to settle
    within 1 mm (0.86 mm: the input directions the loop never excites stay wrong)."""
    wrong = copy.deepcopy(arm_model)
    assert wrong.B_ is not None
    wrong.B_ = wrong.B_ * 0.7
    target_action = np.random.default_rng(4).uniform(-0.5, 0.5, 10)
    target = arm_plant.y_rest + arm_plant.B1 @ (target_action * SCALE) / 0.1
    reference = target[list(SHAPE_OUTPUTS)]
    # a prior that trusts the identified model (1e4, the default, ends at 1.15 mm here)
    settings = MPCSettings(
        max_torque_density=SCALE, disturbance_gain=0.0, adaptation_prior_variance=1.0
    )
    fixed = _closed_loop(
        KoopmanMPCAgent(wrong, settings), arm_plant, reference, 300, observation_factory
    )
    adaptive_agent = AdaptiveKoopmanMPCAgent(wrong, settings)
    adaptive = _closed_loop(adaptive_agent, arm_plant, reference, 300, observation_factory)
    assert np.abs(fixed[list(SHAPE_OUTPUTS)] - reference).max() > 1e-2
    assert np.abs(adaptive[list(SHAPE_OUTPUTS)] - reference).max() < 1e-3
    online = adaptive_agent._online[0]
    assert online.rls.n_updates > 100
    # the shift rows of the lift stay exact shifts
    nb = wrong.n_features
    assert wrong.A_ is not None
    np.testing.assert_array_equal(online.A[18:], wrong.A_[18:])
    assert online.A.shape == (nb, nb)


def test_episode_start_and_reset_restore_the_identified_model(
    arm_model: KoopmanModel, arm_plant: Any, observation_factory: Callable
) -> None:
    wrong = copy.deepcopy(arm_model)
    assert wrong.B_ is not None and wrong.A_ is not None
    wrong.B_ = wrong.B_ * 0.7
    agent = AdaptiveKoopmanMPCAgent(wrong, MPCSettings(max_torque_density=SCALE))
    reference = arm_plant.y_rest[list(SHAPE_OUTPUTS)] + 0.02
    _closed_loop(agent, arm_plant, reference, 50, observation_factory)
    assert not np.array_equal(agent._online[0].B, wrong.B_)  # it learnt
    obs = observation_factory(arm_plant.y_rest, np.zeros(10), reference)
    agent.predict(obs, episode_start=np.array([True]))
    np.testing.assert_array_equal(agent._online[0].B, wrong.B_)  # a new episode forgets
    np.testing.assert_array_equal(agent._online[0].A, wrong.A_)
    _closed_loop(agent, arm_plant, reference, 20, observation_factory)
    agent.reset()
    assert agent._online == {}
    assert agent.stats["n_solves"] == 71  # the solve statistics survive both


def _tip_errors(agent: Any, steps: int) -> np.ndarray:
    env = gym.make("SoftArmShape-v0", target="tip", n_elements=20, max_episode_steps=steps)
    agent.set_task(env.unwrapped.tracked_points)
    obs, _ = env.reset(seed=0)
    errors = []
    for k in range(steps):
        action, _ = agent.predict(obs, episode_start=np.array([k == 0]))
        obs, _, terminated, _, info = env.step(action)
        assert not terminated
        errors.append(info["tracking_error_m"])
    env.close()
    return np.array(errors)


def test_adaptive_strain_agent_holds_the_paper_tip_target_that_is_unstable_in_open_loop(
    small_arm_strain_model: KoopmanModel,
) -> None:
    # open loop: the exact steady-state action passes near the target, then leaves it
    config = RodConfig(n_elements=20)
    action, residual_m = fit_target_action(config, np.array(PAPER_TIP_TARGET_M), 1000.0)
    assert residual_m < 1e-3
    env = gym.make("SoftArmShape-v0", target="tip", n_elements=20, max_episode_steps=800)
    env.reset(seed=0)
    open_loop = [env.step(action.astype(np.float32))[4]["tracking_error_m"] for _ in range(800)]
    assert min(open_loop) < 0.05 and max(open_loop[500:]) > 0.2

    # trace bound 100: on this 20-element arm the default 10 (chosen on the 50-element
    # arm) first reached 1 cm at 5.9 s and ended at 0.95 mm; 100 at 4.4 s
    settings = MPCSettings(adaptation_prior_variance=1e4, adaptation_max_trace=100.0)
    fixed = _tip_errors(StrainKoopmanMPCAgent(small_arm_strain_model, settings), 800)
    adaptive = _tip_errors(AdaptiveStrainKoopmanMPCAgent(small_arm_strain_model, settings), 800)
    assert fixed[500:].min() > 0.05  # the fixed model never holds it
    assert adaptive[500:].max() < 0.01  # the adaptive one holds it within 1 cm
    assert adaptive[-1] < 0.003

"""Actuation delay on the agent's side: the command bookkeeping, the Smith prediction
and the closed loop of a delayed plant with the delay assumed and estimated."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

import soft_shape_envs  # noqa: F401  (registers the env)
from agents.koopman.edmd import KoopmanModel
from agents.mpc.agent import SHAPE_OUTPUTS, KoopmanMPCAgent
from agents.mpc.latency import ActuationDelay, smith_prediction
from agents.mpc.settings import MPCSettings
from agents.mpc.strain_agent import StrainKoopmanMPCAgent

SCALE = 200.0  # conftest.MAX_TORQUE


def test_the_applied_command_is_the_one_sent_k_steps_before_the_last() -> None:
    delay = ActuationDelay(assumed_steps=2, max_steps=0, n_inputs=1)
    delay.record(0, np.array([1.0]), start=True)  # c_0 (sent at step 0)
    np.testing.assert_array_equal(delay.applied(0), [0.0])  # the queue started empty
    for c in (2.0, 3.0, 4.0):
        delay.record(0, np.array([c]), start=False)
    # the last command is c_3 = 4: the arm ran c_1 = 2, and c_2, c_3 are in flight
    np.testing.assert_array_equal(delay.applied(0), [2.0])
    np.testing.assert_array_equal(delay.in_flight(0), [[3.0], [4.0]])
    delay.record(0, np.array([9.0]), start=True)  # a new episode: an empty queue again
    np.testing.assert_array_equal(delay.applied(0), [0.0])
    np.testing.assert_array_equal(delay.in_flight(0), [[0.0], [9.0]])


def test_smith_prediction_rolls_the_model_over_the_commands_in_flight() -> None:
    rng = np.random.default_rng(0)
    A, B, z = rng.normal(size=(4, 4)), rng.normal(size=(4, 2)), rng.normal(size=4)
    u = rng.normal(size=(2, 2))
    expected = A @ (A @ z + B @ u[0]) + B @ u[1]
    np.testing.assert_allclose(smith_prediction(A, B, z, u), expected, rtol=1e-12)
    np.testing.assert_array_equal(smith_prediction(A, B, z, np.zeros((0, 2))), z)


def _delayed_loop(
    agent: Any, plant: Any, reference: np.ndarray, delay: int, steps: int, factory: Callable
) -> np.ndarray:
    """The env's contract: the observation reports the last command, the plant runs the
    one sent ``delay`` steps earlier (zero before the first)."""
    y_prev = y = plant.y_rest.copy()
    queue = [np.zeros(10)] * delay
    command, u_prev = np.zeros(10), np.zeros(10)
    for k in range(steps):
        action, _ = agent.predict(factory(y, command, reference), episode_start=np.array([k == 0]))
        command = action.astype(np.float64)
        queue.append(command)
        u = queue.pop(0) * SCALE
        y_prev, y, u_prev = y, plant.step(y, y_prev, u, u_prev), u
    return np.abs(y[list(SHAPE_OUTPUTS)] - reference).max()


@pytest.mark.parametrize("delay", [1, 3])
def test_the_delay_is_estimated_and_the_delayed_plant_is_held(
    arm_model: KoopmanModel, arm_plant: Any, observation_factory: Callable, delay: int
) -> None:
    target_action = np.random.default_rng(4).uniform(-0.5, 0.5, 10)
    target = arm_plant.y_rest + arm_plant.B1 @ (target_action * SCALE) / 0.1
    reference = target[list(SHAPE_OUTPUTS)]
    base = MPCSettings(max_torque_density=SCALE, disturbance_gain=0.0)
    errors = {}
    for name, settings in {
        "unaware": base,
        "assumed": base.with_overrides(action_delay_steps=delay),
        "estimated": base.with_overrides(max_action_delay_steps=3),
    }.items():
        agent = KoopmanMPCAgent(arm_model, settings)
        errors[name] = _delayed_loop(agent, arm_plant, reference, delay, 200, observation_factory)
        assert agent.action_delay_steps() == (0 if name == "unaware" else delay)
    # this plant's exact model and slow poles forgive the unaware loop (the real arm
    # does not: test_adaptive.py); the compensated loops must be as good
    assert errors["assumed"] < 1e-4
    assert errors["estimated"] < 1e-4


def test_the_estimator_keeps_zero_on_an_undelayed_arm(
    arm_model: KoopmanModel, arm_plant: Any, observation_factory: Callable
) -> None:
    reference = arm_plant.y_rest[list(SHAPE_OUTPUTS)] + 0.02
    settings = MPCSettings(max_torque_density=SCALE, max_action_delay_steps=3)
    agent = KoopmanMPCAgent(arm_model, settings)
    plain = KoopmanMPCAgent(arm_model, MPCSettings(max_torque_density=SCALE))
    error = _delayed_loop(agent, arm_plant, reference, 0, 100, observation_factory)
    plain_error = _delayed_loop(plain, arm_plant, reference, 0, 100, observation_factory)
    assert agent.action_delay_steps() == 0
    assert error == pytest.approx(plain_error, abs=1e-9)


def test_delay_settings_are_validated() -> None:
    with pytest.raises(ValueError, match="action_delay_steps"):
        MPCSettings(action_delay_steps=-1)
    with pytest.raises(ValueError, match="max_action_delay_steps"):
        MPCSettings(max_action_delay_steps=1.5)  # type: ignore[arg-type]


def test_on_the_real_arm_a_delay_breaks_the_unaware_agent_and_the_estimate_restores_it(
    small_arm_strain_model: KoopmanModel, episode_error: Callable[..., float]
) -> None:
    """The strain agent on a 20-element arm whose actuation lags 2 steps (20 ms): C
    ended 27 cm off unaware, 1.0 mm with the estimate (1.4 mm undelayed, where the
    estimate changes nothing)."""
    unfiltered = MPCSettings(observation_filter_gain=1.0)  # the delay alone
    unaware = StrainKoopmanMPCAgent(
        small_arm_strain_model, unfiltered.with_overrides(max_action_delay_steps=0)
    )
    estimating = StrainKoopmanMPCAgent(small_arm_strain_model, unfiltered)  # default: 0..3
    errors = {
        name: (episode_error(agent, "C", 300), episode_error(agent, "C", 300, action_delay_steps=2))
        for name, agent in (("unaware", unaware), ("estimating", estimating))
    }
    assert estimating.action_delay_steps() == 2
    # at its defaults
    default = StrainKoopmanMPCAgent(small_arm_strain_model)
    assert episode_error(default, "C", 300) < 2e-3
    assert default.action_delay_steps() == 0
    assert errors["unaware"][1] > 0.05
    assert errors["estimating"][1] < 2e-3
    assert errors["estimating"][0] == pytest.approx(errors["unaware"][0], abs=1e-12)
    assert errors["unaware"][0] < 2e-3


def test_settings_left_none_take_each_agents_defaults(
    arm_model: KoopmanModel, small_arm_strain_model: KoopmanModel
) -> None:
    from agents.mpc.adaptive import AdaptiveStrainKoopmanMPCAgent

    paper = KoopmanMPCAgent(arm_model, MPCSettings(max_torque_density=SCALE))
    strain = StrainKoopmanMPCAgent(small_arm_strain_model)
    adaptive = AdaptiveStrainKoopmanMPCAgent(small_arm_strain_model)
    resolved = {
        name: (s.disturbance_gain, s.observation_filter_gain, s.max_action_delay_steps)
        for name, s in (
            ("paper", paper.settings),
            ("strain", strain.settings),
            ("adaptive", adaptive.settings),
        )
    }
    assert resolved == {
        "paper": (0.0, 1.0, 0),  # the paper's MPC
        "strain": (0.3, 1.0, 3),
        "adaptive": (0.3, 1.0, 3),
    }
    chosen = StrainKoopmanMPCAgent(
        small_arm_strain_model, MPCSettings(observation_filter_gain=1.0, max_action_delay_steps=0)
    )
    assert (chosen.settings.observation_filter_gain, chosen.settings.max_action_delay_steps) == (
        1.0,
        0,
    )
    assert not chosen._delay.active

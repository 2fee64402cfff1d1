"""Feedforward from the physical limit: the spline is played on its own goal only, before
the hand-over, and the wrapped MPC agent keeps learning from every step (real physics)."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import soft_shape_envs
from agents.koopman.edmd import KoopmanModel
from agents.mpc.adaptive import AdaptiveStrainKoopmanMPCAgent
from agents.mpc.feedforward import (
    TIP_FEEDFORWARD,
    Feedforward,
    FeedforwardAgent,
    tip_feedforward,
)
from agents.mpc.settings import MPCSettings
from agents.registry import AGENTS, make_agent

GOAL = np.array([0.1, 0.2, 0.3])


def _spline() -> Feedforward:
    knots = np.zeros((3, 10))
    knots[1, 0], knots[2, 0] = 1.0, 0.5
    return Feedforward((0.0, 0.1, 0.2), knots, GOAL, period_s=0.01, handover_s=0.15)


def test_feedforward_interpolates_and_is_active_on_its_goal_before_the_handover() -> None:
    spline = _spline()
    assert spline.action(5)[0] == pytest.approx(0.5)
    assert spline.action(15)[0] == pytest.approx(0.75)
    assert spline.action(40)[0] == pytest.approx(0.5)  # held after the last knot
    assert spline.active(14, GOAL) and not spline.active(15, GOAL)
    assert not spline.active(0, GOAL + 0.01)
    assert not spline.active(0, np.zeros(15))  # a shape goal is never the tip's
    with pytest.raises(ValueError, match="knots must be"):
        Feedforward((0.0, 0.1), np.zeros((3, 10)), GOAL, 0.01, 0.1)
    with pytest.raises(ValueError, match="knot_times_s"):
        Feedforward((0.1, 0.2), np.zeros((2, 10)), GOAL, 0.01, 0.1)


def test_from_limit_names_a_file_that_is_not_a_limit_result(tmp_path: Path) -> None:
    path = tmp_path / "other.json"
    path.write_text(json.dumps({"best_time_s": 1.0}))
    with pytest.raises(ValueError, match="not a softarm limit result"):
        Feedforward.from_limit(path)


def _run(agent: FeedforwardAgent, twin: AdaptiveStrainKoopmanMPCAgent, tip: list[float]):
    """Actions of ``agent`` on a 20-element arm, and of ``twin`` (the same MPC agent,
    unwrapped) fed the same observations."""
    env = gym.make(soft_shape_envs.ENV_ID, target="tip", n_elements=20, tip_target=tip)
    agent.set_task("tip")
    twin.set_task("tip")
    observation, _ = env.reset(seed=0)
    played, planned = [], []
    for k in range(25):
        start = np.array([k == 0])
        action, _ = agent.predict(observation, episode_start=start)
        twin_action, _ = twin.predict(observation, episode_start=start)
        played.append(action)
        planned.append(twin_action)
        observation, *_ = env.step(action)
    env.close()
    return np.array(played), np.array(planned)


def test_agent_plays_the_spline_then_the_mpc_it_kept_current(
    small_arm_strain_model: KoopmanModel,
) -> None:
    settings = MPCSettings(horizon=10)
    spline = _spline()
    agent = FeedforwardAgent(
        AdaptiveStrainKoopmanMPCAgent(small_arm_strain_model, settings), spline
    )
    twin = AdaptiveStrainKoopmanMPCAgent(small_arm_strain_model, settings)
    played, planned = _run(agent, twin, list(GOAL))
    expected = np.array([spline.action(k) for k in range(15)], dtype=np.float32)
    np.testing.assert_allclose(played[:15], expected, atol=1e-7)
    # from the hand-over on: the wrapped agent's own actions, which differ from the spline's
    np.testing.assert_allclose(played[15:], planned[15:], atol=1e-6)
    assert np.abs(played[15:] - spline.action(20)).max() > 1e-2
    assert agent.stats["n_solves"] == 25  # it planned (and learned) on every step

    # another tip goal: the wrapper is the wrapped agent from the first step
    agent.reset()
    twin.reset()
    played, planned = _run(agent, twin, [0.2, 0.1, 0.8])
    np.testing.assert_allclose(played, planned, atol=1e-6)


def test_packaged_tip_trajectory_reaches_the_paper_target_when_it_says() -> None:
    """The fast agent's feedforward is admissible and, on the default arm, first brings
    the tip within 1 cm at the time its file records."""
    from importlib import resources

    document = json.loads(resources.files("agents.mpc").joinpath(TIP_FEEDFORWARD).read_text())
    spline = tip_feedforward()
    assert spline.handover_s == pytest.approx(document["handover_s"])
    env = gym.make(soft_shape_envs.ENV_ID, target="tip")
    observation, info = env.reset(seed=0)
    np.testing.assert_allclose(observation["desired_goal"], GOAL, atol=1e-6)
    errors = []
    for k in range(round(document["best_time_s"] / 0.01)):
        action = spline.action(k).astype(np.float32)
        assert np.abs(action).max() <= 1.0
        observation, _, _, _, info = env.step(action)
        errors.append(info["tracking_error_m"])
    env.close()
    assert errors[-1] < 0.01 <= min(errors[:-1])


def test_registered_fast_agent_wraps_the_adaptive_strain_agent(
    small_arm_strain_model: KoopmanModel, tmp_path: Path
) -> None:
    path = tmp_path / "strain.npz"
    small_arm_strain_model.save(path)
    agent = make_agent("koopman-mpc-strain-fast", path, 1000.0)
    assert isinstance(agent, FeedforwardAgent)
    assert isinstance(agent.agent, AdaptiveStrainKoopmanMPCAgent)
    np.testing.assert_allclose(agent.feedforward.goal_m, GOAL, atol=1e-6)


@pytest.mark.parametrize("name", [n for n, s in AGENTS.items() if s.family == "koopman"])
def test_every_koopman_agent_is_told_the_sensor_model(
    name: str, small_arm_strain_model: KoopmanModel, tmp_path: Path
) -> None:
    """A grid cell with sensor noise states its sigma; each Koopman agent's Kalman
    filter must get it (the fast agent once dropped it and ran on the raw measurement:
    C 15.5 cm with 5 mm noise against the adaptive agent's 0.26)."""
    path = tmp_path / "strain.npz"
    small_arm_strain_model.save(path)
    agent = make_agent(name, path, 1000.0, observation_noise_std=2e-3)
    assert agent.settings.observation_noise_std == 2e-3
    assert agent.settings.estimator.kalman
    quiet = make_agent(name, path, 1000.0)
    assert quiet.settings.observation_noise_std == 0.0 and not quiet.settings.estimator.kalman

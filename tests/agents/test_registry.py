"""The registries: agents, lifts and tasks by name, one source each."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agents.evaluation import ConstantAgent, RandomActionAgent
from agents.experiments.statistics import AgentRun
from agents.koopman.edmd import KoopmanModel
from agents.koopman.lifts import LIFTS, get_lift, lift_of
from agents.mpc.agent import KoopmanMPCAgent, load_agent
from agents.registry import AGENTS, make_agent
from soft_shape_envs.tasks import (
    BENCHMARK_TASKS,
    LETTERS,
    TASK_NAMES,
    TASKS,
    LetterTask,
    get_task,
    task_names,
)


def test_unknown_agent_names_the_registered_ones() -> None:
    with pytest.raises(ValueError, match="unknown agent 'dqn'; registered: koopman-mpc"):
        make_agent("dqn")
    with pytest.raises(ValueError, match="needs a model file"):
        make_agent("koopman-mpc")


def test_baselines_come_from_the_registry() -> None:
    zero = make_agent("zero")
    assert isinstance(zero, ConstantAgent) and not zero.action.any()
    random = make_agent("random", seed=3)
    assert isinstance(random, RandomActionAgent)
    obs = {"observation": np.zeros(118, np.float32)}
    np.testing.assert_array_equal(random.predict(obs)[0], RandomActionAgent(3).predict(obs)[0])


def test_every_lift_names_a_registered_agent() -> None:
    assert set(LIFTS) == {"paper", "strain"}
    for lift in LIFTS.values():
        assert lift.agent_name in AGENTS
        assert issubclass(lift.load_agent_class(), KoopmanMPCAgent)
    with pytest.raises(ValueError, match="unknown lift 'sine'; registered"):
        get_lift("sine")


def test_load_agent_follows_the_model_files_lift(arm_model: KoopmanModel, tmp_path: Path) -> None:
    path = tmp_path / "m.npz"
    arm_model.metadata.pop("lift", None)  # a model file from before the lift was recorded
    arm_model.save(path)
    assert lift_of(KoopmanModel.load(path)).name == "paper"
    agent = load_agent(path, max_torque_density=200.0)
    assert type(agent) is KoopmanMPCAgent
    assert type(make_agent("koopman-mpc", path, 200.0)) is KoopmanMPCAgent
    with pytest.raises(ValueError, match="a 'paper'-lift model, not a 'strain'-lift one"):
        make_agent("koopman-mpc-strain", path, 200.0)


def test_the_leaderboard_refuses_runs_of_unregistered_agents(tmp_path: Path) -> None:
    from agents.experiments.report import plot_final_errors

    row = {"task": "C", "agent": "dqn", "final_error_m_iqm": 0.1}
    run = AgentRun(agent="dqn", task="C", run="dqn", records=[])
    with pytest.raises(ValueError, match="unknown agent 'dqn'"):
        plot_final_errors(
            [{**row, "final_error_m_ci_low": 0.1, "final_error_m_ci_high": 0.1}],
            [run],
            tmp_path / "f.png",
        )


def test_the_task_registry_is_the_one_source() -> None:
    assert task_names() == tuple(TASKS)
    assert set(TASK_NAMES) <= set(TASKS)  # the built-in ones, registered first
    assert LETTERS == tuple(n for n, t in TASKS.items() if isinstance(t, LetterTask))
    assert set(BENCHMARK_TASKS) == {n for n, t in TASKS.items() if t.benchmark}
    for name, task in TASKS.items():
        assert get_task(name) is task and task.name == name
        assert task.goal_dim == 3 * len(task.tracked_points)
        assert 0 not in task.tracked_points  # the base never moves
    assert get_task("tip").tracked_points == (5,)
    assert all(TASKS[name].tracked_points == (1, 2, 3, 4, 5) for name in LETTERS)
    listed = ", ".join(TASKS)
    with pytest.raises(ValueError, match=f"unknown task 'W'; tasks: {listed}$"):
        get_task("W")


# -- the agent is told the task; it never infers it from the goal's length ---------------

SCALE = 200.0  # conftest.MAX_TORQUE


def test_the_mpc_agent_tracks_the_points_it_is_told(
    arm_model: KoopmanModel, arm_plant: Any, observation_factory: Callable
) -> None:
    from agents.mpc.settings import MPCSettings

    agent = KoopmanMPCAgent(arm_model, MPCSettings(max_torque_density=SCALE))
    assert agent.tracked_points == (1, 2, 3, 4, 5)  # every shape task's, by default
    agent.set_task((3, 5))  # a task of two points: 6 goal values, neither 3 nor 15
    rows = [9, 10, 11, 15, 16, 17]
    target_action = np.random.default_rng(5).uniform(-0.6, 0.6, 10)
    target = arm_plant.y_rest + arm_plant.B1 @ (target_action * SCALE) / 0.1  # steady state
    reference = target[rows]
    y_prev = y = arm_plant.y_rest.copy()
    u_prev = np.zeros(10)
    assert np.abs(y[rows] - reference).max() > 0.02
    for k in range(150):
        action, _ = agent.predict(
            observation_factory(y, u_prev / SCALE, reference), episode_start=np.array([k == 0])
        )
        u = action.astype(np.float64) * SCALE
        y_prev, y, u_prev = y, arm_plant.step(y, y_prev, u, u_prev), u
    assert np.abs(y[rows] - reference).max() < 1e-4
    assert agent._controllers[0].problem.tracked_outputs == tuple(rows)

    agent.set_task("tip")  # a task name, through the registry
    assert agent.tracked_points == (5,)
    with pytest.raises(ValueError, match=r"desired_goal has 6 values, but this agent tracks"):
        agent.predict(observation_factory(y, u_prev / SCALE, reference))
    with pytest.raises(ValueError, match="tracked_points must be increasing"):
        agent.set_task((0, 5))  # the base never moves


class _TaskRecorder(ConstantAgent):
    """The zero action, recording what the evaluator tells it."""

    def __init__(self) -> None:
        super().__init__(np.zeros(10, np.float32))
        self.told: list[tuple[int, ...]] = []

    def set_task(self, tracked_points: tuple[int, ...]) -> None:
        self.told.append(tracked_points)


@pytest.mark.parametrize("name", list(TASKS))
def test_the_evaluator_tells_the_agent_the_envs_task(name: str) -> None:
    import gymnasium as gym

    from agents.evaluation import evaluate

    env = gym.make("SoftArmShape-v0", target=name, n_elements=5)
    recorder = _TaskRecorder()
    [record] = evaluate(recorder, env, seeds=[0], max_steps=2)
    env.close()
    assert recorder.told == [TASKS[name].tracked_points]
    assert len(record.desired_m) == len(TASKS[name].tracked_points)

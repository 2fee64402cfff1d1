"""The registries: agents, lifts and tasks by name, one source each."""

from __future__ import annotations

from pathlib import Path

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

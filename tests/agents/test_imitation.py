"""The distilled policy: DAgger from a real Koopman-MPC on real physics, the numpy
student file, and the registered ``distilled`` agent."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from agents.cli import main
from agents.experiments.evaluate import evaluate_agent
from agents.imitation import DistillConfig, MLPPolicy, distill
from agents.koopman.edmd import KoopmanModel
from agents.mpc.agent import load_agent
from soft_shape_envs.layout import OBSERVATION_LAYOUT

torch.set_num_threads(1)
ENV = {"n_elements": 20, "max_episode_steps": 40}


@pytest.fixture(scope="module")
def strain_model_file(
    small_arm_strain_model: KoopmanModel, tmp_path_factory: pytest.TempPathFactory
) -> Path:
    path = tmp_path_factory.mktemp("expert") / "strain.npz"
    small_arm_strain_model.save(path)
    return path


@pytest.fixture(scope="module")
def student(strain_model_file: Path) -> MLPPolicy:
    expert = load_agent(strain_model_file)
    config = DistillConfig(episodes=4, iterations=1, hidden=(64,), epochs=60, seed=0)
    return distill(expert, config, env_kwargs=ENV)


def test_dagger_counts_its_labels_and_the_student_follows_the_expert(
    student: MLPPolicy, strain_model_file: Path, tmp_path: Path
) -> None:
    records = student.metadata["iterations"]
    assert [r["actor"] for r in records] == ["expert", "student"]
    assert student.metadata["expert_samples"] == 2 * 4 * 40
    assert records[1]["reset_seeds"] == [4, 7]  # new targets for the student's rollouts
    # the expert's own rollouts end near their targets (measured 1.3 cm in 0.4 s)
    assert records[0]["rollout_final_error_m_median"] < 0.03
    path = tmp_path / "student.npz"
    student.save(path)
    loaded = MLPPolicy.load(path)
    observation = _observations(np.random.default_rng(0), 3)
    np.testing.assert_array_equal(loaded(observation), student(observation))
    # on held-out targets the student, from 320 labels, ends closer than doing nothing
    # (measured: 12.1 cm against 22.0 cm; the expert 1.3 cm)
    kwargs = {
        "random_target_split": "heldout",
        **{k: v for k, v in ENV.items() if k != "max_episode_steps"},
    }
    options = {"episodes": 3, "max_steps": 40, "env_kwargs": kwargs}
    distilled = evaluate_agent("distilled", "random", model=path, **options)
    zero = evaluate_agent("zero", "random", **options)
    expert = evaluate_agent("koopman-mpc-strain", "random", model=strain_model_file, **options)
    assert distilled["final_error_m"] < 0.8 * zero["final_error_m"]
    assert expert["final_error_m"] < distilled["final_error_m"]


def _observations(rng: np.random.Generator, n: int, goal_dim: int = 15) -> dict:
    return {
        "observation": rng.normal(size=(n, 118)),
        "desired_goal": rng.normal(size=(n, goal_dim)),
        "achieved_goal": rng.normal(size=(n, goal_dim)),
    }


def test_at_rest_on_its_target_the_student_holds_its_action(student: MLPPolicy) -> None:
    """The increment is a gain times [tracking error, rates]: zero at rest on the target,
    whatever the weights, so the student's fixed points are on its targets; off them it
    moves the action."""
    observation = _observations(np.random.default_rng(1), 4)
    observation["achieved_goal"] = observation["desired_goal"].copy()
    obs = observation["observation"]
    for block in ("velocities", "angular_velocities"):
        obs[:, OBSERVATION_LAYOUT.slices[block]] = 0.0
    obs[:, OBSERVATION_LAYOUT.slices["previous_action"]] = np.linspace(-0.9, 0.9, 10)
    held = OBSERVATION_LAYOUT.previous_action(obs).astype(np.float32)  # it computes in float32
    np.testing.assert_array_equal(student(observation), held)
    observation["achieved_goal"] += 0.01  # 1 cm off on every coordinate
    assert np.min(np.abs(student(observation) - held)) > 0


def test_student_file_errors_name_the_problem(student: MLPPolicy, tmp_path: Path) -> None:
    from agents.imitation import DistilledAgent

    path = tmp_path / "student.npz"
    student.save(path)
    agent = DistilledAgent.load(path)
    obs = {"observation": np.zeros(118), "desired_goal": np.zeros(3), "achieved_goal": np.zeros(3)}
    with pytest.raises(ValueError, match="148 inputs"):
        agent.predict(obs)
    action, _ = agent.predict(_observations(np.random.default_rng(2), 2))
    assert action.shape == (2, 10) and action.dtype == np.float32
    np.savez(tmp_path / "other.npz", W0=np.zeros((1, 1)))
    with pytest.raises(ValueError, match="not a softarm-distilled-policy file"):
        MLPPolicy.load(tmp_path / "other.npz")
    older = {"format": "softarm-distilled-policy", "format_version": 1}
    np.savez(tmp_path / "format1.npz", W0=np.zeros((1, 1)), metadata_json=json.dumps(older))
    with pytest.raises(ValueError, match="format_version 1, this package reads 2"):
        MLPPolicy.load(tmp_path / "format1.npz")
    with pytest.raises(ValueError, match="episodes must be at least 1"):
        DistillConfig(episodes=0)


def test_distill_cli_writes_a_student_the_registry_loads(
    strain_model_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "cli.npz"
    argv = ["distill", "--model", str(strain_model_file), "--out", str(out), "--episodes", "2"]
    argv += ["--iterations", "0", "--hidden", "16", "--epochs", "2"]
    argv += ["--env", "n_elements=20", "--env", "max_episode_steps=10"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "iteration 0 (expert acting)" in printed and "20 expert labels" in printed
    policy = MLPPolicy.load(out)
    assert policy.metadata["expert"] == "koopman-mpc-strain"
    # inputs: observation, goal, tracking error; gains: 10 actions x (error 15, rates 36)
    assert [W.shape for W in policy.weights] == [(148, 16), (16, 10 * 51)]


def test_bench_control_times_the_student_beside_its_expert_on_the_same_episodes(
    student: MLPPolicy, strain_model_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """softarm bench control interleaves the agents' episodes; their closed loops are the
    board's (the same final errors as softarm evaluate on those targets)."""
    path = tmp_path / "student.npz"
    student.save(path)
    out = tmp_path / "control.json"
    argv = ["bench", "control", "--agent", f"koopman-mpc-strain={strain_model_file}"]
    argv += ["--agent", f"distilled={path}", "--episodes", "2", "--n-elements", "20"]
    assert main([*argv, "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "| koopman-mpc-strain | strain.npz |" in printed and "| distilled |" in printed
    rows = json.loads(out.read_text())["rows"]
    assert [r["agent"] for r in rows] == ["koopman-mpc-strain", "distilled"]
    assert rows[0]["ratio_to_first"] == 1.0
    assert all(r["control_ms_p95"] >= r["control_ms_median"] > 0 for r in rows)
    options = {"episodes": 2, "env_kwargs": {"random_target_split": "heldout", "n_elements": 20}}
    for row, (name, model) in zip(
        rows, [("koopman-mpc-strain", strain_model_file), ("distilled", path)], strict=True
    ):
        evaluated = evaluate_agent(name, "random", model=model, **options)
        assert row["final_error_m"] == pytest.approx(evaluated["final_error_m"], rel=1e-12)


def test_a_students_result_file_records_its_expert_labels_and_dagger_seed(
    student: MLPPolicy, tmp_path: Path
) -> None:
    from agents.experiments.result_files import read_result

    path = tmp_path / "s0.npz"
    student.save(path)
    files = tmp_path / "submitted"
    argv = ["evaluate", "--agent", "distilled", "--model", str(path), "--tasks", "heldout"]
    argv += ["--n-elements", "20", "--max-steps", "10", "--benchmark", str(files)]
    assert main(argv) == 0
    document = read_result(files / "distilled" / "heldout" / "s0.npz.json")
    assert document["training"]["samples"] == student.metadata["expert_samples"] == 320
    assert document["training"]["samples_kind"] == "expert labels"
    assert document["training"]["wall_clock_s"] == student.metadata["wall_clock_s"]
    assert (document["run"]["seeds"], document["run"]["seed_kind"]) == ([0], "training")
    assert document["agent"]["family"] == "distilled"

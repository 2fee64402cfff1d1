"""The distilled policy: DAgger from a real Koopman-MPC on real physics, the numpy
student file, and the registered ``distilled`` agent."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from agents.cli import main
from agents.experiments.evaluate import evaluate_agent
from agents.imitation import DistillConfig, MLPPolicy, distill
from agents.koopman.edmd import KoopmanModel
from agents.mpc.agent import load_agent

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
    x = np.random.default_rng(0).normal(size=(3, loaded.input_mean.shape[0]))
    np.testing.assert_array_equal(loaded(x), student(x))
    # on held-out targets the student, from 320 labels, ends closer than doing nothing
    # (measured: 14.4 cm against 22.0 cm; the expert 1.3 cm)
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


def test_student_file_errors_name_the_problem(student: MLPPolicy, tmp_path: Path) -> None:
    from agents.imitation import DistilledAgent

    path = tmp_path / "student.npz"
    student.save(path)
    agent = DistilledAgent.load(path)
    obs = {"observation": np.zeros(118), "desired_goal": np.zeros(3)}
    with pytest.raises(ValueError, match="133 inputs"):
        agent.predict(obs)
    batched = {"observation": np.zeros((2, 118)), "desired_goal": np.zeros((2, 15))}
    action, _ = agent.predict(batched)
    assert action.shape == (2, 10) and action.dtype == np.float32
    np.savez(tmp_path / "other.npz", W0=np.zeros((1, 1)))
    with pytest.raises(ValueError, match="not a softarm-distilled-policy file"):
        MLPPolicy.load(tmp_path / "other.npz")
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
    assert [W.shape for W in policy.weights] == [(133, 16), (16, 10)]

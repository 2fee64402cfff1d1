"""Exported RL runs (``softarm export-policy``): the policy without training state,
loading and acting exactly like the run it came from."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import soft_shape_envs  # noqa: F401  (registers the env)
from agents.cli import main
from agents.experiments.evaluate import evaluate_agent
from agents.rl import RLAgent
from agents.rl.export import export_run
from agents.rl.run import run_configuration
from agents.rl.training import train_rl

torch.set_num_threads(1)

ENV_KWARGS = {"n_elements": 5, "max_episode_steps": 10}
SAC_TINY = {
    "learning_starts": 16,
    "batch_size": 16,
    "buffer_size": 1000,
    "policy_kwargs": {"net_arch": [16]},
}
PPO_TINY = {"n_steps": 32, "batch_size": 32, "n_epochs": 1, "policy_kwargs": {"net_arch": [16]}}
OPTIONS = {"env_kwargs": ENV_KWARGS, "progress_bar": False, "eval_freq": 32, "checkpoint_freq": 32}


@pytest.fixture(scope="module", params=["sac", "ppo"])
def trained(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Path:
    algo = request.param
    hyperparams = SAC_TINY if algo == "sac" else PPO_TINY
    root = tmp_path_factory.mktemp(algo)
    return train_rl(algo, "C", 64, 0, 1, root / "run", hyperparams=hyperparams, **OPTIONS)


def _optimizer_entries(model_zip: Path) -> dict[str, dict]:
    with zipfile.ZipFile(model_zip) as archive:
        return {
            name: torch.load(io.BytesIO(archive.read(name)), weights_only=True)
            for name in archive.namelist()
            if name.endswith("optimizer.pth")
        }


def test_an_exported_run_acts_like_its_run_without_its_training_state(
    trained: Path, tmp_path: Path
) -> None:
    out = export_run(trained, tmp_path / "published")
    assert sorted(p.name for p in out.iterdir()) == [
        "evaluations.npz",
        "model.zip",
        "run.json",
        "vecnormalize.pkl",
    ]
    assert (out / "model.zip").stat().st_size < 0.6 * (trained / "model.zip").stat().st_size
    original = _optimizer_entries(trained / "model.zip")
    exported = _optimizer_entries(out / "model.zip")
    assert set(exported) == set(original) and original
    for name, state in exported.items():
        assert state["state"] == {} and original[name]["state"]  # the moments are gone
        assert state["param_groups"] == original[name]["param_groups"]
    record = json.loads((out / "run.json").read_text())
    assert record["status"] == "complete" and record["export"]["source"] == str(trained)
    assert set(record["export"]["sha256"]) == {"model.zip", "vecnormalize.pkl", "evaluations.npz"}

    source, published = RLAgent.load(trained), RLAgent.load(out)
    env = gym.make("SoftArmShape-v0", target="C", **ENV_KWARGS)
    observation, _ = env.reset(seed=3)
    for _ in range(5):
        expected, _ = source.predict(observation, deterministic=True)
        action, _ = published.predict(observation, deterministic=True)
        np.testing.assert_array_equal(action, expected)
        observation, *_ = env.step(action)

    algo = record["config"]["algo"]
    before = evaluate_agent(algo, "C", model=trained, env_kwargs=ENV_KWARGS)
    after = evaluate_agent(algo, "C", model=out, env_kwargs=ENV_KWARGS)
    assert after["final_error_m"] == before["final_error_m"]


def test_export_refuses_an_incomplete_run_and_an_existing_export(
    trained: Path, tmp_path: Path
) -> None:
    out = export_run(trained, tmp_path / "published")
    with pytest.raises(ValueError, match="model.zip exists"):
        export_run(trained, out)
    export_run(trained, out, overwrite=True)
    running = tmp_path / "running"
    running.mkdir()
    record = json.loads((trained / "run.json").read_text())
    (running / "run.json").write_text(json.dumps({**record, "status": "running"}))
    with pytest.raises(ValueError, match="status 'running'"):
        export_run(running, tmp_path / "never")
    assert not (tmp_path / "never").exists()


def test_export_policy_cli_keeps_the_leaderboard_layout_below_root(
    trained: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = trained.parent
    assert main(["export-policy", str(trained), "--root", str(root), "--out", str(tmp_path)]) == 0
    assert (tmp_path / trained.name / "model.zip").is_file()
    assert "MB)" in capsys.readouterr().out
    assert main(["export-policy", str(trained), str(trained), "--out", str(tmp_path / "x")]) == 2
    assert "need --root" in capsys.readouterr().err


def _policy_state(model_zip: Path) -> dict[str, torch.Tensor]:
    with zipfile.ZipFile(model_zip) as archive:
        return torch.load(io.BytesIO(archive.read("policy.pth")), weights_only=True)


def test_a_longer_runs_checkpoint_exports_as_the_run_of_its_budget(tmp_path: Path) -> None:
    """SAC's schedules do not depend on the budget: after 64 env steps a 128-step run is
    the 64-step run (bitwise), and its exported checkpoint is ranked as a 64-step run."""
    short = train_rl("sac", "C", 64, 0, 1, tmp_path / "short", hyperparams=SAC_TINY, **OPTIONS)
    long = train_rl("sac", "C", 128, 0, 1, tmp_path / "long", hyperparams=SAC_TINY, **OPTIONS)
    out = export_run(long, tmp_path / "at_64", env_steps=64)

    expected = _policy_state(short / "checkpoints" / "sac_64_steps.zip")
    exported = _policy_state(out / "model.zip")
    assert set(exported) == set(expected)
    for name, tensor in exported.items():
        torch.testing.assert_close(tensor, expected[name], rtol=0, atol=0)

    record = json.loads((out / "run.json").read_text())
    original = json.loads((long / "run.json").read_text())
    assert record["budget"] == {"timesteps": 64, "env_steps": 64}
    assert [p["env_steps"] for p in record["learning_curve"]] == [32, 64]
    assert record["wall_clock_s"] == original["learning_curve"][1]["wall_clock_s"] > 0
    assert "final_evaluation" not in record and record["status"] == "complete"
    assert record["export"]["snapshot"]["run_budget"]["env_steps"] == 128
    short_record = json.loads((short / "run.json").read_text())
    assert run_configuration(record) == run_configuration(short_record)  # one board row
    with np.load(out / "evaluations.npz") as saved:
        assert saved["timesteps"].tolist() == [32, 64]

    with pytest.raises(ValueError, match=r"no checkpoint after 50 env steps.*\[32, 64, 96, 128\]"):
        export_run(long, tmp_path / "never", env_steps=50)
    assert not (tmp_path / "never").exists()

"""SAC and TD3 through the same run folders as PPO: replay buffers saved and restored,
HER on the goal-conditioned task, the same Predictor loading."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
import pytest

from agents.rl import RLAgent
from agents.rl.training import train_rl

ENV_KWARGS = {"n_elements": 5, "max_episode_steps": 10}
TINY = {
    "learning_starts": 16,
    "batch_size": 16,
    "buffer_size": 1000,
    "policy_kwargs": {"net_arch": [16]},
}
OPTIONS = {"env_kwargs": ENV_KWARGS, "progress_bar": False, "eval_freq": 32, "checkpoint_freq": 32}


def _buffer_size(path: Path) -> int:
    buffer = pickle.loads(path.read_bytes())
    return int(buffer.buffer_size if buffer.full else buffer.pos)


def test_sac_run_folder_and_resume_with_its_replay_buffer(tmp_path: Path) -> None:
    out = train_rl("sac", "C", 64, 0, 1, tmp_path / "sac", hyperparams=TINY, **OPTIONS)
    run = json.loads((out / "run.json").read_text())
    assert run["config"]["algo"] == "sac" and run["status"] == "complete"
    assert run["budget"]["env_steps"] == 64
    assert _buffer_size(out / "replay_buffer.pkl") == 64
    assert (out / "checkpoints" / "sac_replay_buffer_32_steps.pkl").is_file()
    agent = RLAgent.load(out)
    assert type(agent.model).__name__ == "SAC"
    import gymnasium as gym

    import soft_shape_envs  # noqa: F401

    env = gym.make("SoftArmShape-v0", target="C", **ENV_KWARGS)
    obs, _ = env.reset(seed=0)
    action, _ = agent.predict(obs, deterministic=True)
    assert action.shape == (10,) and np.all(np.abs(action) <= 1)
    # resume: the buffer of the first 64 steps is restored, not refilled from empty
    train_rl("sac", "C", 96, 0, 1, out, hyperparams=TINY, resume=True, **OPTIONS)
    resumed = json.loads((out / "run.json").read_text())
    assert resumed["budget"]["env_steps"] == 96 and len(resumed["resumed"]) == 1
    assert _buffer_size(out / "replay_buffer.pkl") == 96
    with pytest.raises(ValueError, match="algo"):
        train_rl("td3", "C", 128, 0, 1, out, hyperparams=TINY, resume=True, **OPTIONS)


def test_sac_uses_her_on_the_goal_task_and_td3_trains_on_a_fixed_target(tmp_path: Path) -> None:
    her_run = train_rl("sac", "random", 48, 1, 1, tmp_path / "her", hyperparams=TINY, **OPTIONS)
    buffer = pickle.loads((her_run / "replay_buffer.pkl").read_bytes())
    assert type(buffer).__name__ == "HerReplayBuffer" and buffer.n_sampled_goal == 4
    with pytest.raises(ValueError, match="learning_starts 8 must exceed"):
        train_rl("sac", "random", 48, 1, 1, tmp_path / "early",
                 hyperparams={**TINY, "learning_starts": 8}, **OPTIONS)  # fmt: skip
    her_config = json.loads((her_run / "run.json").read_text())["config"]
    assert her_config["env_kwargs"]["random_target_split"] == "train"  # held-out unseen
    plain = train_rl("td3", "tip", 48, 1, 1, tmp_path / "td3", hyperparams=TINY, **OPTIONS)
    buffer = pickle.loads((plain / "replay_buffer.pkl").read_bytes())
    assert type(buffer).__name__ == "DictReplayBuffer"  # no relabelling of a fixed goal
    run = json.loads((plain / "run.json").read_text())
    assert run["config"]["hyperparams"]["action_noise_std"] == 0.1
    assert np.isfinite(run["final_evaluation"]["final_error_m"])
    with pytest.raises(ValueError, match="unknown SAC hyperparameter 'n_steps'"):
        train_rl("sac", "C", 48, 1, 1, tmp_path / "bad", hyperparams={"n_steps": 8}, **OPTIONS)


def test_a_sac_run_without_evaluations_during_training_still_loads_as_sac(tmp_path: Path) -> None:
    """The run record (and its algorithm) is written before the first evaluation: a
    run whose eval_freq exceeds its budget was once loaded as PPO and failed."""
    options = {**OPTIONS, "eval_freq": 10**8}
    out = train_rl("sac", "C", 32, 0, 2, tmp_path / "sac", hyperparams=TINY, **options)
    run = json.loads((out / "run.json").read_text())
    assert run["config"]["algo"] == "sac" and run["status"] == "complete"
    assert type(RLAgent.load(out).model).__name__ == "SAC"
    # overwritten by another algorithm: the old final files go, the new run loads
    train_rl("td3", "C", 32, 0, 2, out, hyperparams=TINY, overwrite=True, **options)
    assert type(RLAgent.load(out).model).__name__ == "TD3"
    assert not (out / "replay_buffer.pkl").exists() or _buffer_size(out / "replay_buffer.pkl")

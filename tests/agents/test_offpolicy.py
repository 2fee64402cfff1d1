"""SAC and TD3 through the same run folders as PPO: replay buffers saved and restored,
HER on the goal-conditioned task, the same Predictor loading."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
import pytest

from agents.rl import RLAgent, RLRunError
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
    # complete: the final buffer supersedes the checkpoints' (models and statistics stay)
    checkpoints = sorted(p.name for p in (out / "checkpoints").iterdir())
    assert checkpoints == [
        "sac_32_steps.zip",
        "sac_64_steps.zip",
        "sac_vecnormalize_32_steps.pkl",
        "sac_vecnormalize_64_steps.pkl",
    ]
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


class _Killed(Exception):
    """Stands for the process being killed mid-run (raised from the evaluation hook)."""


def test_an_interrupted_sac_run_keeps_one_replay_buffer_and_resumes_from_it(
    tmp_path: Path,
) -> None:
    """Only the newest checkpoint keeps its replay buffer (SAC's 300k-transition one is
    354 MB, and a disk filled by one per checkpoint once killed a grid), and --resume
    after a kill starts from that checkpoint with its buffer."""
    out = tmp_path / "sac"
    buffers_seen: list[list[str]] = []

    def kill_at_80_steps(curve: list[dict[str, float]]) -> None:
        names = sorted(p.name for p in (out / "checkpoints").glob("*replay_buffer*"))
        buffers_seen.append(names)
        if curve[-1]["env_steps"] == 80:
            raise _Killed

    options = {**OPTIONS, "eval_freq": 16}
    with pytest.raises(_Killed):
        train_rl("sac", "C", 128, 0, 1, out, hyperparams=TINY, on_evaluation=kill_at_80_steps,
                 **options)  # fmt: skip
    # an evaluation runs before the checkpoint of the same step
    assert buffers_seen == [
        [],
        [],
        ["sac_replay_buffer_32_steps.pkl"],
        ["sac_replay_buffer_32_steps.pkl"],
        ["sac_replay_buffer_64_steps.pkl"],
    ]
    assert json.loads((out / "run.json").read_text())["status"] == "running"
    assert not list(out.glob("**/*.tmp"))  # no partial file left behind
    # SB3 stores a step's transition after its callbacks: the checkpoint at 64 holds 63
    assert _buffer_size(out / "checkpoints" / "sac_replay_buffer_64_steps.pkl") == 63

    train_rl("sac", "C", 96, 0, 1, out, hyperparams=TINY, resume=True, **options)
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "complete" and run["budget"]["env_steps"] == 96
    assert run["resumed"][0]["from"] == "checkpoints/sac_64_steps.zip"
    assert _buffer_size(out / "replay_buffer.pkl") == 95  # 63 restored + 32 new
    assert not list((out / "checkpoints").glob("*replay_buffer*"))

    def kill(curve: list[dict[str, float]]) -> None:
        raise _Killed

    early = tmp_path / "early"  # killed at 16 steps, before its first checkpoint
    with pytest.raises(_Killed):
        train_rl("sac", "C", 128, 0, 1, early, hyperparams=TINY, on_evaluation=kill, **options)
    with pytest.raises(RLRunError, match=r"nothing to resume from.*--overwrite"):
        train_rl("sac", "C", 128, 0, 1, early, hyperparams=TINY, resume=True, **options)

    # replaced, then killed before its first checkpoint: the replaced run's checkpoints go
    # with it, so a resume cannot continue the old run under the new record's empty curve
    with pytest.raises(_Killed):
        train_rl("sac", "C", 128, 0, 1, out, hyperparams=TINY, overwrite=True,
                 on_evaluation=kill, **options)  # fmt: skip
    assert not list((out / "checkpoints").glob("*"))
    assert np.load(out / "evaluations.npz")["timesteps"].tolist() == [16]  # the new run's
    with pytest.raises(RLRunError, match=r"nothing to resume from"):
        train_rl("sac", "C", 128, 0, 1, out, hyperparams=TINY, resume=True, **options)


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
    with pytest.raises(ValueError, match="unknown SAC hyperparameter 'n_epochs'"):
        train_rl("sac", "C", 48, 1, 1, tmp_path / "bad", hyperparams={"n_epochs": 8}, **OPTIONS)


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

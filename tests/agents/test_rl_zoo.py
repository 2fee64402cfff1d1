"""The shipped hyperparameter files are RL Zoo files: ``python -m rl_zoo3.train`` trains
with each one on a task env id, and the model it writes was built with exactly the SB3
arguments that ``softarm train`` resolves from the same file.

Each case runs RL Zoo in a subprocess on the real env (5 elements, 20-step episodes,
one env), with a few overrides that keep it short (``--hyperparams``, RL Zoo's own
option); every other value comes from the file.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from agents.rl.envs import make_env
from agents.rl.hyperparams import (
    algo_kwargs,
    normalize_kwargs,
    resolve_entry,
    resolve_hyperparams,
)
from soft_shape_envs.tasks import task_env_id

ROOT = Path(__file__).resolve().parents[2]
ENV_KWARGS = ["n_elements:5", "max_episode_steps:20"]
CASES = [  # (file, algo, task, RL Zoo overrides that keep the run short, env steps)
    ("ppo", "ppo", "C", {"n_envs": 1, "n_steps": 256, "batch_size": 64}, 512),
    ("ppo_native8", "ppo", "tip", {"n_envs": 1, "n_steps": 256, "batch_size": 64}, 512),
    ("sac", "sac", "random", {"n_envs": 1, "learning_starts": 100, "buffer_size": 1000}, 300),
    ("td3", "td3", "S", {"n_envs": 1, "learning_starts": 100, "buffer_size": 1000}, 300),
]


def rl_zoo_train(
    algo: str, env_id: str, conf: Path, overrides: dict[str, Any], steps: int, logs: Path
) -> Path:
    """Run RL Zoo's train script; the model zip it writes."""
    env_kwargs = list(ENV_KWARGS)
    if env_id == task_env_id("random"):  # --env-kwargs replaces the file's env_kwargs
        env_kwargs.append("random_target_split:'train'")
    command = [sys.executable, "-m", "rl_zoo3.train", "--algo", algo, "--env", env_id]
    command += ["--gym-packages", "soft_shape_envs", "-conf", str(conf), "-n", str(steps)]
    command += ["--env-kwargs", *env_kwargs, "--eval-freq", "-1", "--seed", "0"]
    command += ["--num-threads", "1", "-f", str(logs), "--hyperparams"]
    command += [f"{key}:{value!r}" for key, value in overrides.items()]
    environment = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
    done = subprocess.run(
        command, cwd=logs, env=environment, capture_output=True, text=True, timeout=900
    )
    assert done.returncode == 0, done.stderr[-3000:]
    models = list(logs.glob(f"{algo}/{env_id}_*/{env_id}.zip"))
    assert len(models) == 1, done.stdout[-2000:]
    return models[0]


def same(theirs: Any, ours: Any) -> bool:
    """Equal SB3 arguments; RL Zoo turns a constant learning rate or clip range into a
    ``ConstantSchedule``, so schedules compare by their values over training."""

    def at(value: Any, progress: float) -> Any:
        is_schedule = callable(value) and not isinstance(value, type)
        return value(progress) if is_schedule else value

    return all(at(theirs, p) == at(ours, p) for p in (1.0, 0.5, 0.0))


@pytest.mark.parametrize(("name", "algo", "task", "overrides", "steps"), CASES)
def test_rl_zoo_trains_with_the_shipped_file_and_the_arguments_softarm_resolves(
    tmp_path: Path, name: str, algo: str, task: str, overrides: dict[str, Any], steps: int
) -> None:
    import stable_baselines3

    conf = resolve_hyperparams(name)
    model_path = rl_zoo_train(algo, task_env_id(task), conf, overrides, steps, tmp_path)
    entry = resolve_entry(task, conf, overrides, algo)
    env = make_env(task, {"n_elements": 5, "max_episode_steps": 20, **entry.env_kwargs})
    algorithm = getattr(stable_baselines3, algo.upper())
    model = algorithm.load(model_path, env=env, device="cpu")  # HER needs the env
    assert model.num_timesteps >= steps

    # the model softarm train builds from the same file and overrides
    ours = algo_kwargs(algo, entry.hyperparams, task == "random", n_actions=10)
    reference = algorithm("MultiInputPolicy", env, device="cpu", **ours)
    env.close()
    assert model.policy_kwargs == reference.policy_kwargs == ours["policy_kwargs"]
    for key in ours:
        if key not in ("policy_kwargs", "action_noise"):
            assert same(getattr(model, key), getattr(reference, key)), key
    if "action_noise" in ours:  # TD3: RL Zoo's noise_type/noise_std, sized like ours
        assert repr(model.action_noise) == repr(reference.action_noise)
    # VecNormalize as the file says, saved beside the model
    with open(model_path.parent / task_env_id(task) / "vecnormalize.pkl", "rb") as handle:
        normalizer = pickle.load(handle)
    expected = normalize_kwargs(entry.hyperparams)
    assert (normalizer.norm_obs, normalizer.norm_reward, normalizer.gamma) == (
        expected["norm_obs"],
        expected["norm_reward"],
        expected["gamma"],
    )
    assert normalizer.clip_obs == expected["clip_obs"]

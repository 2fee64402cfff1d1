"""The training and evaluation envs of the RL runs (PPO, SAC, TD3), as SB3 ``VecEnv`` objects."""

from __future__ import annotations

import functools
import os
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv

from agents.rl.run import VECTOR_MODES
from agents.vec_adapter import GymnasiumVecEnvAdapter, ProcessSplitVecEnv
from soft_shape_envs import ENV_ID

EVAL_SEED_OFFSET = 10_000
"""Evaluation envs are seeded ``seed + EVAL_SEED_OFFSET``, apart from training envs."""


def make_env(target: Any, env_kwargs: Mapping[str, Any] | None = None) -> gym.Env[Any, Any]:
    """``gym.make("SoftArmShape-v0", target=target, **env_kwargs)``.

    A module-level function, so ``SubprocVecEnv`` workers can unpickle it; it imports
    ``soft_shape_envs`` itself, which registers the env in the worker.
    ``env_kwargs`` may hold ``max_episode_steps`` (the registration's is 300).
    """
    import soft_shape_envs  # noqa: F401  (registers the env id in this process)

    return gym.make(ENV_ID, target=target, **dict(env_kwargs or {}))


VEC_ENV_NAMES = {  # run.json config.vec_env per vector mode
    "native": "GymnasiumVecEnvAdapter(SoftArmShapeVectorEnv)",
    "split": "ProcessSplitVecEnv(SoftArmShapeVectorEnv per core)",
    "subproc": "SubprocVecEnv",
}


def make_native_vec_env(
    target: Any, env_kwargs: Mapping[str, Any] | None, n_envs: int
) -> GymnasiumVecEnvAdapter:
    """``n_envs`` arms in one PyElastica memory block (``SoftArmShape-v0``'s native
    vector env) as an SB3 ``VecEnv``; module level so worker processes can build it."""
    import soft_shape_envs  # noqa: F401  (registers the env id in this process)

    venv = gym.make_vec(
        ENV_ID,
        num_envs=n_envs,
        vectorization_mode="vector_entry_point",
        target=target,
        **dict(env_kwargs or {}),
    )
    return GymnasiumVecEnvAdapter(venv)


def _split_sizes(n_envs: int, n_workers: int) -> list[int]:
    base, extra = divmod(n_envs, n_workers)
    return [base + (1 if i < extra else 0) for i in range(n_workers)]


def _vec_env(
    target: str,
    env_kwargs: Mapping[str, Any] | None,
    n_envs: int,
    seed: int,
    vector: str = "subproc",
) -> VecEnv:
    """The training envs; env ``i`` resets first with ``seed + i`` in every mode.

    ``"native"``: one process, all arms in one memory block; ``"split"``: one native
    batched env per core (``min(cpu_count, n_envs)`` worker processes, arms split
    evenly); ``"subproc"``: ``SubprocVecEnv`` of single envs (``DummyVecEnv`` for one).
    Physics threads follow the vector env's default ``physics_threads=None``: in
    ``"native"`` one per 4 arms up to every core (SB3 steps the envs and updates the
    networks in turn, and the training keeps torch on ``torch_threads=1`` by default, so
    they do not compete); in a ``"split"`` worker process one.
    """
    if vector not in VECTOR_MODES:
        raise ValueError(f"vector must be one of {VECTOR_MODES}, got {vector!r}")
    kwargs = dict(env_kwargs or {})
    if vector == "subproc":
        vec_cls: type[DummyVecEnv] | type[SubprocVecEnv] = (
            SubprocVecEnv if n_envs > 1 else DummyVecEnv
        )
        return make_vec_env(
            make_env,
            n_envs=n_envs,
            seed=seed,
            env_kwargs={"target": target, "env_kwargs": kwargs},
            vec_env_cls=vec_cls,
        )
    venv: VecEnv
    if vector == "native":
        venv = make_native_vec_env(target, kwargs, n_envs)
    else:
        workers = min(os.cpu_count() or 1, n_envs)
        venv = ProcessSplitVecEnv(
            [
                functools.partial(make_native_vec_env, target, kwargs, size)
                for size in _split_sizes(n_envs, workers)
            ]
        )
    venv.seed(seed)
    return venv

"""The predictor contract every agent implements (Stable-Baselines3's ``predict``)."""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Predictor(Protocol):
    """Anything with SB3's ``predict`` signature: PPO policies, Koopman-MPC, baselines.

    ``observation`` is the env's Dict observation, single or batched from a vector env
    (every array gains a leading ``n_envs`` axis). ``state`` is the recurrent state
    (``None`` for memoryless policies) and ``episode_start`` is ``(n_envs,)`` bool,
    True where an episode has just begun.

    Optional, read where present: ``set_task(tracked_points)`` (the evaluator tells the
    agent the env's task), and ``training_record``, a mapping ``{"samples": int,
    "samples_kind": str, "wall_clock_s": float, "seeds": list[int], "seed_kind": str}``
    of what an agent built from a file learnt from and the seeds that made it, which
    fills its leaderboard row's training columns and its result files' run seeds (the
    distilled policy's expert labels and DAgger seed; RL run folders and Koopman model
    files are read directly).
    """

    def predict(
        self,
        observation: Any,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Return ``(action, state)``; action ``(action_dim,)`` or ``(n_envs, action_dim)``."""
        ...

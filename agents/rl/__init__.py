"""Stable-Baselines3 baselines (PPO, SAC, TD3): :func:`train_rl` and :class:`RLAgent`.

Modules by seam: ``hyperparams`` (the RL Zoo files, read without torch, checked
against SB3), ``zoo`` (RL Zoo's value syntax, read without eval), ``run`` (the run
folder, no torch), ``envs`` (SB3 vector envs), ``agent`` (``RLAgent``), ``callbacks``
and ``training`` (``train_rl`` in phases: ``plan_run``, ``RLExperiment``); the Optuna
search over them is :mod:`agents.experiments.tuning`. The names below are imported on
first use, so ``import agents.rl.run`` stays free of torch. Former PPO-only names
(``PPOAgent``, ``PPOModelError``, ``train_ppo``, ``HYPERPARAMS_PATH``) still work for
one release and warn (``DeprecationWarning``).

Policy: SB3's ``MultiInputPolicy`` on the env's Dict observation. Its
``CombinedExtractor`` flattens and concatenates the three Box keys, so the network
sees the same vector a ``FlattenObservation`` + ``MlpPolicy`` pair would; keeping the
Dict means the saved policy takes the env's own observation (single or batched from a
vector env) with no wrapper to rebuild at ``predict`` time, ``VecNormalize`` keeps
per-key statistics, and the GoalEnv keys stay available for HER.

A run folder written by :func:`train_rl`:

| File               | Content |
|--------------------|---------|
| `model.zip`        | the final SB3 model (PPO, SAC or TD3: `run.json` names it) |
| `vecnormalize.pkl` | the observation (and reward) normalisation statistics at the end |
| `run.json`         | config, budget, seed, wall-clock, versions, commit, learning curve |
| `best/`            | `model.zip` + `vecnormalize.pkl` with the lowest evaluation error |
| `checkpoints/`     | model + VecNormalize per ``checkpoint_freq``; SAC, TD3: the newest's buffer |
| `tb/`              | TensorBoard logs (``eval/final_tracking_error_m`` is the task metric) |
| `evaluations.npz`  | SB3 ``EvalCallback`` returns and episode lengths |
| `replay_buffer.pkl`| SAC and TD3: the replay buffer at the end (for ``resume``) |

Security: SB3 model zips hold pickled Python objects and ``vecnormalize.pkl`` is a
pickle; loading either can run arbitrary code. Load only files you trust (that you
trained yourself). The project's own formats never need pickle.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "HYPERPARAMS_PATH": "hyperparams",
    "TASKS": "hyperparams",
    "ALGORITHMS": "hyperparams",
    "ResolvedHyperparams": "hyperparams",
    "check_hyperparams": "hyperparams",
    "hyperparams_path": "hyperparams",
    "load_hyperparams": "hyperparams",
    "resolve_entry": "hyperparams",
    "MODEL_FILE": "run",
    "RUN_FILE": "run",
    "RUN_FORMAT": "run",
    "RUN_FORMAT_VERSION": "run",
    "VECNORMALIZE_FILE": "run",
    "RLRunError": "run",
    "PPOModelError": "run",
    "read_run": "run",
    "run_dirs": "run",
    "EVAL_SEED_OFFSET": "envs",
    "VECTOR_MODES": "run",
    "make_env": "envs",
    "make_native_vec_env": "envs",
    "_vec_env": "envs",
    "RLAgent": "agent",
    "PPOAgent": "agent",
    "save_normalizer": "agent",
    "RLExperiment": "training",
    "RunPlan": "training",
    "TrainingConfig": "training",
    "plan_run": "training",
    "train_ppo": "training",
    "train_rl": "training",
}
"""Public name -> the submodule that defines it."""

_DEPRECATED = frozenset({"HYPERPARAMS_PATH", "PPOAgent", "PPOModelError", "train_ppo"})
__all__ = sorted(name for name in _EXPORTS if not name.startswith("_") and name not in _DEPRECATED)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'agents.rl' has no attribute {name!r}")
    return getattr(importlib.import_module(f"agents.rl.{module}"), name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))

"""RL hyperparameters: plain YAML values keyed by task, checked before any training.

One file per algorithm, RL Zoo style: ``<algo>.yml`` (``ppo``, ``sac``, ``td3``) with a
``default`` entry and one entry per task, plus variants such as ``ppo_native8.yml``.
They ship inside the package (``agents/rl/hyperparams/``, package data), so a wheel
install finds them; :func:`resolve_hyperparams` takes a shipped name or a path.

Needs no torch: the ``activation_fn`` names resolve to ``torch.nn`` classes only when
:func:`ppo_kwargs` builds SB3's arguments.
"""

from __future__ import annotations

import copy
import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from soft_shape_envs.provenance import json_ready
from soft_shape_envs.tasks import TASK_NAMES

HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"
HYPERPARAMS_PATH = HYPERPARAMS_DIR / "ppo.yml"
"""The shipped PPO hyperparameters, keyed by task (``default`` plus :data:`TASKS`)."""
ALGORITHMS = ("ppo", "sac", "td3")
"""The SB3 algorithms the suite trains (``softarm train --algo``)."""
OFF_POLICY = frozenset({"sac", "td3"})
"""Algorithms with a replay buffer (saved with checkpoints; HER on the goal task)."""


def hyperparams_path(algo: str) -> Path:
    """The shipped hyperparameter file of ``algo``."""
    _check_algo(algo)
    return HYPERPARAMS_DIR / f"{algo}.yml"


def shipped_hyperparams() -> list[str]:
    """Names of the shipped hyperparameter files (``ppo``, ``ppo_native8``, ...)."""
    return sorted(path.stem for path in HYPERPARAMS_DIR.glob("*.yml"))


def resolve_hyperparams(name_or_path: str | Path) -> Path:
    """A hyperparameter file from a path, or from the name of a shipped file
    (``"ppo_native8"`` or ``"ppo_native8.yml"``).

    Raises:
        FileNotFoundError: neither a file nor a shipped name (the message lists them).
    """
    path = Path(name_or_path)
    if path.is_file():
        return path
    shipped = HYPERPARAMS_DIR / (path.name if path.suffix == ".yml" else f"{path.name}.yml")
    if path.parent == Path(".") and shipped.is_file():
        return shipped
    raise FileNotFoundError(
        f"hyperparameter file not found: {name_or_path} (a path, or a shipped name: "
        f"{', '.join(shipped_hyperparams())})"
    )


def _check_algo(algo: str) -> None:
    if algo not in ALGORITHMS:
        raise ValueError(f"algo must be one of {ALGORITHMS}, got {algo!r}")


TASKS = TASK_NAMES
"""The tasks the RL algorithms train on (the task table's names)."""

_INT_KEYS_BY_ALGO = {
    "ppo": frozenset({"n_steps", "batch_size", "n_epochs", "sde_sample_freq"}),
    "sac": frozenset(
        {"buffer_size", "learning_starts", "batch_size", "train_freq", "gradient_steps"}
    ),
    "td3": frozenset(
        {"buffer_size", "learning_starts", "batch_size", "train_freq", "gradient_steps"}
        | {"policy_delay"}
    ),
}
_FLOAT_KEYS_BY_ALGO = {
    "ppo": frozenset(
        {
            "learning_rate",
            "gamma",
            "gae_lambda",
            "clip_range",
            "ent_coef",
            "vf_coef",
            "max_grad_norm",
            "target_kl",
        }
    ),
    "sac": frozenset({"learning_rate", "gamma", "tau", "target_entropy"}),
    "td3": frozenset(
        {
            "learning_rate",
            "gamma",
            "tau",
            "target_policy_noise",
            "target_noise_clip",
            "action_noise_std",
        }
    ),
}
_BOOL_KEYS_BY_ALGO = {
    "ppo": frozenset({"normalize_advantage", "use_sde"}),
    "sac": frozenset({"use_sde"}),
    "td3": frozenset(),
}
_INT_KEYS = _INT_KEYS_BY_ALGO["ppo"]
_FLOAT_KEYS = _FLOAT_KEYS_BY_ALGO["ppo"]
_BOOL_KEYS = _BOOL_KEYS_BY_ALGO["ppo"]
_HER_KEYS = frozenset({"n_sampled_goal", "goal_selection_strategy"})
_GOAL_STRATEGIES = ("future", "final", "episode")
_POLICY_KEYS = frozenset(
    {"net_arch", "log_std_init", "activation_fn", "ortho_init", "full_std", "squash_output"}
)
_NORMALIZE_KEYS = frozenset({"norm_obs", "norm_reward", "clip_obs", "clip_reward", "epsilon"})
_ACTIVATIONS = {"tanh": "Tanh", "relu": "ReLU", "elu": "ELU", "leaky_relu": "LeakyReLU"}
"""``activation_fn`` names of the file -> ``torch.nn`` classes (imported when used)."""


def _merge(base: Mapping[str, Any], update: Mapping[str, Any]) -> dict[str, Any]:
    merged = dict(base)
    for key, value in update.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = _merge(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def check_hyperparams(
    hyperparams: Mapping[str, Any], source: str = "hyperparams", algo: str = "ppo"
) -> None:
    """Raise ``ValueError`` naming the first unknown key or badly typed value."""
    _check_algo(algo)
    int_keys, float_keys = _INT_KEYS_BY_ALGO[algo], _FLOAT_KEYS_BY_ALGO[algo]
    bool_keys = _BOOL_KEYS_BY_ALGO[algo]
    known = int_keys | float_keys | bool_keys | {"policy_kwargs", "normalize"}
    if algo in OFF_POLICY:
        known |= {"her", "ent_coef"} if algo == "sac" else {"her"}
    for key, value in hyperparams.items():
        if key not in known:
            raise ValueError(
                f"{source}: unknown {algo.upper()} hyperparameter {key!r}; known: {sorted(known)}"
            )
        if key == "her":
            _check_her(value, source)
            continue
        if key == "ent_coef" and algo == "sac":
            if not (value == "auto" or _is_number(value)):
                raise ValueError(f"{source}: ent_coef must be 'auto' or a number, got {value!r}")
            continue
        if key in int_keys and (not isinstance(value, int) or isinstance(value, bool)):
            raise ValueError(f"{source}: {key} must be an integer, got {value!r}")
        if key in int_keys and key not in ("sde_sample_freq", "learning_starts") and value < 1:
            raise ValueError(f"{source}: {key} must be >= 1, got {value}")
        if key in float_keys and not (_is_number(value) or (key == "target_kl" and value is None)):
            hint = (
                " (write 3.0e-4: YAML 1.1 reads 3e-4 as a string)" if isinstance(value, str) else ""
            )
            raise ValueError(f"{source}: {key} must be a number, got {value!r}{hint}")
        if key in bool_keys and not isinstance(value, bool):
            raise ValueError(f"{source}: {key} must be true or false, got {value!r}")
    policy = _check_keys(
        hyperparams.get("policy_kwargs", {}), "policy_kwargs", _POLICY_KEYS, source
    )
    if "activation_fn" in policy and policy["activation_fn"] not in _ACTIVATIONS:
        raise ValueError(
            f"{source}: activation_fn must be one of {sorted(_ACTIVATIONS)}, "
            f"got {policy['activation_fn']!r}"
        )
    if "net_arch" in policy:
        _check_net_arch(policy["net_arch"], source)
    _check_keys(hyperparams.get("normalize", {}), "normalize", _NORMALIZE_KEYS, source)


def _check_keys(value: Any, name: str, known: frozenset[str], source: str) -> Mapping[str, Any]:
    """``value`` as a mapping whose keys are all ``known`` (``ValueError`` naming them)."""
    if not isinstance(value, Mapping):
        raise ValueError(f"{source}: {name} must be a mapping, got {value!r}")
    for key in value:
        if key not in known:
            raise ValueError(f"{source}: unknown {name} key {key!r}; known: {sorted(known)}")
    return value


def _check_her(value: Any, source: str) -> None:
    if isinstance(value, bool):
        return
    if not isinstance(value, Mapping) or not set(value) <= _HER_KEYS:
        raise ValueError(
            f"{source}: her must be true, false or a mapping of {sorted(_HER_KEYS)}, got {value!r}"
        )
    strategy = value.get("goal_selection_strategy", "future")
    if strategy not in _GOAL_STRATEGIES:
        raise ValueError(f"{source}: goal_selection_strategy must be one of {_GOAL_STRATEGIES}")
    goals = value.get("n_sampled_goal", 4)
    if not isinstance(goals, int) or isinstance(goals, bool) or goals < 1:
        raise ValueError(f"{source}: n_sampled_goal must be a positive integer, got {goals!r}")


def _check_net_arch(net_arch: Any, source: str) -> None:
    def layers_ok(layers: Any) -> bool:
        return isinstance(layers, list) and all(
            isinstance(n, int) and not isinstance(n, bool) and n > 0 for n in layers
        )

    if isinstance(net_arch, Mapping):
        if set(net_arch) != {"pi", "vf"} or not all(layers_ok(v) for v in net_arch.values()):
            raise ValueError(f"{source}: net_arch must be {{pi: [..], vf: [..]}}, got {net_arch!r}")
    elif not layers_ok(net_arch):
        raise ValueError(f"{source}: net_arch must be a list of layer sizes, got {net_arch!r}")


def load_hyperparams(
    task: str,
    path: Path | str = HYPERPARAMS_PATH,
    overrides: Mapping[str, Any] | None = None,
    algo: str = "ppo",
) -> dict[str, Any]:
    """The hyperparameters of ``task``: the file's ``default`` entry updated by the task's
    entry, then by ``overrides`` (nested mappings merge, other values replace).

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: not a mapping of task -> hyperparameters, an unknown task or key, or
            a badly typed value (the message names it).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{algo.upper()} hyperparameter file not found: {path}")
    try:
        document = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except yaml.YAMLError as error:
        raise ValueError(f"{path}: not valid YAML ({error})") from error
    if not isinstance(document, dict):
        raise ValueError(f"{path}: expected a mapping of task -> hyperparameters")
    unknown = sorted(set(document) - {"default", *TASKS})
    if unknown:
        raise ValueError(f"{path}: unknown task entries {unknown}; tasks: default, {TASKS}")
    if task not in TASKS:
        raise ValueError(f"task must be one of {TASKS}, got {task!r}")
    merged: dict[str, Any] = {}
    for source, entry in (
        (f"{path} [default]", document.get("default")),
        (f"{path} [{task}]", document.get(task)),
        ("overrides", overrides),
    ):
        entry = entry or {}
        if not isinstance(entry, Mapping):
            raise ValueError(f"{source}: expected a mapping, got {entry!r}")
        check_hyperparams(entry, source, algo)
        merged = _merge(merged, entry)
    return merged


def ppo_kwargs(hyperparams: Mapping[str, Any]) -> dict[str, Any]:
    """SB3 ``PPO(...)`` keyword arguments (``activation_fn`` resolved to torch.nn)."""
    kwargs = {k: v for k, v in hyperparams.items() if k not in ("policy_kwargs", "normalize")}
    policy = dict(hyperparams.get("policy_kwargs", {}))
    if "activation_fn" in policy:
        import torch

        policy["activation_fn"] = getattr(torch.nn, _ACTIVATIONS[policy["activation_fn"]])
    if isinstance(policy.get("net_arch"), Mapping):
        policy["net_arch"] = dict(policy["net_arch"])
    kwargs["policy_kwargs"] = policy
    return kwargs


def algo_kwargs(algo: str, hyperparams: Mapping[str, Any], goal_task: bool) -> dict[str, Any]:
    """SB3 keyword arguments of ``algo`` (``her``, ``action_noise_std`` and
    ``activation_fn`` resolved to SB3 and torch objects)."""
    _check_algo(algo)
    if algo == "ppo":
        return ppo_kwargs(hyperparams)
    kwargs = ppo_kwargs({k: v for k, v in hyperparams.items() if k not in ("her",)})
    policy = kwargs["policy_kwargs"]
    if isinstance(policy.get("net_arch"), dict):
        raise ValueError(f"{algo}: net_arch must be a list of layer sizes for SAC and TD3")
    her = hyperparams.get("her", goal_task)
    if her:
        from stable_baselines3 import HerReplayBuffer

        kwargs["replay_buffer_class"] = HerReplayBuffer
        kwargs["replay_buffer_kwargs"] = dict(her) if isinstance(her, Mapping) else {}
    if algo == "td3":
        std = kwargs.pop("action_noise_std", 0.1)
        import numpy as np
        from stable_baselines3.common.noise import NormalActionNoise

        kwargs["action_noise"] = NormalActionNoise(np.zeros(10), std * np.ones(10))
    return kwargs


def hyperparams_digest(hyperparams: Mapping[str, Any]) -> str:
    """The sha256 of resolved hyperparameters (their sorted-key JSON): one name for one
    configuration, the same in a tuning study's identity and a leaderboard row."""
    text = json.dumps(json_ready(hyperparams), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def normalize_kwargs(hyperparams: Mapping[str, Any]) -> dict[str, Any]:
    """``VecNormalize(...)`` keyword arguments; rewards are scaled with the run's gamma."""
    kwargs = dict(hyperparams.get("normalize", {}))
    kwargs["gamma"] = float(hyperparams.get("gamma", 0.99))  # reward scaling discount
    return kwargs

"""PPO hyperparameters: plain YAML values keyed by task, checked before any training.

Needs no torch: the ``activation_fn`` names resolve to ``torch.nn`` classes only when
:func:`ppo_kwargs` builds SB3's arguments.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from soft_shape_envs.tasks import TASK_NAMES

HYPERPARAMS_PATH = Path(__file__).resolve().parents[2] / "hyperparams" / "ppo.yml"
"""The shipped hyperparameters, keyed by task (``default`` plus :data:`TASKS`)."""
TASKS = TASK_NAMES
"""The tasks PPO trains on (the task table's names)."""

_INT_KEYS = frozenset({"n_steps", "batch_size", "n_epochs", "sde_sample_freq"})
_FLOAT_KEYS = frozenset(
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
)
_BOOL_KEYS = frozenset({"normalize_advantage", "use_sde"})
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


def check_hyperparams(hyperparams: Mapping[str, Any], source: str = "hyperparams") -> None:
    """Raise ``ValueError`` naming the first unknown key or badly typed value."""
    known = _INT_KEYS | _FLOAT_KEYS | _BOOL_KEYS | {"policy_kwargs", "normalize"}
    for key, value in hyperparams.items():
        if key not in known:
            raise ValueError(
                f"{source}: unknown PPO hyperparameter {key!r}; known: {sorted(known)}"
            )
        if key in _INT_KEYS and (not isinstance(value, int) or isinstance(value, bool)):
            raise ValueError(f"{source}: {key} must be an integer, got {value!r}")
        if key in _INT_KEYS and key != "sde_sample_freq" and value < 1:
            raise ValueError(f"{source}: {key} must be >= 1, got {value}")
        if key in _FLOAT_KEYS and not (_is_number(value) or (key == "target_kl" and value is None)):
            hint = (
                " (write 3.0e-4: YAML 1.1 reads 3e-4 as a string)" if isinstance(value, str) else ""
            )
            raise ValueError(f"{source}: {key} must be a number, got {value!r}{hint}")
        if key in _BOOL_KEYS and not isinstance(value, bool):
            raise ValueError(f"{source}: {key} must be true or false, got {value!r}")
    policy = hyperparams.get("policy_kwargs", {})
    if not isinstance(policy, Mapping):
        raise ValueError(f"{source}: policy_kwargs must be a mapping, got {policy!r}")
    for key in policy:
        if key not in _POLICY_KEYS:
            raise ValueError(
                f"{source}: unknown policy_kwargs key {key!r}; known: {sorted(_POLICY_KEYS)}"
            )
    if "activation_fn" in policy and policy["activation_fn"] not in _ACTIVATIONS:
        raise ValueError(
            f"{source}: activation_fn must be one of {sorted(_ACTIVATIONS)}, "
            f"got {policy['activation_fn']!r}"
        )
    if "net_arch" in policy:
        _check_net_arch(policy["net_arch"], source)
    normalize = hyperparams.get("normalize", {})
    if not isinstance(normalize, Mapping):
        raise ValueError(f"{source}: normalize must be a mapping, got {normalize!r}")
    for key in normalize:
        if key not in _NORMALIZE_KEYS:
            raise ValueError(
                f"{source}: unknown normalize key {key!r}; known: {sorted(_NORMALIZE_KEYS)}"
            )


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
        raise FileNotFoundError(f"PPO hyperparameter file not found: {path}")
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
        check_hyperparams(entry, source)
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


def normalize_kwargs(hyperparams: Mapping[str, Any]) -> dict[str, Any]:
    """``VecNormalize(...)`` keyword arguments; rewards are scaled with PPO's gamma."""
    kwargs = dict(hyperparams.get("normalize", {}))
    kwargs["gamma"] = float(hyperparams.get("gamma", 0.99))  # reward scaling discount
    return kwargs

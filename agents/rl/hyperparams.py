"""RL hyperparameters: RL Zoo files, checked against SB3's own constructors.

One file per algorithm (``ppo``, ``sac``, ``td3``, plus variants such as
``ppo_native8``), shipped inside the package (``agents/rl/hyperparams/``). Each is a
real RL Zoo file: ``python -m rl_zoo3.train --gym-packages soft_shape_envs --env
SoftArmShapeC-v0 -conf <file>`` reads it as ``softarm train`` does. An entry per task
env id (:func:`soft_shape_envs.tasks.task_env_id`), ``default`` for any other id, with
RL Zoo's keys: ``policy``, ``n_timesteps``, ``n_envs``, ``env_kwargs``, ``normalize``,
``policy_kwargs`` as RL Zoo's string (``"dict(net_arch=[64, 64], activation_fn=nn.Tanh)"``),
``noise_type``/``noise_std``, ``replay_buffer_class: HerReplayBuffer`` with
``replay_buffer_kwargs``, schedules as ``lin_<initial value>``; every other key is an
argument of the SB3 constructor. Nothing is ``eval``'d (:mod:`agents.rl.zoo`).

An entry resolves to two things (:class:`ResolvedHyperparams`): the run's settings
(``n_timesteps``, ``n_envs``, ``env_kwargs``) and the *recorded hyperparameters*, the
plain, JSON-ready form that ``run.json`` keeps and :func:`hyperparams_digest` names: SB3
arguments plus ``policy_kwargs`` (``activation_fn`` as a name such as ``"tanh"``),
``normalize`` (``VecNormalize`` arguments), and for SAC and TD3 ``her`` (false, true or
``HerReplayBuffer`` arguments) and ``action_noise_std``. Overrides (``train_rl``'s
``hyperparams``, ``softarm train --hyperparams KEY=VALUE``) may use either form and
merge key by key into nested mappings. Files of the earlier format (keyed by task
name, ``default`` merged into each task's entry, the recorded form's values) still load.

Reading a file needs no torch; checking it imports SB3, whose constructors' signatures
are the reference (:func:`check_hyperparams`).
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import inspect
import json
import re
import types
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Union, get_args, get_origin

import yaml

from agents.rl.zoo import Name, parse_expression
from soft_shape_envs import MAX_EPISODE_STEPS
from soft_shape_envs.provenance import json_ready
from soft_shape_envs.tasks import GOAL_TASK, TASK_NAMES, task_env_id, task_names

HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"
ALGORITHMS = ("ppo", "sac", "td3")
"""The SB3 algorithms the suite trains (``softarm train --algo``)."""
OFF_POLICY = frozenset({"sac", "td3"})
"""Algorithms with a replay buffer (saved with checkpoints; HER on the goal task)."""
POLICY = "MultiInputPolicy"
"""The SB3 policy of every run: the env's Dict observation (see :mod:`agents.rl`)."""
TASKS = TASK_NAMES
"""The tasks the RL algorithms train on (the task table's names)."""
DEFAULT_ENTRY = "default"
"""The entry RL Zoo (and this loader) use for an env id the file does not list."""

ACTIVATIONS = {
    "tanh": "Tanh",
    "relu": "ReLU",
    "elu": "ELU",
    "leaky_relu": "LeakyReLU",
    "silu": "SiLU",
    "gelu": "GELU",
    "selu": "SELU",
    "sigmoid": "Sigmoid",
    "softplus": "Softplus",
}
"""Recorded ``activation_fn`` names -> ``torch.nn`` classes (``nn.Tanh`` in RL Zoo's form)."""
_SET_BY_TRAINING = frozenset(
    ["self", "policy", "env", "seed", "device", "verbose", "tensorboard_log"]
    + ["_init_setup_model", "action_noise", "replay_buffer_class", "replay_buffer_kwargs"]
)
"""Constructor arguments that ``train_rl`` sets (the replay buffer and action noise
through ``her`` and ``noise_type``/``noise_std``)."""
_UNAPPLIED_ZOO_KEYS = (
    "env_wrapper",
    "vec_env_wrapper",
    "frame_stack",
    "callback",
    "monitor_kwargs",
)
"""RL Zoo keys ``softarm train`` reads but cannot apply (only empty values pass)."""
_AT_LEAST_ONE = frozenset(
    ["n_steps", "batch_size", "n_epochs", "buffer_size", "policy_delay", "target_update_interval"]
)
_SCHEDULE = re.compile(r"^lin_([-+0-9.eE]+)$")
_OFF_POLICY_EXTRA_KEYS = frozenset(["her", "action_noise_std", "action_noise_type"])
_EXTRA_KEYS = {
    "ppo": frozenset(["policy_kwargs", "normalize"]),
    "sac": frozenset(["policy_kwargs", "normalize"]) | _OFF_POLICY_EXTRA_KEYS,
    "td3": frozenset(["policy_kwargs", "normalize"]) | _OFF_POLICY_EXTRA_KEYS,
}
"""Recorded keys that are not constructor arguments, per algorithm."""
NOISE_TYPES = ("normal", "ornstein-uhlenbeck")
TD3_NOISE_STD = 0.1
"""TD3's exploration noise when its hyperparameters name none (as before RL Zoo files)."""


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


# -- reading a file -----------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class ResolvedHyperparams:
    """One task's entry of a file, with overrides: what ``train_rl`` trains with.

    Attributes:
        hyperparams: the recorded hyperparameters (``run.json``'s ``config.hyperparams``).
        n_timesteps: the file's budget in env steps (RL Zoo's ``n_timesteps``), if any.
        n_envs: the file's number of parallel envs, if any.
        env_kwargs: ``gym.make`` arguments the entry sets (``random_target_split``, ...).
    """

    hyperparams: dict[str, Any]
    n_timesteps: int | None = None
    n_envs: int | None = None
    env_kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)


def _read_document(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise FileNotFoundError(f"hyperparameter file not found: {path}")
    try:
        document = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except yaml.YAMLError as error:
        raise ValueError(f"{path}: not valid YAML ({error})") from error
    if not isinstance(document, dict):
        raise ValueError(f"{path}: expected a mapping of env id -> hyperparameters")
    return document


def _is_env_id(key: Any) -> bool:
    return isinstance(key, str) and re.search(r"-v\d+$", key) is not None


def _file_entries(path: Path, task: str) -> list[tuple[str, Any]]:
    """The entries of ``path`` that make ``task``'s, in merge order, with their names.

    An RL Zoo file gives one entry: the task's env id, else ``default``. A file of the
    earlier format (keys are task names) gives ``default`` and then the task's entry.
    """
    document = _read_document(path)
    env_id = task_env_id(task)
    legacy = [key for key in document if key != DEFAULT_ENTRY and not _is_env_id(key)]
    if legacy:
        unknown = sorted(set(map(str, legacy)) - set(task_names()))
        if unknown:
            raise ValueError(
                f"{path}: unknown task entries {unknown}; an RL Zoo file is keyed by env "
                f"id (e.g. {env_id}) or default, the earlier format by task {task_names()}"
            )
        if any(_is_env_id(key) for key in document):
            raise ValueError(f"{path}: mixes env id entries and task name entries")
        names = (DEFAULT_ENTRY, task)
        return [(f"{path} [{name}]", document.get(name)) for name in names]
    for name in (env_id, DEFAULT_ENTRY):
        if name in document:
            return [(f"{path} [{name}]", document[name])]
    raise ValueError(f"{path}: no entry for {env_id} and no {DEFAULT_ENTRY} entry")


def resolve_entry(
    task: str,
    path: Path | str | None = None,
    overrides: Mapping[str, Any] | None = None,
    algo: str = "ppo",
) -> ResolvedHyperparams:
    """``task``'s entry of ``path`` (default the shipped ``<algo>.yml``) updated by
    ``overrides`` (either form; nested mappings merge, other values replace), checked.

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: not a mapping of env id -> hyperparameters, no entry for the task, an
            unknown key or a badly typed value (the message names it and its source).
    """
    _check_algo(algo)
    if task not in task_names():
        raise ValueError(f"task must be one of {task_names()}, got {task!r}")
    path = Path(path) if path is not None else hyperparams_path(algo)
    merged: dict[str, Any] = {}
    settings: dict[str, Any] = {"env_kwargs": {}}
    for source, entry in (*_file_entries(path, task), ("overrides", overrides)):
        if not isinstance(entry or {}, Mapping):
            raise ValueError(f"{source}: expected a mapping, got {entry!r}")
        recorded, run = recorded_form(entry or {}, source)
        check_hyperparams(recorded, source, algo)
        merged = merge_hyperparams(merged, recorded)
        settings = {
            **settings,
            **run,
            "env_kwargs": {**settings["env_kwargs"], **run.get("env_kwargs", {})},
        }
    check_hyperparams(merged, f"{path} [{task}] with overrides", algo)
    return ResolvedHyperparams(hyperparams=merged, **settings)


def load_hyperparams(
    task: str,
    path: Path | str | None = None,
    overrides: Mapping[str, Any] | None = None,
    algo: str = "ppo",
) -> dict[str, Any]:
    """The recorded hyperparameters of ``task`` (:func:`resolve_entry`'s)."""
    return resolve_entry(task, path, overrides, algo).hyperparams


def merge_hyperparams(base: Mapping[str, Any], update: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` updated by ``update``: nested mappings merge key by key, other values
    replace (copies: neither argument changes)."""
    merged = dict(base)
    for key, value in update.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = merge_hyperparams(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def check_her_start(
    algo: str,
    target: str,
    hyperparams: Mapping[str, Any],
    n_envs: int,
    env_kwargs: Mapping[str, Any] | None = None,
) -> None:
    """``ValueError`` if HER relabels (an off-policy algorithm on the goal task, unless
    ``her`` is false) and ``learning_starts`` does not exceed one episode of every arm:
    HER samples finished episodes only."""
    if algo not in OFF_POLICY or not hyperparams.get("her", target == GOAL_TASK):
        return
    episode = int((env_kwargs or {}).get("max_episode_steps", MAX_EPISODE_STEPS))
    starts = int(hyperparams.get("learning_starts", 100))  # SB3's default
    if starts <= n_envs * episode:
        raise ValueError(
            f"learning_starts {starts} must exceed n_envs x episode length = {n_envs} x "
            f"{episode} with HER (it samples only finished episodes); raise learning_starts "
            "in the hyperparameters"
        )


# -- RL Zoo's form -> the recorded form ---------------------------------------------------


def recorded_form(entry: Mapping[str, Any], source: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(recorded hyperparameters, run settings)`` of an entry in RL Zoo's form (or
    already in the recorded form: its keys pass through unchanged)."""
    recorded = copy.deepcopy(dict(entry))
    run: dict[str, Any] = {}
    policy = recorded.pop("policy", POLICY)
    if policy != POLICY:
        raise ValueError(f"{source}: policy must be {POLICY} (the env's Dict observation)")
    if "n_timesteps" in recorded:
        run["n_timesteps"] = _count(recorded.pop("n_timesteps"), "n_timesteps", source)
    if "n_envs" in recorded:
        run["n_envs"] = _count(recorded.pop("n_envs"), "n_envs", source)
    env_kwargs = recorded.pop("env_kwargs", None) or {}
    if not isinstance(env_kwargs, Mapping):
        raise ValueError(f"{source}: env_kwargs must be a mapping, got {env_kwargs!r}")
    run["env_kwargs"] = dict(env_kwargs)
    for key in _UNAPPLIED_ZOO_KEYS:
        if recorded.pop(key, None):
            raise ValueError(
                f"{source}: softarm train does not apply RL Zoo's {key} (its vector envs "
                "take no wrapper); train with python -m rl_zoo3.train for that"
            )
    if isinstance(recorded.get("policy_kwargs"), str):
        recorded["policy_kwargs"] = _policy_kwargs(recorded["policy_kwargs"], source)
    if "normalize" in recorded:
        recorded["normalize"] = _normalize(recorded["normalize"], source)
    if "replay_buffer_class" in recorded or "replay_buffer_kwargs" in recorded:
        recorded["her"] = _her(recorded, source)
    if "noise_type" in recorded or "noise_std" in recorded:
        noise_type, std = recorded.pop("noise_type", "normal"), recorded.pop("noise_std", None)
        if noise_type is not None and noise_type.strip() not in NOISE_TYPES:
            raise ValueError(f"{source}: noise_type must be one of {NOISE_TYPES} or null")
        recorded["action_noise_std"] = None if noise_type is None else std
        if noise_type is not None and noise_type.strip() != "normal":
            recorded["action_noise_type"] = noise_type.strip()
    return recorded, run


def _count(value: Any, key: str, source: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | float) or value != int(value):
        raise ValueError(f"{source}: {key} must be a whole number, got {value!r}")
    if value < 1:
        raise ValueError(f"{source}: {key} must be >= 1, got {value!r}")
    return int(value)


def _policy_kwargs(text: str, source: str) -> dict[str, Any]:
    value = parse_expression(text, f"{source} policy_kwargs")
    if not isinstance(value, dict):
        raise ValueError(f"{source}: policy_kwargs must be dict(...), got {text!r}")
    names = {cls: name for name, cls in ACTIVATIONS.items()}
    for key, item in value.items():
        if isinstance(item, Name):
            if key != "activation_fn" or item.last not in names:
                raise ValueError(
                    f"{source}: policy_kwargs {key}={item.dotted} is not supported: names "
                    f"are torch.nn activations for activation_fn ({sorted(names)})"
                )
            value[key] = names[item.last]
    return value


def _normalize(value: Any, source: str) -> Any:
    if isinstance(value, bool):  # RL Zoo: true is VecNormalize's defaults
        return {} if value else {"norm_obs": False, "norm_reward": False}
    if isinstance(value, str):
        value = parse_expression(value, f"{source} normalize")
    if not isinstance(value, Mapping):
        raise ValueError(f"{source}: normalize must be true, false or a mapping, got {value!r}")
    return dict(value)


def _her(recorded: dict[str, Any], source: str) -> Any:
    buffer = recorded.pop("replay_buffer_class", None)
    kwargs = recorded.pop("replay_buffer_kwargs", None) or {}
    if isinstance(kwargs, str):
        kwargs = parse_expression(kwargs, f"{source} replay_buffer_kwargs")
    name = buffer.last if isinstance(buffer, Name) else buffer
    if isinstance(name, str):
        name = name.rsplit(".", 1)[-1]
    if name is None and not kwargs:
        return False
    if name != "HerReplayBuffer":
        raise ValueError(
            f"{source}: replay_buffer_class must be HerReplayBuffer or null, got {buffer!r}"
        )
    return dict(kwargs) if kwargs else True


# -- checking against SB3 -----------------------------------------------------------------


def _algorithm_class(algo: str) -> Any:
    import stable_baselines3

    return getattr(stable_baselines3, algo.upper())


def constructor_parameters(algo: str) -> dict[str, Any]:
    """The arguments of SB3's ``<ALGO>(...)`` a file may set, with their annotations."""
    parameters = inspect.signature(_algorithm_class(algo).__init__).parameters
    return {k: p.annotation for k, p in parameters.items() if k not in _SET_BY_TRAINING}


def policy_parameters(algo: str) -> dict[str, Any]:
    """The arguments of the algorithm's ``MultiInputPolicy`` (its ``policy_kwargs``)."""
    policy = _algorithm_class(algo).policy_aliases[POLICY]
    skipped = {"self", "observation_space", "action_space", "lr_schedule"}
    parameters = inspect.signature(policy.__init__).parameters
    return {k: p.annotation for k, p in parameters.items() if k not in skipped}


def check_hyperparams(
    hyperparams: Mapping[str, Any], source: str = "hyperparams", algo: str = "ppo"
) -> None:
    """Raise ``ValueError`` naming the first key that SB3's constructor (or policy,
    ``VecNormalize``, ``HerReplayBuffer``) does not take, or a value of the wrong type."""
    _check_algo(algo)
    parameters = constructor_parameters(algo)
    known = set(parameters) | _EXTRA_KEYS[algo]
    for key, value in hyperparams.items():
        if key in _SET_BY_TRAINING:
            raise ValueError(f"{source}: {key} is set by the training run, not the file")
        if key not in known:
            raise ValueError(
                f"{source}: unknown {algo.upper()} hyperparameter {key!r} (not an argument "
                f"of stable_baselines3.{algo.upper()}); known: {sorted(known)}"
            )
        if key in parameters:
            _check_value(key, value, parameters[key], source)
    _check_policy_kwargs(hyperparams.get("policy_kwargs", {}), algo, source)
    _check_mapping(hyperparams.get("normalize", {}), "normalize", _normalize_parameters(), source)
    her = hyperparams.get("her", False)
    if not isinstance(her, bool):
        _check_mapping(her, "her", _her_parameters(), source)
    std = hyperparams.get("action_noise_std")
    if std is not None and not (_is_number(std) and std >= 0):
        raise ValueError(f"{source}: action_noise_std must be a number >= 0, got {std!r}")
    noise_type = hyperparams.get("action_noise_type", "normal")
    if noise_type not in NOISE_TYPES:
        raise ValueError(f"{source}: action_noise_type must be one of {NOISE_TYPES}")


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _check_value(key: str, value: Any, annotation: Any, source: str) -> None:
    if isinstance(value, str) and _accepts_callable(annotation):
        if _SCHEDULE.match(value) and _is_float(value[4:]):
            return
        if not _fits(value, annotation):
            raise ValueError(
                f"{source}: {key} must be a number or lin_<initial value> (write 3.0e-4: "
                f"YAML 1.1 reads 3e-4 as a string), got {value!r}"
            )
    if not _fits(value, annotation):
        hint = " (write 3.0e-4: YAML 1.1 reads 3e-4 as a string)" if isinstance(value, str) else ""
        raise ValueError(f"{source}: {key} must be {_describe(annotation)}, got {value!r}{hint}")
    if key in _AT_LEAST_ONE and value < 1:
        raise ValueError(f"{source}: {key} must be >= 1, got {value}")


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _options(annotation: Any) -> tuple[Any, ...]:
    if get_origin(annotation) in (Union, types.UnionType):
        return get_args(annotation)
    return (annotation,)


def _accepts_callable(annotation: Any) -> bool:
    return any(get_origin(a) is Callable or a is Callable for a in _options(annotation))


def _fits(value: Any, annotation: Any) -> bool:
    """Whether a YAML value fits an SB3 annotation (unknown annotations accept anything)."""
    if annotation is inspect.Parameter.empty or annotation is Any:
        return True
    if len(_options(annotation)) > 1:
        return any(_fits(value, option) for option in _options(annotation))
    origin = get_origin(annotation)
    if annotation is type(None):
        return value is None
    if annotation is bool:
        return isinstance(value, bool)
    if annotation is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if annotation is float:
        return _is_number(value)
    if annotation is str:
        return isinstance(value, str)
    if origin is tuple:
        args = get_args(annotation)
        return (
            isinstance(value, list | tuple)
            and len(value) == len(args)
            and all(_fits(item, arg) for item, arg in zip(value, args, strict=True))
        )
    if origin is list or annotation is list:
        return isinstance(value, list)
    if origin in (dict, Mapping) or annotation is dict:
        return isinstance(value, Mapping)
    if origin is type or origin is Callable or annotation is Callable:
        return False  # no class or function comes from a YAML value
    return not isinstance(annotation, type) or isinstance(value, annotation)


def _describe(annotation: Any) -> str:
    words = {int: "an integer", float: "a number", bool: "true or false", str: "a string"}
    words[type(None)] = "null"
    parts = []
    for option in _options(annotation):
        if option in words:
            parts.append(words[option])
        elif get_origin(option) is tuple:
            parts.append(
                f"a list [{', '.join(getattr(a, '__name__', str(a)) for a in get_args(option))}]"
            )
        elif get_origin(option) is not type:
            parts.append(getattr(option, "__name__", str(option)))
    return " or ".join(parts)


def _check_mapping(value: Any, name: str, parameters: Mapping[str, Any], source: str) -> None:
    if not isinstance(value, Mapping):
        raise ValueError(f"{source}: {name} must be a mapping, got {value!r}")
    for key, item in value.items():
        if key not in parameters:
            raise ValueError(f"{source}: unknown {name} key {key!r}; known: {sorted(parameters)}")
        if not _fits(item, parameters[key]):
            raise ValueError(
                f"{source}: {name} {key} must be {_describe(parameters[key])}, got {item!r}"
            )


def _normalize_parameters() -> dict[str, Any]:
    from stable_baselines3.common.vec_env import VecNormalize

    parameters = inspect.signature(VecNormalize.__init__).parameters
    skipped = {"self", "venv", "training", "gamma"}  # gamma: the algorithm's
    return {k: p.annotation for k, p in parameters.items() if k not in skipped}


def _her_parameters() -> dict[str, Any]:
    from stable_baselines3 import HerReplayBuffer

    parameters = inspect.signature(HerReplayBuffer.__init__).parameters
    keys = ("n_sampled_goal", "goal_selection_strategy", "copy_info_dict")
    return {key: parameters[key].annotation for key in keys}


def _check_policy_kwargs(policy: Any, algo: str, source: str) -> None:
    parameters = policy_parameters(algo)
    if not isinstance(policy, Mapping):
        raise ValueError(f"{source}: policy_kwargs must be a mapping, got {policy!r}")
    for key, value in policy.items():
        if key not in parameters:
            raise ValueError(
                f"{source}: unknown policy_kwargs key {key!r} (not an argument of "
                f"{algo.upper()}'s {POLICY}); known: {sorted(parameters)}"
            )
        if key == "activation_fn":
            if value not in ACTIVATIONS:
                raise ValueError(
                    f"{source}: activation_fn must be one of {sorted(ACTIVATIONS)} "
                    f"(nn.Tanh, ... in RL Zoo's policy_kwargs string), got {value!r}"
                )
        elif key == "net_arch":
            _check_net_arch(value, algo, source)
        elif not _fits(value, parameters[key]):
            raise ValueError(
                f"{source}: policy_kwargs {key} must be {_describe(parameters[key])}, got {value!r}"
            )


def _check_net_arch(net_arch: Any, algo: str, source: str) -> None:
    def layers_ok(layers: Any) -> bool:
        return isinstance(layers, list) and all(
            isinstance(n, int) and not isinstance(n, bool) and n > 0 for n in layers
        )

    heads = {"pi", "vf"} if algo == "ppo" else {"pi", "qf"}
    if isinstance(net_arch, Mapping):
        if set(net_arch) != heads or not all(layers_ok(v) for v in net_arch.values()):
            raise ValueError(
                f"{source}: net_arch must be a list of layer sizes or "
                f"dict({'=[..], '.join(sorted(heads))}=[..]) for {algo.upper()}, got {net_arch!r}"
            )
    elif not layers_ok(net_arch):
        raise ValueError(f"{source}: net_arch must be a list of layer sizes, got {net_arch!r}")


# -- the recorded form -> SB3's arguments -------------------------------------------------


def algo_kwargs(
    algo: str, hyperparams: Mapping[str, Any], goal_task: bool, n_actions: int | None = None
) -> dict[str, Any]:
    """SB3 keyword arguments of ``algo`` from recorded ``hyperparams``: schedules
    (``lin_<x>``), ``train_freq`` lists, ``activation_fn``, ``her`` (default: on for the
    goal task) and the action noise (sized ``n_actions``, the env's action dimension)."""
    _check_algo(algo)
    skipped = ("policy_kwargs", "normalize", "her", "action_noise_std", "action_noise_type")
    kwargs = {k: v for k, v in hyperparams.items() if k not in skipped}
    for key, value in kwargs.items():
        if isinstance(value, str) and _SCHEDULE.match(value):
            from stable_baselines3.common.utils import LinearSchedule

            kwargs[key] = LinearSchedule(float(value[4:]), 0.0, 1.0)  # RL Zoo's lin_<x>
    if isinstance(kwargs.get("train_freq"), list):
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    kwargs["policy_kwargs"] = _sb3_policy_kwargs(hyperparams.get("policy_kwargs", {}))
    if algo in OFF_POLICY:
        her = hyperparams.get("her", goal_task)
        if her:
            from stable_baselines3 import HerReplayBuffer

            kwargs["replay_buffer_class"] = HerReplayBuffer
            kwargs["replay_buffer_kwargs"] = dict(her) if isinstance(her, Mapping) else {}
        default_std = TD3_NOISE_STD if algo == "td3" else None
        std = hyperparams.get("action_noise_std", default_std)
        if std is not None:
            kwargs["action_noise"] = _action_noise(
                hyperparams.get("action_noise_type", "normal"), std, n_actions
            )
    return kwargs


def _sb3_policy_kwargs(policy: Mapping[str, Any]) -> dict[str, Any]:
    resolved = copy.deepcopy(dict(policy))
    if "activation_fn" in resolved:
        import torch

        resolved["activation_fn"] = getattr(torch.nn, ACTIVATIONS[resolved["activation_fn"]])
    return resolved


def _action_noise(noise_type: str, std: float, n_actions: int | None) -> Any:
    import numpy as np
    from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

    if n_actions is None:
        raise ValueError("action noise needs n_actions, the env's action dimension")
    noise_class = NormalActionNoise if noise_type == "normal" else OrnsteinUhlenbeckActionNoise
    return noise_class(np.zeros(n_actions), std * np.ones(n_actions))


def normalize_kwargs(hyperparams: Mapping[str, Any]) -> dict[str, Any]:
    """``VecNormalize(...)`` keyword arguments; rewards are scaled with the run's gamma."""
    kwargs = dict(hyperparams.get("normalize", {}))
    kwargs["gamma"] = float(hyperparams.get("gamma", 0.99))  # reward scaling discount
    return kwargs


def hyperparams_digest(hyperparams: Mapping[str, Any]) -> str:
    """The sha256 of resolved hyperparameters (their sorted-key JSON): one name for one
    configuration, the same in a tuning study's identity and a leaderboard row."""
    text = json.dumps(json_ready(hyperparams), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


# -- the recorded form -> RL Zoo's form ---------------------------------------------------


def zoo_entry(
    hyperparams: Mapping[str, Any],
    n_timesteps: int | None = None,
    n_envs: int | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """An RL Zoo file's entry for recorded ``hyperparams`` (what ``best.yml`` holds):
    ``policy_kwargs`` as RL Zoo's string, ``her`` as ``replay_buffer_class``, the action
    noise as ``noise_type``/``noise_std``. :func:`recorded_form` inverts it."""
    from agents.rl.zoo import expression

    entry: dict[str, Any] = {"policy": POLICY}
    entry.update({k: v for k, v in (("n_timesteps", n_timesteps), ("n_envs", n_envs)) if v})
    for key, value in hyperparams.items():
        if key == "policy_kwargs":
            policy = dict(value)
            if "activation_fn" in policy:
                policy["activation_fn"] = Name(f"nn.{ACTIVATIONS[policy['activation_fn']]}")
            entry[key] = expression(policy)
        elif key == "her":
            entry["replay_buffer_class"] = "HerReplayBuffer" if value else None
            if isinstance(value, Mapping):
                entry["replay_buffer_kwargs"] = dict(value)
        elif key == "action_noise_std":
            entry["noise_type"] = (
                hyperparams.get("action_noise_type", "normal") if value is not None else None
            )
            entry["noise_std"] = value
        elif key != "action_noise_type":
            entry[key] = copy.deepcopy(value)
    if env_kwargs:
        entry["env_kwargs"] = dict(env_kwargs)
    return entry


_DEPRECATED = {
    "HYPERPARAMS_PATH": ("hyperparams_path('ppo')", lambda: hyperparams_path("ppo")),
    "ppo_kwargs": (
        "algo_kwargs('ppo', hyperparams, goal_task)",
        lambda: lambda hyperparams: algo_kwargs("ppo", hyperparams, goal_task=False),
    ),
}
"""Former names (from when PPO was the only algorithm), kept one release."""


def __getattr__(name: str) -> Any:
    if name in _DEPRECATED:
        import warnings

        replacement, value = _DEPRECATED[name]
        warnings.warn(
            f"agents.rl.hyperparams.{name} is deprecated; use {replacement}",
            DeprecationWarning,
            stacklevel=2,
        )
        return value()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

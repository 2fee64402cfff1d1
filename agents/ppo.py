"""Stable-Baselines3 PPO baseline: :func:`train_ppo` and :class:`PPOAgent`.

Policy: SB3's ``MultiInputPolicy`` on the env's Dict observation. Its
``CombinedExtractor`` flattens and concatenates the three Box keys, so the network
sees the same vector a ``FlattenObservation`` + ``MlpPolicy`` pair would; keeping the
Dict means the saved policy takes the env's own observation (single or batched from a
vector env) with no wrapper to rebuild at ``predict`` time, ``VecNormalize`` keeps
per-key statistics, and the GoalEnv keys stay available for HER later.

A run folder written by :func:`train_ppo`:

| File               | Content |
|--------------------|---------|
| `model.zip`        | the final SB3 PPO model |
| `vecnormalize.pkl` | the observation (and reward) normalisation statistics at the end |
| `run.json`         | config, budget, seed, wall-clock, versions, commit, learning curve |
| `best/`            | `model.zip` + `vecnormalize.pkl` with the lowest evaluation error |
| `checkpoints/`     | SB3 ``CheckpointCallback`` snapshots (with their VecNormalize) |
| `tb/`              | TensorBoard logs (``eval/final_tracking_error_m`` is the task metric) |
| `evaluations.npz`  | SB3 ``EvalCallback`` returns and episode lengths |

Security: SB3 model zips hold pickled Python objects and ``vecnormalize.pkl`` is a
pickle; loading either can run arbitrary code. Load only files you trust (that you
trained yourself). The project's own formats never need pickle.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import json
import os
import pickle
import platform
import subprocess
import time
from collections.abc import Mapping, Sequence
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym
import numpy as np
import torch
import yaml
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import (
    BaseCallback,
    CallbackList,
    CheckpointCallback,
    EvalCallback,
)
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import (
    DummyVecEnv,
    SubprocVecEnv,
    VecEnv,
    VecNormalize,
)

from agents.vec_adapter import GymnasiumVecEnvAdapter, ProcessSplitVecEnv
from soft_shape_envs.dataset import atomic_write_bytes, atomic_write_text

RUN_FORMAT = "softarm-ppo-run"
RUN_FORMAT_VERSION = 1
MODEL_FILE = "model.zip"
VECNORMALIZE_FILE = "vecnormalize.pkl"
RUN_FILE = "run.json"
ENV_ID = "SoftArmShape-v0"
TASKS = ("tip", "C", "S", "U", "random")
EVAL_SEED_OFFSET = 10_000
"""Evaluation envs are seeded ``seed + EVAL_SEED_OFFSET``, apart from training envs."""
HYPERPARAMS_PATH = Path(__file__).resolve().parent.parent / "hyperparams" / "ppo.yml"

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
_ACTIVATIONS: dict[str, type[torch.nn.Module]] = {
    "tanh": torch.nn.Tanh,
    "relu": torch.nn.ReLU,
    "elu": torch.nn.ELU,
    "leaky_relu": torch.nn.LeakyReLU,
}


class PPOModelError(ValueError):
    """A PPO model folder is missing, incomplete, corrupt or of another format."""


# -- hyperparameters ---------------------------------------------------------------------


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


def _ppo_kwargs(hyperparams: Mapping[str, Any]) -> dict[str, Any]:
    kwargs = {k: v for k, v in hyperparams.items() if k not in ("policy_kwargs", "normalize")}
    policy = dict(hyperparams.get("policy_kwargs", {}))
    if "activation_fn" in policy:
        policy["activation_fn"] = _ACTIVATIONS[policy["activation_fn"]]
    if isinstance(policy.get("net_arch"), Mapping):
        policy["net_arch"] = dict(policy["net_arch"])
    kwargs["policy_kwargs"] = policy
    return kwargs


def _normalize_kwargs(hyperparams: Mapping[str, Any]) -> dict[str, Any]:
    kwargs = dict(hyperparams.get("normalize", {}))
    kwargs["gamma"] = float(hyperparams.get("gamma", 0.99))  # reward scaling discount
    return kwargs


# -- provenance --------------------------------------------------------------------------


def git_commit() -> str:
    """Commit of the source tree (``-dirty`` if tracked files changed), or ``unknown``."""
    root = Path(__file__).resolve().parent
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=root,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(["git", "diff", "--quiet", "HEAD"], cwd=root, check=False)
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return commit + ("-dirty" if dirty.returncode else "")


def package_versions() -> dict[str, str]:
    """Versions of Python and the packages a result depends on."""
    versions = {"python": platform.python_version()}
    for name in (
        "soft-shape-envs",
        "stable-baselines3",
        "torch",
        "gymnasium",
        "numpy",
        "pyelastica",
    ):
        try:
            versions[name] = importlib_metadata.version(name)
        except importlib_metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def json_ready(value: Any) -> Any:
    """``value`` with numpy arrays and scalars turned into JSON types."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Mapping):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def write_json(path: Path, document: Mapping[str, Any]) -> None:
    """Write ``document`` as indented JSON, atomically."""
    text = json.dumps(json_ready(document), indent=2, sort_keys=True, allow_nan=True)
    atomic_write_text(path, text + "\n")


# -- environments ------------------------------------------------------------------------


def make_env(target: Any, env_kwargs: Mapping[str, Any] | None = None) -> gym.Env[Any, Any]:
    """``gym.make("SoftArmShape-v0", target=target, **env_kwargs)``.

    A module-level function, so ``SubprocVecEnv`` workers can unpickle it; it imports
    ``soft_shape_envs`` itself, which registers the env in the worker.
    ``env_kwargs`` may hold ``max_episode_steps`` (the registration's is 300).
    """
    import soft_shape_envs  # noqa: F401  (registers the env id in this process)

    return gym.make(ENV_ID, target=target, **dict(env_kwargs or {}))


VectorMode = Literal["native", "split", "subproc"]
VECTOR_MODES: tuple[str, ...] = ("native", "split", "subproc")
_VEC_ENV_NAMES = {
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


def _detached(normalizer: VecNormalize) -> VecNormalize:
    """A copy of the statistics without the wrapped env, with ``training=False``.

    SB3's ``VecNormalize.__getstate__`` deletes ``venv``, ``class_attributes`` and
    ``returns``, so an unpickled instance cannot be pickled again; the copy sets
    placeholders for them so that a loaded agent can be saved again.
    """
    clone = VecNormalize.__new__(VecNormalize)
    skipped = ("venv", "class_attributes", "returns")
    clone.__dict__.update(
        {k: copy.deepcopy(v) for k, v in vars(normalizer).items() if k not in skipped}
    )
    clone.venv = None  # type: ignore[assignment]
    clone.class_attributes = {}
    clone.returns = np.zeros(0)
    clone.training = False
    return clone


# -- the agent ---------------------------------------------------------------------------


class PPOAgent:
    """A trained SB3 PPO policy with its observation normalisation, as a Predictor.

    Args:
        model: the SB3 PPO model (``MultiInputPolicy``).
        obs_normalizer: the ``VecNormalize`` whose observation statistics the policy was
            trained with (``None``: observations go to the policy unchanged). It is
            copied without its env and with ``training=False``: predicting never
            updates the statistics.
        run_info: the run's ``run.json`` document, if known.
    """

    def __init__(
        self,
        model: PPO,
        obs_normalizer: VecNormalize | None = None,
        run_info: Mapping[str, Any] | None = None,
    ) -> None:
        if not isinstance(model.observation_space, gym.spaces.Dict):
            raise ValueError(
                f"PPOAgent needs a policy on the env's Dict observation, got "
                f"{model.observation_space}"
            )
        self.model = model
        self.obs_normalizer = None if obs_normalizer is None else _detached(obs_normalizer)
        self.run_info: dict[str, Any] = dict(run_info or {})

    @property
    def observation_space(self) -> gym.spaces.Dict:
        space = self.model.observation_space
        assert isinstance(space, gym.spaces.Dict)
        return space

    # ------------------------------------------------------------------------ io

    @classmethod
    def load(cls, directory: Path | str, device: str = "cpu") -> PPOAgent:
        """Restore ``model.zip`` and ``vecnormalize.pkl`` (and ``run.json`` if present).

        Both files use pickle: load only folders you trust.

        Raises:
            PPOModelError: the folder or a file is missing, corrupt, or the two files
                do not belong together (the message names the file).
        """
        directory = Path(directory)
        if not directory.is_dir():
            raise PPOModelError(f"PPO model folder not found: {directory}")
        model_path = directory / MODEL_FILE
        norm_path = directory / VECNORMALIZE_FILE
        for path in (model_path, norm_path):
            if not path.is_file():
                raise PPOModelError(
                    f"{path}: missing; a PPO model folder holds {MODEL_FILE} and "
                    f"{VECNORMALIZE_FILE} (written by `softarm train-ppo`)"
                )
        try:
            model = PPO.load(model_path, device=device)
        except Exception as error:  # unpickling can raise anything
            raise PPOModelError(
                f"{model_path}: corrupt or unreadable SB3 model ({type(error).__name__}: {error})"
            ) from error
        try:
            normalizer = pickle.loads(norm_path.read_bytes())
        except Exception as error:
            raise PPOModelError(
                f"{norm_path}: corrupt or unreadable VecNormalize statistics "
                f"({type(error).__name__}: {error})"
            ) from error
        if not isinstance(normalizer, VecNormalize):
            raise PPOModelError(
                f"{norm_path}: holds a {type(normalizer).__name__}, not SB3 VecNormalize statistics"
            )
        if normalizer.observation_space != model.observation_space:
            raise PPOModelError(
                f"{norm_path}: observation space {normalizer.observation_space} does not match "
                f"the model's {model.observation_space}"
            )
        run_info: dict[str, Any] = {}
        run_path = directory / RUN_FILE
        if run_path.is_file():
            try:
                run_info = json.loads(run_path.read_text(encoding="utf-8"))
            except (json.JSONDecodeError, UnicodeDecodeError) as error:
                raise PPOModelError(f"{run_path}: corrupt run record ({error})") from error
            if not isinstance(run_info, dict) or run_info.get("format") != RUN_FORMAT:
                raise PPOModelError(f"{run_path}: not a {RUN_FORMAT} record")
        if not isinstance(model.observation_space, gym.spaces.Dict):
            raise PPOModelError(f"{model_path}: the policy does not take a Dict observation")
        return cls(model, normalizer, run_info)

    def save(self, directory: Path | str) -> None:
        """Write ``model.zip`` and ``vecnormalize.pkl`` atomically (pickle inside)."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(directory / MODEL_FILE, lambda handle: self.model.save(handle))
        if self.obs_normalizer is not None:
            normalizer = self.obs_normalizer
            atomic_write_bytes(
                directory / VECNORMALIZE_FILE, lambda handle: pickle.dump(normalizer, handle)
            )

    # -------------------------------------------------------------------- predict

    def predict(
        self,
        observation: Mapping[str, Any],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """SB3 predictor contract.

        Args:
            observation: the env's Dict, single (``observation`` ``(118,)``) or batched
                (every key with a leading ``n_envs`` axis), unnormalised.
            state: recurrent state (passed through; the MLP policy has none).
            episode_start: ``(n_envs,)`` bool (unused by the MLP policy).
            deterministic: the Gaussian's mean instead of a sample.

        Returns:
            ``(action, state)``: float32 actions ``(10,)`` or ``(n_envs, 10)`` in [-1, 1].
        """
        space = self.observation_space
        if not isinstance(observation, Mapping) or not set(space.spaces) <= set(observation):
            raise TypeError(
                f"observation must be the env's Dict observation with keys {sorted(space.spaces)}"
            )
        obs: dict[str, np.ndarray] = {}
        batch: tuple[int, ...] | None = None
        for key, subspace in space.spaces.items():
            value = np.asarray(observation[key], dtype=np.float32)
            shape = subspace.shape
            assert shape is not None
            lead = value.shape[: value.ndim - len(shape)]
            if value.shape[len(lead) :] != shape or len(lead) > 1 or (batch not in (None, lead)):
                raise ValueError(
                    f"observation[{key!r}] has shape {value.shape}; the policy was trained on "
                    f"{shape} (or (n_envs, *{shape}) batched)"
                    + (
                        " - a tip policy takes a 3-value goal, shape tasks 15"
                        if "goal" in key
                        else ""
                    )
                )
            batch = lead
            obs[key] = value
        if self.obs_normalizer is not None:
            normalised = self.obs_normalizer.normalize_obs(obs)
            assert isinstance(normalised, dict)
            obs = normalised
        action, state = self.model.predict(
            obs,  # type: ignore[arg-type]
            state=state,
            episode_start=episode_start,
            deterministic=deterministic,
        )
        return np.asarray(action, dtype=np.float32), state


# -- callbacks ---------------------------------------------------------------------------


class _ProgressBar(BaseCallback):
    """A plain tqdm bar over env steps (SB3's own needs ``rich``)."""

    def __init__(self, description: str) -> None:
        super().__init__()
        self._description = description
        self._bar: Any = None

    def _on_training_start(self) -> None:
        from tqdm import tqdm

        total = self.locals["total_timesteps"] - self.model.num_timesteps
        self._bar = tqdm(total=total, unit="step", desc=self._description, smoothing=0.1)

    def _on_step(self) -> bool:
        self._bar.update(self.training_env.num_envs)
        return True

    def _on_training_end(self) -> None:
        if self._bar is not None:
            self._bar.close()


class _TrackingEvalCallback(EvalCallback):
    """SB3's ``EvalCallback`` that also records the final tracking error of each
    evaluation episode (the task's metric), keeps the learning curve, logs it to
    TensorBoard and saves the model with the lowest error (with its VecNormalize)."""

    def __init__(
        self,
        eval_env: VecNormalize,
        eval_freq: int,
        n_eval_episodes: int,
        log_path: Path,
        best_dir: Path,
        on_evaluation: Any,
    ) -> None:
        super().__init__(
            eval_env,
            n_eval_episodes=n_eval_episodes,
            eval_freq=eval_freq,
            log_path=str(log_path),
            deterministic=True,
            verbose=0,
        )
        self._final_errors: list[float] = []
        self._best_dir = best_dir
        self._on_evaluation = on_evaluation
        self.best_error_m = float("inf")
        self.curve: list[dict[str, Any]] = []
        self.eval_time_s = 0.0

    def restore(self, out: Path, curve: list[dict[str, Any]]) -> None:
        """Continue the learning curve and ``evaluations.npz`` of a resumed run."""
        self.curve = list(curve)
        self.best_error_m = min((p["final_error_m"] for p in curve), default=float("inf"))
        path = out / "evaluations.npz"
        if not path.is_file() or not curve:
            return
        with np.load(path) as saved:
            keep = saved["timesteps"] <= curve[-1]["env_steps"]
            self.evaluations_timesteps = saved["timesteps"][keep].tolist()
            self.evaluations_results = saved["results"][keep].tolist()
            self.evaluations_length = saved["ep_lengths"][keep].tolist()
            if "successes" in saved:
                self.evaluations_successes = saved["successes"][keep].tolist()

    def _log_success_callback(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
        super()._log_success_callback(locals_, globals_)
        if locals_["done"]:
            self._final_errors.append(float(locals_["info"]["tracking_error_m"]))

    def _on_step(self) -> bool:
        if not (self.eval_freq > 0 and self.n_calls % self.eval_freq == 0):
            return True
        self._final_errors = []
        start = time.perf_counter()
        continue_training = super()._on_step()
        errors = np.array(self._final_errors)
        point = {
            "env_steps": int(self.num_timesteps),
            "final_error_m": float(errors.mean()),
            "final_error_m_std": float(errors.std()),
            "success_rate": float(np.mean(self._is_success_buffer or [False])),
            "episode_return": float(self.last_mean_reward),
            "episodes": len(errors),
        }
        self.curve.append(point)
        self.logger.record("eval/final_tracking_error_m", point["final_error_m"])
        self.logger.dump(self.num_timesteps)
        if point["final_error_m"] < self.best_error_m:
            self.best_error_m = point["final_error_m"]
            normalizer = self.eval_env
            assert isinstance(normalizer, VecNormalize)
            PPOAgent(self.model, normalizer).save(self._best_dir)  # type: ignore[arg-type]
        self.eval_time_s += time.perf_counter() - start
        self._on_evaluation()
        return continue_training


# -- training ----------------------------------------------------------------------------


def train_ppo(
    target: str,
    timesteps: int,
    seed: int,
    n_envs: int,
    out_dir: Path | str,
    hyperparams: Mapping[str, Any] | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    progress_bar: bool = True,
    eval_freq: int = 10_000,
    checkpoint_freq: int = 50_000,
    n_eval_episodes: int | None = None,
    hyperparams_path: Path | str = HYPERPARAMS_PATH,
    overwrite: bool = False,
    torch_threads: int | None = 1,
    verbose: int = 0,
    vector: VectorMode = "native",
    resume: bool = False,
) -> Path:
    """Train SB3 PPO on one task and write a run folder (see the module docstring).

    Reproducible from ``seed``: ``set_random_seed(seed)`` seeds Python, numpy and torch;
    training env ``i`` resets with ``seed + i`` and the evaluation env with
    ``seed + EVAL_SEED_OFFSET``. (``SubprocVecEnv`` runs are reproducible too: each
    worker steps only its own env.)

    Args:
        target: the task, ``"tip"``, ``"C"``, ``"S"``, ``"U"`` or ``"random"``.
        timesteps: training budget in env steps (rounded up to whole rollouts of
            ``n_steps * n_envs``).
        seed: the run's seed.
        n_envs: parallel envs (arms).
        out_dir: the run folder (created).
        hyperparams: overrides merged over the task's entry of ``hyperparams_path``.
        env_kwargs: extra ``gym.make`` kwargs, e.g. ``n_elements``, ``max_episode_steps``.
        progress_bar: a tqdm bar over env steps on stderr.
        eval_freq: env steps between deterministic evaluations (the learning curve).
        checkpoint_freq: env steps between checkpoints.
        n_eval_episodes: episodes per evaluation; default 1 for fixed targets (env and
            policy are deterministic, more would repeat it) and 5 for ``"random"``.
        hyperparams_path: the YAML file of hyperparameters keyed by task.
        overwrite: replace a model already in ``out_dir`` (otherwise ``ValueError``).
        torch_threads: ``torch.set_num_threads`` for this process (None: leave it).
        verbose: SB3 verbosity.
        vector: how the ``n_envs`` training envs run: ``"native"`` (default) all arms
            in one PyElastica memory block in this process (the env's native vector
            env); ``"split"`` one such batched env per core in worker processes;
            ``"subproc"`` one single env per ``SubprocVecEnv`` worker (``DummyVecEnv``
            when ``n_envs`` is 1). Every mode gives env ``i`` the same trajectory.
        resume: continue the run in ``out_dir`` up to ``timesteps`` env steps in all,
            from its newest state: the final model of a complete run or the newest
            checkpoint of an interrupted one (weights, optimiser state and
            normalisation statistics). The task, seed, envs and hyperparameters must
            be the run's own. The envs restart their episodes, so a resumed run is
            reproducible from its checkpoint but not bit-identical to an
            uninterrupted run; ``run.json`` lists every resumption.

    Returns:
        ``out_dir``.
    """
    if target not in TASKS:
        raise ValueError(f"target must be one of {TASKS}, got {target!r}")
    if vector not in VECTOR_MODES:
        raise ValueError(f"vector must be one of {VECTOR_MODES}, got {vector!r}")
    for name, value in (("timesteps", timesteps), ("n_envs", n_envs)):
        if not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    for name, value in (("eval_freq", eval_freq), ("checkpoint_freq", checkpoint_freq)):
        if value < 1:
            raise ValueError(f"{name} must be >= 1 env steps, got {value}")
    out = Path(out_dir)
    if resume and overwrite:
        raise ValueError("resume and overwrite exclude each other: resume continues the run")
    if (out / MODEL_FILE).exists() and not (overwrite or resume):
        raise ValueError(
            f"{out} already holds a trained model; pass overwrite=True (--overwrite) to "
            f"replace it or resume=True (--resume) to train it further"
        )
    resolved = load_hyperparams(target, hyperparams_path, hyperparams)
    env_kwargs = dict(env_kwargs or {})
    if n_eval_episodes is None:
        n_eval_episodes = 5 if target == "random" else 1
    if torch_threads is not None:
        torch.set_num_threads(torch_threads)
    out.mkdir(parents=True, exist_ok=True)
    set_random_seed(seed)

    config = {
        "env_id": ENV_ID,
        "target": target,
        "env_kwargs": env_kwargs,
        "policy": "MultiInputPolicy",
        "n_envs": n_envs,
        "vector": vector,
        "vec_env": _VEC_ENV_NAMES[vector] if vector != "subproc" or n_envs > 1 else "DummyVecEnv",
        "hyperparams": resolved,
        "hyperparams_path": str(hyperparams_path),
        "eval_freq": eval_freq,
        "n_eval_episodes": n_eval_episodes,
        "checkpoint_freq": checkpoint_freq,
        "torch_threads": torch_threads,
    }
    document: dict[str, Any] = {
        "format": RUN_FORMAT,
        "format_version": RUN_FORMAT_VERSION,
        "status": "running",
        "seed": seed,
        "config": config,
        "budget": {"timesteps": timesteps},
        "commit": git_commit(),
        "versions": package_versions(),
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "learning_curve": [],
    }
    point = _resume_point(out, config, seed, timesteps) if resume else None
    if point is not None:
        document = _resumed_document(out, point, config, timesteps)

    normalize = _normalize_kwargs(resolved)
    venv = _vec_env(target, env_kwargs, n_envs, seed, vector)
    if point is None:
        train_env = VecNormalize(venv, **normalize)
    else:
        train_env = VecNormalize.load(str(point.normalizer_path), venv)
        train_env.training = True
    eval_env = VecNormalize(
        _vec_env(target, env_kwargs, 1, seed + EVAL_SEED_OFFSET),
        **{**normalize, "norm_reward": False},
        training=False,
    )
    start = time.perf_counter()
    previous_wall_clock_s = point.wall_clock_s if point else 0.0
    previous_eval_s = point.eval_wall_clock_s if point else 0.0
    try:
        if point is None:
            model = PPO(
                "MultiInputPolicy",
                train_env,
                seed=seed,
                tensorboard_log=str(out / "tb"),
                verbose=verbose,
                device="cpu",
                **_ppo_kwargs(resolved),
            )
        else:
            model = PPO.load(
                point.model_path,
                env=train_env,
                device="cpu",
                tensorboard_log=str(out / "tb"),
                verbose=verbose,
            )
        start_steps = int(model.num_timesteps)

        def write_progress() -> None:
            document["learning_curve"] = list(evaluation.curve)
            document["wall_clock_s"] = previous_wall_clock_s + time.perf_counter() - start
            write_json(out / RUN_FILE, document)

        evaluation = _TrackingEvalCallback(
            eval_env,
            eval_freq=max(eval_freq // n_envs, 1),
            n_eval_episodes=n_eval_episodes,
            log_path=out,
            best_dir=out / "best",
            on_evaluation=write_progress,
        )
        if point is not None:
            evaluation.restore(out, point.curve)
        callbacks: list[BaseCallback] = [
            evaluation,
            CheckpointCallback(
                save_freq=max(checkpoint_freq // n_envs, 1),
                save_path=str(out / "checkpoints"),
                name_prefix="ppo",
                save_vecnormalize=True,
            ),
        ]
        if progress_bar:
            callbacks.append(_ProgressBar(f"PPO {target} seed {seed}"))
        model.learn(
            total_timesteps=timesteps - start_steps,
            callback=CallbackList(callbacks),
            reset_num_timesteps=point is None,
        )
        wall_clock_s = time.perf_counter() - start
        PPOAgent(model, train_env).save(out)
    finally:
        train_env.close()
        eval_env.close()

    final = _final_evaluation(out, target, env_kwargs, seed, n_eval_episodes)
    # An EvalCallback evaluation at the last env step runs before the last rollout's
    # update; the final point is the saved model, evaluated by the project's evaluator.
    curve = [p for p in evaluation.curve if p["env_steps"] != model.num_timesteps]
    curve.append({"env_steps": int(model.num_timesteps), **final["curve_point"], "final": True})
    train_s = wall_clock_s - evaluation.eval_time_s
    trained_steps = model.num_timesteps - start_steps
    document.update(
        status="complete",
        wall_clock_s=previous_wall_clock_s + wall_clock_s,
        eval_wall_clock_s=previous_eval_s + evaluation.eval_time_s,
        env_steps_per_s=trained_steps / train_s if train_s > 0 else None,
        learning_curve=curve,
        final_evaluation=final["summary"],
    )
    document["budget"]["env_steps"] = int(model.num_timesteps)
    write_json(out / RUN_FILE, document)
    return out


_RESUME_KEYS = ("env_id", "target", "env_kwargs", "policy", "n_envs", "vector", "hyperparams")
"""Config entries a resumed run must share with the run it continues."""


@dataclasses.dataclass(frozen=True)
class _ResumePoint:
    """The newest saved state of a run folder and the run's record up to it."""

    env_steps: int
    model_path: Path
    normalizer_path: Path
    document: dict[str, Any]
    curve: list[dict[str, Any]]
    wall_clock_s: float
    eval_wall_clock_s: float


def _plain(value: Any) -> Any:
    """``value`` as JSON would give it back (tuples become lists, and so on)."""
    return json.loads(json.dumps(json_ready(value)))


def _resume_point(out: Path, config: Mapping[str, Any], seed: int, timesteps: int) -> _ResumePoint:
    """Find what :func:`train_ppo` resumes from, checking that the call matches the run."""
    previous = read_run(out)
    if previous.get("seed") != seed:
        raise ValueError(f"{out}: the run was trained with seed {previous.get('seed')}, not {seed}")
    for key in _RESUME_KEYS:
        theirs, ours = _plain(previous["config"].get(key)), _plain(config[key])
        if theirs != ours:
            raise ValueError(
                f"{out}: cannot resume with another {key}: the run has {theirs!r}, "
                f"this call {ours!r}"
            )
    candidates: list[tuple[int, Path, Path]] = []
    if previous.get("status") == "complete":
        model, normalizer = out / MODEL_FILE, out / VECNORMALIZE_FILE
        if model.is_file() and normalizer.is_file():
            candidates.append((int(previous["budget"]["env_steps"]), model, normalizer))
    for model in (out / "checkpoints").glob("ppo_*_steps.zip"):
        label = model.stem.split("_")[1]
        normalizer = model.with_name(f"ppo_vecnormalize_{label}_steps.pkl")
        if label.isdigit() and normalizer.is_file():
            candidates.append((int(label), model, normalizer))
    if not candidates:
        raise PPOModelError(
            f"{out}: nothing to resume from: no {MODEL_FILE} of a complete run and no "
            f"checkpoints/ppo_<steps>_steps.zip with its ppo_vecnormalize_<steps>_steps.pkl"
        )
    steps, model, normalizer = max(candidates)
    if steps >= timesteps:
        raise ValueError(
            f"{out}: already trained for {steps} env steps; pass more timesteps than that to "
            f"train further"
        )
    curve = []
    for entry in previous.get("learning_curve", []):
        if entry["env_steps"] <= steps:
            curve.append({k: v for k, v in entry.items() if k != "final"})
    return _ResumePoint(
        env_steps=steps,
        model_path=model,
        normalizer_path=normalizer,
        document=previous,
        curve=curve,
        wall_clock_s=float(previous.get("wall_clock_s") or 0.0),
        eval_wall_clock_s=float(previous.get("eval_wall_clock_s") or 0.0),
    )


def _resumed_document(
    out: Path, point: _ResumePoint, config: Mapping[str, Any], timesteps: int
) -> dict[str, Any]:
    """The run record of a resumed run: the previous one, marked running again."""
    document = dict(point.document)
    resumptions = list(document.get("resumed", []))
    resumptions.append(
        {
            "from_env_steps": point.env_steps,
            "from": point.model_path.relative_to(out).as_posix(),
            "commit": git_commit(),
            "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        }
    )
    document.update(
        status="running",
        config=dict(config),
        budget={"timesteps": timesteps},
        learning_curve=list(point.curve),
        resumed=resumptions,
        versions=package_versions(),
    )
    document.pop("final_evaluation", None)
    return document


def _final_evaluation(
    out: Path, target: str, env_kwargs: Mapping[str, Any], seed: int, episodes: int
) -> dict[str, Any]:
    """Evaluate the saved model through ``PPOAgent.load`` and the project's evaluator."""
    from agents.evaluation import evaluate, summarise

    agent = PPOAgent.load(out)
    env = make_env(target, env_kwargs)
    try:
        seeds = [seed + EVAL_SEED_OFFSET + i for i in range(episodes)]
        records = evaluate(agent, env, seeds)
    finally:
        env.close()
    summary = summarise(records)
    return {
        "summary": summary,
        "curve_point": {
            "final_error_m": summary["final_error_m"],
            "final_error_m_std": summary["final_error_m_std"],
            "success_rate": summary["success_rate"],
            "episode_return": summary["episode_return"],
            "episodes": summary["episodes"],
        },
    }


def read_run(directory: Path | str) -> dict[str, Any]:
    """The ``run.json`` of a run folder (``PPOModelError`` if missing or corrupt)."""
    path = Path(directory) / RUN_FILE
    if not path.is_file():
        raise PPOModelError(f"{path}: missing run record (written by `softarm train-ppo`)")
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise PPOModelError(f"{path}: corrupt run record ({error})") from error
    if not isinstance(document, dict) or document.get("format") != RUN_FORMAT:
        raise PPOModelError(f"{path}: not a {RUN_FORMAT} record")
    return document


def run_dirs(root: Path | str, task: str) -> list[Path]:
    """Run folders ``root/task/seed_*`` holding a model, sorted by seed."""
    base = Path(root) / task
    found = [d for d in base.glob("seed_*") if (d / MODEL_FILE).is_file()]

    def seed_of(path: Path) -> tuple[int, str]:
        suffix = path.name.removeprefix("seed_")
        return (int(suffix), "") if suffix.isdigit() else (1 << 30, suffix)

    return sorted(found, key=seed_of)


__all__: Sequence[str] = (
    "HYPERPARAMS_PATH",
    "PPOAgent",
    "PPOModelError",
    "load_hyperparams",
    "make_env",
    "read_run",
    "run_dirs",
    "train_ppo",
)

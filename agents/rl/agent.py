"""``RLAgent``: a trained SB3 policy (PPO, SAC or TD3) with its normalisation, as a
Predictor (``PPOAgent``, its former name, is a deprecated alias), and
:func:`save_normalizer`, the one writer of ``VecNormalize`` statistics.

Security: SB3 model zips hold pickled Python objects and ``vecnormalize.pkl`` is a
pickle; loading either can run arbitrary code. Load only files you trust.
"""

from __future__ import annotations

import copy
import pickle
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.vec_env import VecNormalize

from agents.rl.run import MODEL_FILE, RUN_FILE, VECNORMALIZE_FILE, RLRunError, read_run, run_algo
from soft_shape_envs.provenance import atomic_write_bytes

ALGORITHM_CLASSES: dict[str, Any] = {"ppo": PPO, "sac": SAC, "td3": TD3}
"""``run.json``'s ``config.algo`` -> the SB3 class of the run's model."""


def save_normalizer(path: Path, normalizer: VecNormalize) -> None:
    """Write ``VecNormalize`` statistics to ``path`` atomically (a pickle, as SB3's
    ``VecNormalize.save`` writes and ``VecNormalize.load`` reads)."""
    atomic_write_bytes(path, lambda handle: pickle.dump(normalizer, handle))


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


class RLAgent:
    """A trained SB3 policy (PPO, SAC or TD3; ``run.json`` names it) with its
    observation normalisation, as a Predictor.

    Args:
        model: the SB3 model (``MultiInputPolicy``).
        obs_normalizer: the ``VecNormalize`` whose observation statistics the policy was
            trained with (``None``: observations go to the policy unchanged). It is
            copied without its env and with ``training=False``: predicting never
            updates the statistics.
        run_info: the run's ``run.json`` document, if known.
    """

    def __init__(
        self,
        model: PPO | SAC | TD3,
        obs_normalizer: VecNormalize | None = None,
        run_info: Mapping[str, Any] | None = None,
    ) -> None:
        if not isinstance(model.observation_space, gym.spaces.Dict):
            raise ValueError(
                f"RLAgent needs a policy on the env's Dict observation, got "
                f"{model.observation_space}"
            )
        self.model = model
        self.obs_normalizer = None if obs_normalizer is None else _detached(obs_normalizer)
        self.run_info: dict[str, Any] = dict(run_info or {})

    @property
    def observation_space(self) -> gym.spaces.Dict:
        """The Dict observation space the run's model was trained on."""
        space = self.model.observation_space
        assert isinstance(space, gym.spaces.Dict)
        return space

    # ------------------------------------------------------------------------ io

    @classmethod
    def load(cls, directory: Path | str, device: str = "cpu") -> RLAgent:
        """Restore ``model.zip`` and ``vecnormalize.pkl`` (and ``run.json`` if present).

        Both files use pickle: load only folders you trust.

        Raises:
            RLRunError: the folder or a file is missing, corrupt, or the two files
                do not belong together (the message names the file).
        """
        directory = Path(directory)
        if not directory.is_dir():
            raise RLRunError(f"RL run folder not found: {directory}")
        model_path = directory / MODEL_FILE
        norm_path = directory / VECNORMALIZE_FILE
        for path in (model_path, norm_path):
            if not path.is_file():
                raise RLRunError(
                    f"{path}: missing; an RL run folder holds {MODEL_FILE} and "
                    f"{VECNORMALIZE_FILE} (written by `softarm train`)"
                )
        run_info = read_run(directory) if (directory / RUN_FILE).is_file() else {}
        algo = run_algo(run_info)
        algorithm = ALGORITHM_CLASSES.get(algo)
        if algorithm is None:
            raise RLRunError(f"{directory / RUN_FILE}: unknown algorithm {algo!r}")
        # a predictor needs no replay buffer: load off-policy models with a one-entry
        # plain buffer (a HerReplayBuffer would need the env, a full one the memory)
        custom: dict[str, Any] | None = (
            {"replay_buffer_class": None, "replay_buffer_kwargs": {}, "buffer_size": 1}
            if algo != "ppo"
            else None
        )
        try:
            model = algorithm.load(model_path, device=device, custom_objects=custom)
        except Exception as error:  # unpickling can raise anything
            raise RLRunError(
                f"{model_path}: corrupt or unreadable SB3 model ({type(error).__name__}: {error})"
            ) from error
        try:
            normalizer = pickle.loads(norm_path.read_bytes())
        except Exception as error:
            raise RLRunError(
                f"{norm_path}: corrupt or unreadable VecNormalize statistics "
                f"({type(error).__name__}: {error})"
            ) from error
        if not isinstance(normalizer, VecNormalize):
            raise RLRunError(
                f"{norm_path}: holds a {type(normalizer).__name__}, not SB3 VecNormalize statistics"
            )
        if normalizer.observation_space != model.observation_space:
            raise RLRunError(
                f"{norm_path}: observation space {normalizer.observation_space} does not match "
                f"the model's {model.observation_space}"
            )
        if not isinstance(model.observation_space, gym.spaces.Dict):
            raise RLRunError(f"{model_path}: the policy does not take a Dict observation")
        return cls(model, normalizer, run_info)

    def save(self, directory: Path | str) -> None:
        """Write ``model.zip`` and ``vecnormalize.pkl`` atomically (pickle inside)."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(directory / MODEL_FILE, lambda handle: self.model.save(handle))
        if self.obs_normalizer is not None:
            save_normalizer(directory / VECNORMALIZE_FILE, self.obs_normalizer)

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
        with _torch_threads(PREDICT_TORCH_THREADS):
            action, state = self.model.predict(
                obs,  # type: ignore[arg-type]
                state=state,
                episode_start=episode_start,
                deterministic=deterministic,
            )
        return np.asarray(action, dtype=np.float32), state


PREDICT_TORCH_THREADS = 1
"""torch's intra-op threads for a prediction. Fixed, so an episode does not depend on
the machine's core count or on what else set torch's threads in the process: a SAC tip
episode ended 0.0519109607 m off with 1 thread and 0.0519109495 m with 2 on the same
machine (its matrix products split across threads round differently). The policy's
small MLP gains nothing from more."""


@contextmanager
def _torch_threads(threads: int) -> Iterator[None]:
    import torch

    before = torch.get_num_threads()
    if before == threads:
        yield
        return
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def __getattr__(name: str) -> Any:
    if name == "PPOAgent":  # the former name (PPO was the only algorithm), kept one release
        import warnings

        warnings.warn(
            "agents.rl.agent.PPOAgent is deprecated; use RLAgent", DeprecationWarning, stacklevel=2
        )
        return RLAgent
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

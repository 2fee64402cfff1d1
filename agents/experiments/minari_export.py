"""The suite's data as Minari datasets (Farama's format for offline RL and imitation).

Two kinds, each a Minari dataset of ``SoftArmShape-v0`` episodes (Dict observations,
actions, rewards, terminations, truncations and infos, with the env's spec so that
``minari.load_dataset(dataset_id).recover_environment()`` rebuilds the env):

- :func:`export_identification`: an identification dataset folder (``softarm collect``)
  replayed through the env. Each trajectory is one episode, reset with the
  dataset's seed and stepped with its recorded actions (stored as float64, as the
  protocol made and the env applied them); the env simulates the same arm as the
  collection did, so the episode's actions, tracking-point positions and orientations
  equal the trajectory file's (checked bit for bit before the dataset is kept). The
  reward scores the env's ``target`` (default the paper's tip task); goal-conditioned
  users relabel it from ``achieved_goal`` as HER does.
- :func:`export_controller`: closed-loop episodes of a registered agent (the Koopman-MPC
  agents as experts) on a task, by default the goal-conditioned task's training split
  (``target="random"``, ``random_target_split="train"``), one episode per reset seed
  ``seed, seed + 1, ...``. Minari records each episode's seed; the dataset's
  description names the agent, its model, the task and the seeds.

Minari is an optional extra (``pip install 'soft-shape-envs[clients]'``). Datasets go
to Minari's folder (``MINARI_DATASETS_PATH``, default ``~/.minari/datasets``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.evaluation import run_episode
from agents.registry import make_agent
from soft_shape_envs import ENV_ID
from soft_shape_envs.config import RodConfig
from soft_shape_envs.dataset import load_split, read_manifest
from soft_shape_envs.layout import OBSERVATION_LAYOUT

AUTHOR = "soft-shape-envs"
"""The datasets' default author (Minari metadata); pass your own when you publish."""
CODE_PERMALINK = "agents/experiments/minari_export.py"


def _collector(env: gym.Env[Any, Any], action_dtype: type = np.float32) -> Any:
    """Minari's recorder around ``env``, storing actions as ``action_dtype``."""
    from minari import DataCollector

    space = env.action_space
    assert isinstance(space, gym.spaces.Box)
    actions = gym.spaces.Box(
        space.low.astype(action_dtype), space.high.astype(action_dtype), dtype=action_dtype
    )
    return DataCollector(env, record_infos=True, action_space=actions)


def _refuse_existing(dataset_id: str) -> None:
    import minari

    if dataset_id in minari.list_local_datasets():
        raise ValueError(
            f"Minari dataset {dataset_id!r} exists locally; delete it first "
            f"(minari.delete_dataset({dataset_id!r}))"
        )


def _rod_kwargs(rod_config: Mapping[str, Any]) -> dict[str, Any]:
    """The manifest's rod config as env keywords (only ``RodConfig`` fields)."""
    fields = set(RodConfig.__dataclass_fields__)
    unknown = sorted(set(rod_config) - fields)
    if unknown:
        raise ValueError(f"the dataset's rod_config has fields RodConfig lacks: {unknown}")
    return dict(rod_config)


def export_identification(
    data_dir: Path | str,
    dataset_id: str,
    splits: Sequence[str] = ("train", "val"),
    target: str = "tip",
    author: str = AUTHOR,
    author_email: str | None = None,
) -> Any:
    """Replay the identification dataset ``data_dir`` through the env into the Minari
    dataset ``dataset_id`` (``namespace/name-vN``); see the module docstring.

    Args:
        data_dir: a complete ``softarm collect`` folder.
        dataset_id: ``namespace/name-vN``.
        splits: the splits to export, in order.
        target: the env's task, which the rewards score.
        author, author_email: the dataset's Minari metadata.

    Returns:
        The ``minari.MinariDataset``; its episodes are the trajectories of ``splits``
        in order (train first), each ``T`` steps (``T + 1`` observations).

    Raises:
        ValueError: the dataset id exists locally, or a replayed trajectory differs
            from its file (the dataset is then deleted, not left half-true).
        soft_shape_envs.dataset.DatasetError: ``data_dir`` is not a complete dataset.
    """
    import minari

    _refuse_existing(dataset_id)
    manifest = read_manifest(Path(data_dir))
    trajectories = [t for split in splits for t in load_split(Path(data_dir), split)]
    if not trajectories:
        raise ValueError(f"{data_dir}: no trajectories in splits {list(splits)}")
    env = _collector(
        gym.make(
            ENV_ID,
            target=target,
            max_torque_density=float(manifest["max_torque_density_n_m_per_m"]),
            max_episode_steps=trajectories[0].n_steps,
            **_rod_kwargs(manifest["rod_config"]),
        ),
        # the protocol's actions are float64 (torques / bound); the env applies them as
        # given, so the dataset keeps them exactly
        action_dtype=np.float64,
    )
    for trajectory in trajectories:
        env.reset(seed=int(trajectory.metadata["seed"]))
        for action in trajectory.actions:
            env.step(action)
    dataset = env.create_dataset(
        dataset_id=dataset_id,
        algorithm_name=f"identification protocol {manifest['protocol']['kind']!r}",
        eval_env=env.spec,
        author=author,
        author_email=author_email,
        code_permalink=CODE_PERMALINK,
        description=(
            f"softarm collect dataset {Path(data_dir).name}: protocol {manifest['protocol']}, "
            f"seed {manifest['seed']}, splits {list(splits)}; rewards score target={target!r}"
        ),
    )
    env.close()
    try:
        _check_replay(dataset, trajectories)
    except ValueError:
        minari.delete_dataset(dataset_id)
        raise
    return dataset


def _check_replay(dataset: Any, trajectories: Sequence[Any]) -> None:
    """Each episode's positions and orientations equal its trajectory file's."""
    layout = OBSERVATION_LAYOUT
    for index, (episode, trajectory) in enumerate(
        zip(dataset.iterate_episodes(), trajectories, strict=True)
    ):
        observations = np.asarray(episode.observations["observation"], np.float64)
        same = (
            np.array_equal(episode.actions, trajectory.actions)
            and np.array_equal(layout.positions(observations), trajectory.positions_m)
            and np.array_equal(layout.orientations(observations), trajectory.orientations)
        )
        if not same:
            raise ValueError(
                f"episode {index} ({trajectory.metadata['split']}/{trajectory.metadata['index']})"
                " replayed through the env differs from its trajectory file: was it collected "
                "with another physics backend or package version?"
            )


def export_controller(
    agent: str,
    dataset_id: str,
    episodes: int,
    model: Path | str | None = None,
    seed: int = 0,
    target: str = "random",
    env_kwargs: Mapping[str, Any] | None = None,
    mpc_solver: str | None = None,
    author: str = AUTHOR,
    author_email: str | None = None,
) -> Any:
    """Record ``episodes`` closed-loop episodes of the registered ``agent`` into the
    Minari dataset ``dataset_id``; see the module docstring.

    Args:
        agent: a registered agent name (``koopman-mpc-strain``, a plugin's, ...).
        dataset_id: ``namespace/name-vN``.
        episodes: episodes, from reset seeds ``seed, seed + 1, ...``.
        model: the agent's model file or run folder, if it needs one.
        target: the task (default the goal-conditioned task).
        env_kwargs: other env arguments; for ``target="random"`` the training split
            (``random_target_split="train"``) unless they name another.
        mpc_solver: an MPC agent's QP solver (None: its default).
        author, author_email: the dataset's Minari metadata.

    Returns:
        The ``minari.MinariDataset``.
    """
    _refuse_existing(dataset_id)
    if episodes < 1:
        raise ValueError(f"episodes must be at least 1, got {episodes}")
    kwargs: dict[str, Any] = {"target": target, **(env_kwargs or {})}
    if target == "random":
        kwargs.setdefault("random_target_split", "train")
    base = gym.make(ENV_ID, **kwargs)
    max_torque = float(base.unwrapped.max_torque_density)  # type: ignore[attr-defined]
    predictor = make_agent(agent, model, max_torque, seed=seed, mpc_solver=mpc_solver)
    env = _collector(base)
    seeds = list(range(seed, seed + episodes))
    for episode_seed in seeds:
        run_episode(predictor, env, episode_seed)
    dataset = env.create_dataset(
        dataset_id=dataset_id,
        algorithm_name=agent,
        eval_env=env.spec,
        author=author,
        author_email=author_email,
        code_permalink=CODE_PERMALINK,
        description=(
            f"closed-loop episodes of {agent} (model {model}) on target={target!r}, "
            f"env arguments {kwargs}, reset seeds {seeds[0]}..{seeds[-1]}, deterministic actions"
        ),
    )
    env.close()
    return dataset

"""The RL run folder (PPO, SAC or TD3): its file names, its record (``run.json``) and finding runs.

Needs neither torch nor SB3: the leaderboard's tables and ``softarm leaderboard`` read
run folders through this module.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

from soft_shape_envs.tasks import training_task

RUN_FORMAT = "softarm-rl-run"
LEGACY_RUN_FORMATS = frozenset({"softarm-ppo-run"})
"""Formats read as :data:`RUN_FORMAT`: records written before SAC and TD3 (the same
fields; ``config.algo`` missing means PPO)."""
RUN_FORMAT_VERSION = 1
MODEL_FILE = "model.zip"
VECNORMALIZE_FILE = "vecnormalize.pkl"
REPLAY_BUFFER_FILE = "replay_buffer.pkl"
"""Off-policy runs (SAC, TD3): the replay buffer at the end, for ``--resume``."""
RUN_FILE = "run.json"
CHECKPOINT_DIR = "checkpoints"
BEST_DIR = "best"
"""The policy of the run's lowest evaluation error so far (the evaluation callback's)."""
EVALUATIONS_FILE = "evaluations.npz"
"""SB3's ``EvalCallback`` log: the evaluation returns and episode lengths."""


@dataclasses.dataclass(frozen=True)
class CheckpointFiles:
    """The files of one checkpoint in ``<run>/checkpoints/``, after ``env_steps``.

    ``replay_buffer`` is written by off-policy runs for the newest checkpoint only.
    """

    model: Path
    normalizer: Path
    replay_buffer: Path

    @classmethod
    def of(cls, directory: Path, algo: str, env_steps: int | str) -> CheckpointFiles:
        """The checkpoint of ``algo`` after ``env_steps`` in ``directory``."""
        return cls(
            model=directory / f"{algo}_{env_steps}_steps.zip",
            normalizer=directory / f"{algo}_vecnormalize_{env_steps}_steps.pkl",
            replay_buffer=directory / f"{algo}_replay_buffer_{env_steps}_steps.pkl",
        )

    @staticmethod
    def saved_steps(directory: Path, algo: str) -> list[int]:
        """The env steps of every checkpoint model of ``algo`` in ``directory``, sorted."""
        labels = (path.stem.split("_")[1] for path in directory.glob(f"{algo}_*_steps.zip"))
        return sorted(int(label) for label in labels if label.isdigit())

    @staticmethod
    def replay_buffers(directory: Path, algo: str) -> list[Path]:
        """Every checkpoint replay buffer of ``algo`` in ``directory``."""
        return sorted(directory.glob(f"{algo}_replay_buffer_*_steps.pkl"))


VectorMode = Literal["native", "split", "subproc"]
VECTOR_MODES: tuple[str, ...] = ("native", "split", "subproc")
"""How a run's training envs step (``run.json``'s ``config.vector``)."""


class RLRunError(ValueError):
    """An RL run folder is missing, incomplete, corrupt or of another format."""


LEGACY_ALGO = "ppo"
"""The algorithm of a record without ``config.algo``: records written before SAC and
TD3 (format ``softarm-ppo-run``) are PPO runs."""


def run_algo(info: Mapping[str, Any]) -> str:
    """The algorithm a ``run.json`` document names (:data:`LEGACY_ALGO` if none)."""
    return str((info.get("config") or {}).get("algo", LEGACY_ALGO))


def __getattr__(name: str) -> Any:
    if name == "PPOModelError":  # the former name, kept one release
        import warnings

        warnings.warn(
            "agents.rl.run.PPOModelError is deprecated; use RLRunError",
            DeprecationWarning,
            stacklevel=2,
        )
        return RLRunError
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def read_run(directory: Path | str) -> dict[str, Any]:
    """The ``run.json`` of a run folder (``RLRunError`` if missing or corrupt)."""
    path = Path(directory) / RUN_FILE
    if not path.is_file():
        raise RLRunError(f"{path}: missing run record (written by `softarm train`)")
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise RLRunError(f"{path}: corrupt run record ({error})") from error
    if not isinstance(document, dict) or (
        document.get("format") not in {RUN_FORMAT, *LEGACY_RUN_FORMATS}
    ):
        raise RLRunError(f"{path}: not a {RUN_FORMAT} record")
    return document


def run_configuration(info: Mapping[str, Any]) -> dict[str, Any]:
    """What a run's ``run.json`` says it trained with: ``hyperparams`` (the resolved
    values, None in records written before they were recorded), ``hyperparams_file``
    (the name of the file they were read from, or None), ``n_envs`` and ``timesteps``
    (the budget)."""
    config = info.get("config") or {}
    path = config.get("hyperparams_path")
    return {
        "hyperparams": config.get("hyperparams"),
        "hyperparams_file": Path(path).name if path else None,
        "n_envs": config.get("n_envs"),
        "timesteps": (info.get("budget") or {}).get("timesteps"),
    }


def run_dirs(root: Path | str, task: str) -> list[Path]:
    """Run folders ``root/task/seed_*`` holding a model, sorted by seed."""
    base = Path(root) / task
    found = [d for d in base.glob("seed_*") if (d / MODEL_FILE).is_file()]

    def seed_of(path: Path) -> tuple[int, str]:
        suffix = path.name.removeprefix("seed_")
        return (int(suffix), "") if suffix.isdigit() else (1 << 30, suffix)

    return sorted(found, key=seed_of)


def rl_run_dirs(
    root: Path | str, algos: Sequence[str], tasks: Sequence[str]
) -> dict[str, dict[str, list[Path]]]:
    """``{algo: {task: run folders}}`` under ``root/<algo>/<task>/seed_*`` (see
    :func:`run_dirs`), a held-out task's being its goal task's
    (:func:`soft_shape_envs.tasks.training_task`); an empty list where there are none."""
    base = Path(root)
    return {
        algo: {task: run_dirs(base / algo, training_task(task)) for task in tasks} for algo in algos
    }

"""Identification seeds: each Koopman lift fitted on datasets collected with distinct
seeds under one protocol, so that a Koopman-MPC row has runs like an RL row.

A lift's recipe (:class:`LiftRecipe`) names its datasets, each a
:class:`~soft_shape_envs.collect.CollectionProtocol` with a seed offset; identification
seed ``s`` collects dataset ``d`` with seed ``SEED_STRIDE * s + offset_d``, so seed 0
is the README's (published) data: the paper's lift on the step protocol with seed 0,
the strain lift on piecewise data at 600 and 1000 N*m/m with seeds 3 and 4
(:data:`DEFAULT_RECIPES`, the protocols of :mod:`agents.experiments.reproduce`).

The cache is a folder (:class:`IdentificationLayout`)::

    ROOT/data/s<seed>/<dataset>/     softarm collect's folders (resumed when partial)
    ROOT/models/<stem>_s<seed>.npz   the fitted models (koopman_s3.npz, strain_s3.npz)

A complete dataset is reused as is (:func:`soft_shape_envs.collect.collect` refuses one
of another protocol, seed or arm); a model is reused when its metadata records the
datasets of its recipe (protocols, seeds, arm), and refused otherwise. Collection and
fitting are jobs of :func:`soft_shape_envs.executors.run_jobs` (one per dataset, then
one per model), so ``--executor ray`` runs them on Ray. Their wall-clock is recorded
(``ROOT/data/.../wall_clock.json``, the model's ``identification_wall_clock_s``) and
reported as the run's training wall-clock; a dataset collected before (for example by
``softarm collect``) has none.
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import Executor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from agents.experiments.reproduce import ReproduceConfig
from agents.registry import AgentChoice, koopman_choices
from soft_shape_envs.collect import CollectionProtocol
from soft_shape_envs.config import RodConfig
from soft_shape_envs.dataset import DatasetError
from soft_shape_envs.executors import InlineExecutor, run_jobs
from soft_shape_envs.provenance import write_json

SEED_STRIDE = 10
"""Dataset seed of identification seed ``s``: ``SEED_STRIDE * s + offset``."""

ARMS_PER_JOB_CHUNK = 6
"""Trajectories simulated together (one memory block) in a collection job; each chunk's
files are written before the next starts, so an interrupted job resumes there."""

WALL_CLOCK_FILE = "wall_clock.json"
"""Beside a dataset's manifest, once it is complete: the seconds of the collection call
that completed it (an interrupted call's share before a resume is not counted)."""


@dataclass(frozen=True)
class DatasetRecipe:
    """One identification dataset of a lift.

    Attributes:
        name: its folder name under ``ROOT/data/s<seed>/``.
        protocol: how it is collected.
        seed_offset: its seed at identification seed 0 (see :data:`SEED_STRIDE`).
    """

    name: str
    protocol: CollectionProtocol
    seed_offset: int

    def seed(self, identification_seed: int) -> int:
        """The collection seed at ``identification_seed``."""
        return SEED_STRIDE * identification_seed + self.seed_offset


@dataclass(frozen=True)
class LiftRecipe:
    """A lift and the datasets it is fitted on.

    Attributes:
        lift: a registered lift (:mod:`agents.koopman.lifts`).
        stem: model file name stem (``ROOT/models/<stem>_s<seed>.npz``).
        datasets: its datasets.
    """

    lift: str
    stem: str
    datasets: tuple[DatasetRecipe, ...]


def _default_recipes() -> tuple[LiftRecipe, ...]:
    published = ReproduceConfig()
    return (
        LiftRecipe("paper", "koopman", (DatasetRecipe("step_a40", published.protocol, 0),)),
        LiftRecipe(
            "strain",
            "strain",
            tuple(DatasetRecipe(n, p, s) for n, p, s in published.strain_datasets),
        ),
    )


DEFAULT_RECIPES = _default_recipes()
"""The README's identification protocols: the paper's lift and the strain lift."""


@dataclass(frozen=True)
class IdentificationLayout:
    """Where identification seeds' datasets and models live (see the module docstring)."""

    root: Path

    def dataset_dir(self, seed: int, dataset: DatasetRecipe) -> Path:
        return Path(self.root) / "data" / f"s{seed}" / dataset.name

    def model_path(self, seed: int, recipe: LiftRecipe) -> Path:
        return Path(self.root) / "models" / f"{recipe.stem}_s{seed}.npz"


def _rod_identity(rod: Mapping[str, Any]) -> dict[str, Any]:
    """A rod config without its physics backend (both simulate the same arm)."""
    return {k: v for k, v in rod.items() if k != "physics_backend"}


def check_model(
    metadata: Mapping[str, Any],
    path: Path | str,
    recipe: LiftRecipe,
    seed: int,
    rod: Mapping[str, Any],
    max_torque_density: float,
) -> None:
    """Refuse a model (its ``metadata``, from ``path``) that was not fitted on
    ``recipe``'s datasets at identification seed ``seed`` on the arm ``rod``.

    Raises:
        DatasetError: naming the first field that differs and both values.
    """
    dataset = metadata.get("dataset") or {}
    expected = {
        "lift": recipe.lift,
        "protocols": [asdict(d.protocol) for d in recipe.datasets],
        "seeds": [d.seed(seed) for d in recipe.datasets],
        "rod_config": _rod_identity(rod),
        "max_torque_density_n_m_per_m": float(max_torque_density),
    }
    found = {
        "lift": metadata.get("lift"),
        "protocols": dataset.get("protocols"),
        "seeds": dataset.get("seeds"),
        "rod_config": _rod_identity(dataset.get("rod_config") or {}),
        "max_torque_density_n_m_per_m": metadata.get("max_torque_density_n_m_per_m"),
    }
    for key, value in expected.items():
        if found[key] != value:
            raise DatasetError(
                f"{path}: a cached model of another identification ({key}: {found[key]!r}, "
                f"identification seed {seed} needs {value!r}); move it or choose another "
                "--ident-root"
            )


def _collect_job(
    out_dir: str, rod: dict[str, Any], protocol: dict[str, Any], seed: int, scale: float
) -> float:
    """Collect (or resume) one dataset here, then record the seconds this call took."""
    from soft_shape_envs.collect import collect

    start = time.perf_counter()
    collect(
        Path(out_dir),
        RodConfig.from_dict(rod),
        CollectionProtocol(**protocol),
        seed=seed,
        max_torque_density=scale,
        executor=InlineExecutor(),
        arms_per_worker=ARMS_PER_JOB_CHUNK,
    )
    seconds = time.perf_counter() - start
    write_json(Path(out_dir) / WALL_CLOCK_FILE, {"wall_clock_s": seconds, "complete": True})
    return seconds


def _dataset_complete(out_dir: str, *_: Any) -> bool:
    """A dataset collected to the end by :func:`_collect_job` (or adopted: its
    manifest's every trajectory file exists)."""
    folder = Path(out_dir)
    record = folder / WALL_CLOCK_FILE
    if record.is_file():
        return True
    manifest = folder / "manifest.json"
    if not manifest.is_file():
        return False
    splits = json.loads(manifest.read_text())["splits"]
    return all(
        (folder / split / f"traj_{i:05d}.npz").is_file()
        for split, n in splits.items()
        for i in range(n)
    )


def _collection_wall_clock(folder: Path) -> float | None:
    record = folder / WALL_CLOCK_FILE
    return float(json.loads(record.read_text())["wall_clock_s"]) if record.is_file() else None


def _fit_job(
    path: str,
    recipe: LiftRecipe,
    data_dirs: list[str],
    seed: int,
    rod: dict[str, Any],
    max_torque_density: float,
) -> str:
    """Fit, check and save one identification seed's model, with its wall-clock (a
    dataset adopted from elsewhere is checked here, through the model's record of it)."""
    from agents.identification import fit_model

    start = time.perf_counter()
    model = fit_model(data_dirs, recipe.lift)
    fit_s = time.perf_counter() - start
    check_model(model.metadata, path, recipe, seed, rod, max_torque_density)
    collections = [_collection_wall_clock(Path(d)) for d in data_dirs]
    model.metadata["identification_seed"] = seed
    model.metadata["fit_wall_clock_s"] = fit_s
    model.metadata["collect_wall_clock_s"] = (
        None if None in collections else float(sum(c for c in collections if c is not None))
    )
    model.metadata["identification_wall_clock_s"] = (
        None if None in collections else fit_s + model.metadata["collect_wall_clock_s"]
    )
    model.save(Path(path))
    return path


def identification_models(
    layout: IdentificationLayout,
    seeds: Sequence[int],
    rod: RodConfig,
    max_torque_density: float = 1000.0,
    recipes: Sequence[LiftRecipe] = DEFAULT_RECIPES,
    executor: Executor | None = None,
    progress: bool = False,
) -> dict[str, list[Path]]:
    """Collect and fit what the cache lacks; the model files of every lift and seed.

    Args:
        layout: the cache.
        seeds: identification seeds (distinct, non-negative).
        rod: the arm of the board's env.
        max_torque_density: its action scale [N*m/m].
        recipes: the lifts and their datasets.
        executor: where the jobs run (None: here, in turn).
        progress: progress bars on stderr.

    Returns:
        ``{lift: [model path per seed]}``.

    Raises:
        ValueError: repeated or negative seeds.
        DatasetError: a cached dataset or model of another identification.
    """
    from agents.koopman.edmd import KoopmanModel

    if not seeds or len(set(seeds)) != len(seeds) or min(seeds) < 0:
        raise ValueError(f"identification seeds must be distinct and >= 0, got {list(seeds)}")
    executor = executor or InlineExecutor()
    rod_dict = rod.to_dict()
    collections = {
        str(layout.dataset_dir(s, d)): (rod_dict, asdict(d.protocol), d.seed(s), max_torque_density)
        for recipe in recipes
        for s in seeds
        for d in recipe.datasets
    }
    models: dict[str, list[Path]] = {}
    fits = []
    for recipe in recipes:
        models[recipe.lift] = [layout.model_path(s, recipe) for s in seeds]
        for s, path in zip(seeds, models[recipe.lift], strict=True):
            if path.is_file():
                metadata = KoopmanModel.load(path).metadata
                check_model(metadata, path, recipe, s, rod_dict, max_torque_density)
            else:
                dirs = [str(layout.dataset_dir(s, d)) for d in recipe.datasets]
                fits.append((str(path), recipe, dirs, s, rod_dict, max_torque_density))
    needed = {d for fit in fits for d in fit[2]}
    jobs = [(d, *args) for d, args in collections.items() if d in needed]
    run_jobs(_collect_job, jobs, executor, finished=lambda job: _dataset_complete(*job),
             progress=progress, label="identification data")  # fmt: skip
    run_jobs(_fit_job, fits, executor, progress=progress, label="identification fits")
    return models


def board_arm(env_kwargs: Mapping[str, Any]) -> tuple[RodConfig, float]:
    """The arm and action scale [N*m/m] of the env ``gym.make(ENV_ID, **env_kwargs)``."""
    from soft_shape_envs.settings import EnvSettings

    arguments = {k: v for k, v in env_kwargs.items() if k != "max_episode_steps"}
    settings = EnvSettings.from_kwargs(None, "SoftArmShapeEnv", **arguments)
    return settings.rod_config, float(settings.max_torque_density)


def identification_choices(
    root: Path | str,
    seeds: Sequence[int],
    env_kwargs: Mapping[str, Any] | None = None,
    adaptive: bool = True,
    recipes: Sequence[LiftRecipe] = DEFAULT_RECIPES,
    executor: Executor | None = None,
    progress: bool = False,
) -> tuple[list[AgentChoice], dict[str, Any]]:
    """The leaderboard's Koopman agents over identification seeds: every lift's models
    (collected and fitted as needed, :func:`identification_models`) with their fixed
    and (``adaptive``) adaptive Koopman-MPC, each model one run of its row.

    Returns:
        The agent choices and the record of ``leaderboard.json``'s
        ``config.identification``.
    """
    rod, scale = board_arm(env_kwargs or {})
    layout = IdentificationLayout(Path(root))
    models = identification_models(layout, seeds, rod, scale, recipes, executor, progress)
    paths = [path for lift_paths in models.values() for path in lift_paths]
    record = {
        "root": str(root),
        "seeds": list(seeds),
        "seed_stride": SEED_STRIDE,
        "recipes": [asdict(recipe) for recipe in recipes],
        "models": {lift: [str(p) for p in lift_paths] for lift, lift_paths in models.items()},
    }
    return koopman_choices(paths, adaptive), record


__all__ = [
    "board_arm",
    "identification_choices",
    "DEFAULT_RECIPES",
    "SEED_STRIDE",
    "DatasetRecipe",
    "IdentificationLayout",
    "LiftRecipe",
    "check_model",
    "identification_models",
]

"""Identification data: random-torque trajectories of the env's own arm.

Two protocols (``CollectionProtocol.kind``):

- ``"step"`` (the paper's, Section V): from the straight rest shape, one random
  constant action, every control point uniform in [-amplitude, amplitude] N*m/m, held
  for the whole trajectory (20 s, 2000 samples at Ts = 0.01 s).
- ``"piecewise"``: the same, but the action is re-drawn after random holds of
  ``hold_min_s`` to ``hold_max_s``. With step inputs u_{k-1} = u_k except at the
  onset, so a regression cannot tell their effects apart; re-drawn inputs can.

Each trajectory is simulated by ``SoftArmShapeEnv`` itself (same config object, so the
model and the env cannot drift apart), seeded by ``(seed, split, index)`` alone (a
dataset is bit-for-bit reproducible whatever the order or number of workers), and
written to its own file atomically: an interrupted run resumes where it stopped.
"""

from __future__ import annotations

import json
from concurrent.futures import Executor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from soft_shape_envs.config import RodConfig
from soft_shape_envs.dataset import (
    DATASET_FORMAT,
    DATASET_FORMAT_VERSION,
    DatasetError,
    Trajectory,
    atomic_write_text,
    save_trajectory,
)
from soft_shape_envs.executors import ProgressCallback, run_jobs
from soft_shape_envs.layout import ACTION_DIM, OBSERVATION_LAYOUT
from soft_shape_envs.provenance import package_versions

SPLITS = ("train", "val")
_SPLIT_IDS = {"train": 0, "val": 1}


@dataclass(frozen=True)
class CollectionProtocol:
    """How the identification data are generated (defaults: the paper's protocol).

    Attributes:
        kind: ``"step"`` (one constant action) or ``"piecewise"`` (re-drawn actions).
        amplitude_n_m_per_m: control-point torques uniform in [-a, a] [N*m/m].
        duration_s: simulated time per trajectory [s].
        n_train: training trajectories.
        n_val: validation trajectories.
        hold_min_s: shortest hold of one action (``"piecewise"``) [s].
        hold_max_s: longest hold of one action (``"piecewise"``) [s].
    """

    kind: Literal["step", "piecewise"] = "step"
    amplitude_n_m_per_m: float = 40.0
    duration_s: float = 20.0
    n_train: int = 30
    n_val: int = 6
    hold_min_s: float = 0.5
    hold_max_s: float = 2.0

    def __post_init__(self) -> None:
        if self.kind not in ("step", "piecewise"):
            raise ValueError(f"kind must be 'step' or 'piecewise', got {self.kind!r}")
        if not self.amplitude_n_m_per_m > 0:
            raise ValueError(f"amplitude_n_m_per_m must be > 0, got {self.amplitude_n_m_per_m}")
        if not self.duration_s > 0:
            raise ValueError(f"duration_s must be > 0, got {self.duration_s}")
        if self.n_train < 1 or self.n_val < 0:
            raise ValueError(f"need n_train >= 1 and n_val >= 0, got {self.n_train}, {self.n_val}")
        if not 0 < self.hold_min_s <= self.hold_max_s:
            raise ValueError(
                f"need 0 < hold_min_s <= hold_max_s, got {self.hold_min_s}, {self.hold_max_s}"
            )


def _package_versions() -> dict[str, str]:
    return package_versions(("numpy", "pyelastica", "gymnasium", "soft-shape-envs"), "unknown")


def action_schedule(
    protocol: CollectionProtocol, control_period_s: float, rng: np.random.Generator
) -> np.ndarray:
    """Control-point torques for every control step: (n_steps, 10) [N*m/m]."""
    n_steps = round(protocol.duration_s / control_period_s)
    amplitude = protocol.amplitude_n_m_per_m
    if protocol.kind == "step":
        return np.repeat(rng.uniform(-amplitude, amplitude, (1, ACTION_DIM)), n_steps, 0)
    torques = np.empty((n_steps, ACTION_DIM))
    start = 0
    while start < n_steps:
        hold = round(rng.uniform(protocol.hold_min_s, protocol.hold_max_s) / control_period_s)
        torques[start : start + max(hold, 1)] = rng.uniform(-amplitude, amplitude, ACTION_DIM)
        start += max(hold, 1)
    return torques


def _inputs(
    config: RodConfig,
    protocol: CollectionProtocol,
    seed: int,
    split: str,
    index: int,
    max_torque_density: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Torques [N*m/m] and normalised actions (T, 10) of one case, from its own seed."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, _SPLIT_IDS[split], index]))
    torques = action_schedule(protocol, config.control_period_s, rng)
    actions = torques / max_torque_density
    if np.abs(actions).max() > 1.0:
        raise ValueError(
            f"amplitude {protocol.amplitude_n_m_per_m} N*m/m exceeds max_torque_density "
            f"{max_torque_density} N*m/m"
        )
    return torques, actions


def simulate_trajectory(
    config: RodConfig,
    protocol: CollectionProtocol,
    seed: int,
    split: str,
    index: int,
    max_torque_density: float,
) -> Trajectory:
    """Simulate one trajectory of the protocol on the env's arm."""
    from soft_shape_envs.arm_shape_v0 import SoftArmShapeEnv

    torques, actions = _inputs(config, protocol, seed, split, index, max_torque_density)
    env = SoftArmShapeEnv(rod_config=config, max_torque_density=max_torque_density)
    observations = np.empty((len(actions) + 1, OBSERVATION_LAYOUT.size), dtype=np.float32)
    obs, _ = env.reset(seed=seed)
    observations[0] = obs["observation"]
    for k, action in enumerate(actions):
        obs, _, terminated, _, _ = env.step(action)
        if terminated:
            raise RuntimeError(f"trajectory {split}/{index} diverged at step {k}")
        observations[k + 1] = obs["observation"]
    env.close()
    return _trajectory(
        config,
        protocol,
        seed,
        split,
        index,
        max_torque_density,
        observations.astype(np.float64),
        actions,
        torques,
    )


def simulate_trajectories_batched(
    config: RodConfig,
    protocol: CollectionProtocol,
    seed: int,
    cases: list[tuple[str, int]],
    max_torque_density: float,
    physics_threads: int | None = None,
) -> list[Trajectory]:
    """Simulate several ``(split, index)`` trajectories at once in the native vector env
    (all arms in one PyElastica memory block, stepped on ``physics_threads`` threads).
    Each equals ``simulate_trajectory`` of the same case bit for bit (the vector env
    equals single envs exactly, on any number of threads)."""
    from soft_shape_envs.vector import SoftArmShapeVectorEnv

    inputs = [_inputs(config, protocol, seed, s, i, max_torque_density) for s, i in cases]
    torques = np.stack([t for t, _ in inputs])  # (K, T, 10)
    actions = np.stack([a for _, a in inputs])
    n_arms, n_steps = actions.shape[:2]
    envs = SoftArmShapeVectorEnv(
        num_envs=n_arms,
        rod_config=config,
        max_torque_density=max_torque_density,
        max_episode_steps=n_steps + 1,
        physics_threads=physics_threads,
    )
    layout = OBSERVATION_LAYOUT
    observations = np.empty((n_arms, n_steps + 1, layout.size), dtype=np.float32)
    obs, _ = envs.reset(seed=seed)
    observations[:, 0] = obs["observation"]
    for k in range(n_steps):
        obs, _, terminated, _, _ = envs.step(actions[:, k])
        if terminated.any():
            raise RuntimeError(f"trajectories {np.flatnonzero(terminated)} diverged at step {k}")
        observations[:, k + 1] = obs["observation"]
    envs.close()
    flat = observations.astype(np.float64)
    return [
        _trajectory(
            config,
            protocol,
            seed,
            split,
            index,
            max_torque_density,
            flat[i],
            actions[i],
            torques[i],
        )
        for i, (split, index) in enumerate(cases)
    ]


def _trajectory(
    config: RodConfig,
    protocol: CollectionProtocol,
    seed: int,
    split: str,
    index: int,
    max_torque_density: float,
    observations: np.ndarray,
    actions: np.ndarray,
    torques: np.ndarray,
) -> Trajectory:
    """Package recorded observations (T + 1, 118) and inputs as a ``Trajectory``."""
    layout = OBSERVATION_LAYOUT
    n = observations.shape[0]
    return Trajectory(
        times_s=np.arange(n, dtype=np.float64) * config.control_period_s,
        positions_m=layout.positions(observations),
        orientations=layout.orientations(observations),
        velocities_m_per_s=observations[:, layout.slices["velocities"]].reshape(n, 6, 3),
        actions=actions,
        torques_n_m_per_m=torques,
        metadata={
            "rod_config": config.to_dict(),
            "protocol": asdict(protocol),
            "seed": seed,
            "split": split,
            "index": index,
            "max_torque_density_n_m_per_m": max_torque_density,
            "versions": _package_versions(),
        },
    )


def _dataset_identity(manifest: dict[str, Any]) -> dict[str, Any]:
    """What makes two manifests the same dataset: everything but the package versions
    and the physics backend (the backends simulate the same arm to about 1e-15 m, so a
    dataset may be resumed with either)."""
    identity = {key: value for key, value in manifest.items() if key != "versions"}
    identity["rod_config"] = {
        key: value
        for key, value in identity.get("rod_config", {}).items()
        if key != "physics_backend"
    }
    return identity


Job = tuple[dict[str, Any], dict[str, Any], int, list[tuple[str, int, str]], float, int | None]


def _job(args: Job) -> list[str]:
    """Simulate and write one chunk of trajectories (one arm each in one batched env)."""
    config_dict, protocol_dict, seed, cases, max_torque, physics_threads = args
    config, protocol = RodConfig.from_dict(config_dict), CollectionProtocol(**protocol_dict)
    if len(cases) == 1:
        split, index, _ = cases[0]
        trajectories = [simulate_trajectory(config, protocol, seed, split, index, max_torque)]
    else:
        trajectories = simulate_trajectories_batched(
            config,
            protocol,
            seed,
            [(split, index) for split, index, _ in cases],
            max_torque,
            physics_threads,
        )
    for (_, _, path), trajectory in zip(cases, trajectories, strict=True):
        save_trajectory(Path(path), trajectory)
    return [path for _, _, path in cases]


def collect(
    out_dir: Path,
    config: RodConfig,
    protocol: CollectionProtocol,
    seed: int = 0,
    max_torque_density: float = 1000.0,
    executor: Executor | None = None,
    progress: bool | ProgressCallback = False,
    arms_per_worker: int = 1,
) -> dict[str, Any]:
    """Collect (or resume collecting) a dataset into ``out_dir``.

    Args:
        out_dir: dataset folder; existing trajectory files of the same dataset are kept.
        config: the rod, as the env uses it.
        protocol: what to simulate.
        seed: dataset seed.
        max_torque_density: the env's action scale [N*m/m], recorded with the data.
        executor: where trajectories run; default a process pool on every core. Any
            ``concurrent.futures.Executor`` works (a cluster engine can plug in here).
        progress: True shows a progress bar with the ETA; a callable is called as
            ``progress(done, total, eta_s)`` after each finished job
            (:func:`soft_shape_envs.executors.run_jobs`).
        arms_per_worker: trajectories simulated together in one native vector env
            (one PyElastica memory block) per job; 1 simulates each alone. The files
            are bit-identical either way. A pooled job's block runs on one physics
            thread (the pool spreads the jobs over the cores, and numba's OpenMP
            threads are not safe in a forked worker).

    Returns:
        The manifest.

    Raises:
        DatasetError: ``out_dir`` holds a dataset of another config, protocol or seed.
    """
    out_dir = Path(out_dir)
    splits = {"train": protocol.n_train, "val": protocol.n_val}
    manifest: dict[str, Any] = {
        "format": DATASET_FORMAT,
        "format_version": DATASET_FORMAT_VERSION,
        "rod_config": config.to_dict(),
        "protocol": asdict(protocol),
        "seed": seed,
        "max_torque_density_n_m_per_m": max_torque_density,
        "splits": splits,
    }
    manifest_path = out_dir / "manifest.json"
    if manifest_path.exists():
        existing = json.loads(manifest_path.read_text())
        if _dataset_identity(existing) != _dataset_identity(manifest):
            raise DatasetError(
                f"{out_dir} already holds a different dataset (config, protocol or seed); "
                "choose another --out"
            )
    manifest["versions"] = _package_versions()
    out_dir.mkdir(parents=True, exist_ok=True)
    if not manifest_path.exists():
        atomic_write_text(manifest_path, json.dumps(manifest, indent=2, sort_keys=True))
    if not isinstance(arms_per_worker, int) or arms_per_worker < 1:
        raise ValueError(f"arms_per_worker must be a positive integer, got {arms_per_worker!r}")
    missing = [
        (split, index, str(out_dir / split / f"traj_{index:05d}.npz"))
        for split in SPLITS
        for index in range(splits[split])
        # atomic writes: an existing file is complete
        if not (out_dir / split / f"traj_{index:05d}.npz").exists()
    ]
    jobs: list[Job] = [
        (
            config.to_dict(),
            asdict(protocol),
            seed,
            missing[i : i + arms_per_worker],
            max_torque_density,
            None,  # the simulator's default: one thread in a pool worker
        )
        for i in range(0, len(missing), arms_per_worker)
    ]
    run_jobs(_job, [(job,) for job in jobs], executor, progress=progress, label="collect")
    return manifest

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
import os
import platform
import time
from collections.abc import Callable
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from importlib import metadata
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
from soft_shape_envs.layout import ACTION_DIM, OBSERVATION_LAYOUT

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
    versions = {"python": platform.python_version()}
    for name in ("numpy", "pyelastica", "gymnasium", "soft-shape-envs"):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "unknown"
    return versions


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

    rng = np.random.default_rng(np.random.SeedSequence([seed, _SPLIT_IDS[split], index]))
    torques = action_schedule(protocol, config.control_period_s, rng)
    actions = torques / max_torque_density
    if np.abs(actions).max() > 1.0:
        raise ValueError(
            f"amplitude {protocol.amplitude_n_m_per_m} N*m/m exceeds max_torque_density "
            f"{max_torque_density} N*m/m"
        )
    env = SoftArmShapeEnv(rod_config=config, max_torque_density=max_torque_density)
    n = len(actions) + 1
    positions = np.empty((n, 6, 3))
    orientations = np.empty((n, 6, 3, 3))
    velocities = np.empty((n, 6, 3))
    layout = OBSERVATION_LAYOUT
    obs, _ = env.reset(seed=seed)
    for k in range(n):
        flat = obs["observation"].astype(np.float64)
        positions[k] = layout.positions(flat)
        orientations[k] = layout.orientations(flat)
        velocities[k] = flat[layout.slices["velocities"]].reshape(6, 3)
        if k < len(actions):
            obs, _, terminated, _, info = env.step(actions[k])
            if terminated:
                raise RuntimeError(f"trajectory {split}/{index} diverged at step {k}")
    # the observation is float32; store the simulator's float64 state for the last sample
    env.close()
    metadata_doc = {
        "rod_config": config.to_dict(),
        "protocol": asdict(protocol),
        "seed": seed,
        "split": split,
        "index": index,
        "max_torque_density_n_m_per_m": max_torque_density,
        "versions": _package_versions(),
    }
    return Trajectory(
        times_s=np.arange(n, dtype=np.float64) * config.control_period_s,
        positions_m=positions,
        orientations=orientations,
        velocities_m_per_s=velocities,
        actions=actions,
        torques_n_m_per_m=torques,
        metadata=metadata_doc,
    )


def _job(args: tuple[dict[str, Any], dict[str, Any], int, str, int, float, str]) -> str:
    config_dict, protocol_dict, seed, split, index, max_torque, path = args
    trajectory = simulate_trajectory(
        RodConfig.from_dict(config_dict),
        CollectionProtocol(**protocol_dict),
        seed,
        split,
        index,
        max_torque,
    )
    save_trajectory(Path(path), trajectory)
    return path


def collect(
    out_dir: Path,
    config: RodConfig,
    protocol: CollectionProtocol,
    seed: int = 0,
    max_torque_density: float = 1000.0,
    executor: Executor | None = None,
    progress: Callable[[int, int, float], None] | None = None,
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
        progress: called as ``progress(done, total, eta_s)`` after each trajectory.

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
        existing_core = {k: v for k, v in existing.items() if k != "versions"}
        if existing_core != manifest:
            raise DatasetError(
                f"{out_dir} already holds a different dataset (config, protocol or seed); "
                "choose another --out"
            )
    manifest["versions"] = _package_versions()
    out_dir.mkdir(parents=True, exist_ok=True)
    if not manifest_path.exists():
        atomic_write_text(manifest_path, json.dumps(manifest, indent=2, sort_keys=True))
    jobs = []
    for split in SPLITS:
        for index in range(splits[split]):
            path = out_dir / split / f"traj_{index:05d}.npz"
            if not path.exists():  # atomic writes: an existing file is complete
                jobs.append(
                    (
                        config.to_dict(),
                        asdict(protocol),
                        seed,
                        split,
                        index,
                        max_torque_density,
                        str(path),
                    )
                )
    total = len(jobs)
    own_executor = executor is None
    if executor is None:
        executor = ProcessPoolExecutor(max_workers=min(os.cpu_count() or 1, max(total, 1)))
    start = time.perf_counter()
    try:
        futures = [executor.submit(_job, job) for job in jobs]
        for done, future in enumerate(as_completed(futures), start=1):
            future.result()
            if progress is not None:
                elapsed = time.perf_counter() - start
                progress(done, total, elapsed / done * (total - done))
    finally:
        if own_executor:
            executor.shutdown(cancel_futures=True)
    return manifest

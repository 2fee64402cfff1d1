"""Trajectory files: the one on-disk format shared by data collection and agents.

Pure numpy + JSON (no pickle, no PyElastica), format version ``DATASET_FORMAT_VERSION``.

A dataset is a folder::

    DIR/manifest.json          {"format": "softarm-dataset", "format_version": 1,
                                "protocol": {...}, "rod_config": {...}, "splits": {...}}
    DIR/train/traj_00000.npz   one trajectory per file, written atomically
    DIR/val/traj_00000.npz

Each trajectory ``.npz`` holds (T control steps, T + 1 samples, 6 tracking points):

==================================  ==============  =====================================
key                                 shape           meaning
==================================  ==============  =====================================
``format_version``                  ()              int, ``DATASET_FORMAT_VERSION``
``times_s``                         (T + 1,)        sample times [s]
``positions_m``                     (T + 1, 6, 3)   tracking-point positions [m]
``orientations``                    (T + 1, 6, 3, 3) rotation matrices (columns d1, d2, d3)
``velocities_m_per_s``              (T + 1, 6, 3)   tracking-point velocities [m/s]
``actions``                         (T, 10)         normalised action applied from sample
                                                    k to k + 1, in [-1, 1]
``torques_n_m_per_m``               (T, 10)         the same action as control-point
                                                    torque densities [N*m/m]
``metadata_json``                   ()              str: rod config, protocol, seed,
                                                    package versions
==================================  ==============  =====================================
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

# re-exported: the atomic writers lived here before soft_shape_envs.provenance
from soft_shape_envs.provenance import atomic_write_bytes as atomic_write_bytes
from soft_shape_envs.provenance import atomic_write_text as atomic_write_text

DATASET_FORMAT = "softarm-dataset"
DATASET_FORMAT_VERSION = 1
TRAJECTORY_KEYS = (
    "format_version",
    "times_s",
    "positions_m",
    "orientations",
    "velocities_m_per_s",
    "actions",
    "torques_n_m_per_m",
    "metadata_json",
)


class DatasetError(ValueError):
    """A dataset or trajectory file is missing, corrupt or of the wrong format."""


@dataclass(frozen=True)
class Trajectory:
    """One recorded trajectory (see the module docstring for shapes and units)."""

    times_s: NDArray[np.float64]
    positions_m: NDArray[np.float64]
    orientations: NDArray[np.float64]
    velocities_m_per_s: NDArray[np.float64]
    actions: NDArray[np.float64]
    torques_n_m_per_m: NDArray[np.float64]
    metadata: dict[str, Any]

    @property
    def n_steps(self) -> int:
        """Control steps in the trajectory (rows of ``actions``)."""
        return int(self.actions.shape[0])

    def outputs(self) -> NDArray[np.float64]:
        """Flattened tracking-point positions y_k: (T + 1, 18) [m]."""
        return self.positions_m.reshape(self.positions_m.shape[0], -1)


def save_trajectory(path: Path, trajectory: Trajectory) -> None:
    """Write one trajectory atomically; a crash never leaves a partial file."""
    arrays: dict[str, Any] = {
        "format_version": np.array(DATASET_FORMAT_VERSION),
        "times_s": trajectory.times_s,
        "positions_m": trajectory.positions_m,
        "orientations": trajectory.orientations,
        "velocities_m_per_s": trajectory.velocities_m_per_s,
        "actions": trajectory.actions,
        "torques_n_m_per_m": trajectory.torques_n_m_per_m,
        "metadata_json": np.array(json.dumps(trajectory.metadata, sort_keys=True)),
    }
    atomic_write_bytes(Path(path), lambda handle: np.savez_compressed(handle, **arrays))


def load_trajectory(path: Path) -> Trajectory:
    """Read and validate one trajectory file.

    Raises:
        DatasetError: the file is missing, not a valid npz, of another format version,
            lacks a key, or has inconsistent shapes.
    """
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"trajectory file not found: {path}")
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [key for key in TRAJECTORY_KEYS if key not in data.files]
            if missing:
                raise DatasetError(f"{path}: missing keys {missing}")
            arrays = {key: data[key] for key in TRAJECTORY_KEYS}
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as error:
        if isinstance(error, DatasetError):
            raise
        raise DatasetError(f"{path}: not a readable trajectory file ({error})") from error
    version = int(arrays["format_version"])
    if version != DATASET_FORMAT_VERSION:
        raise DatasetError(
            f"{path}: format_version {version}, this package reads {DATASET_FORMAT_VERSION}"
        )
    n_samples = arrays["times_s"].shape[0]
    expected = {
        "positions_m": (n_samples, None, 3),
        "orientations": (n_samples, None, 3, 3),
        "velocities_m_per_s": (n_samples, None, 3),
        "actions": (n_samples - 1, None),
        "torques_n_m_per_m": (n_samples - 1, None),
    }
    for key, shape in expected.items():
        actual = arrays[key].shape
        if len(actual) != len(shape) or any(
            want is not None and want != got for want, got in zip(shape, actual, strict=True)
        ):
            raise DatasetError(f"{path}: {key} has shape {actual}, expected {shape}")
    return Trajectory(
        times_s=arrays["times_s"].astype(np.float64),
        positions_m=arrays["positions_m"].astype(np.float64),
        orientations=arrays["orientations"].astype(np.float64),
        velocities_m_per_s=arrays["velocities_m_per_s"].astype(np.float64),
        actions=arrays["actions"].astype(np.float64),
        torques_n_m_per_m=arrays["torques_n_m_per_m"].astype(np.float64),
        metadata=json.loads(str(arrays["metadata_json"])),
    )


def trajectory_paths(dataset_dir: Path, split: str) -> list[Path]:
    """Sorted trajectory files of one split (``"train"`` or ``"val"``)."""
    return sorted((Path(dataset_dir) / split).glob("traj_*.npz"))


def read_manifest(dataset_dir: Path) -> dict[str, Any]:
    """Read and check ``manifest.json`` of a dataset folder."""
    path = Path(dataset_dir) / "manifest.json"
    if not path.is_file():
        raise DatasetError(f"not a dataset folder (no manifest.json): {dataset_dir}")
    try:
        manifest: dict[str, Any] = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise DatasetError(f"{path}: corrupt manifest ({error})") from error
    if manifest.get("format") != DATASET_FORMAT:
        raise DatasetError(f"{path}: format {manifest.get('format')!r} is not {DATASET_FORMAT!r}")
    if manifest.get("format_version") != DATASET_FORMAT_VERSION:
        raise DatasetError(
            f"{path}: format_version {manifest.get('format_version')}, "
            f"this package reads {DATASET_FORMAT_VERSION}"
        )
    return manifest


def load_split(dataset_dir: Path, split: str) -> list[Trajectory]:
    """Load every trajectory of one split, checking the manifest first."""
    manifest = read_manifest(dataset_dir)
    paths = trajectory_paths(dataset_dir, split)
    expected = manifest.get("splits", {}).get(split)
    if expected is not None and len(paths) != expected:
        raise DatasetError(
            f"{dataset_dir}: split {split!r} has {len(paths)} trajectories, manifest says "
            f"{expected} (an interrupted collection? run `softarm collect` again to resume)"
        )
    return [load_trajectory(path) for path in paths]

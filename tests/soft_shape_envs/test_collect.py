from __future__ import annotations

import os
import signal
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

import numpy as np
import pytest

from soft_shape_envs.collect import CollectionProtocol, action_schedule, collect
from soft_shape_envs.config import RodConfig
from soft_shape_envs.dataset import (
    DatasetError,
    load_split,
    load_trajectory,
    read_manifest,
    trajectory_paths,
)

TINY_ROD = RodConfig(n_elements=5)
TINY = CollectionProtocol(
    kind="piecewise", duration_s=0.3, n_train=4, n_val=2, hold_min_s=0.05, hold_max_s=0.1
)


def test_dataset_round_trip_has_the_documented_content(tmp_path):
    collect(tmp_path, TINY_ROD, TINY, seed=3)
    manifest = read_manifest(tmp_path)
    assert manifest["splits"] == {"train": 4, "val": 2}
    train = load_split(tmp_path, "train")
    assert len(train) == 4
    trajectory = train[0]
    assert trajectory.positions_m.shape == (31, 6, 3)
    assert trajectory.orientations.shape == (31, 6, 3, 3)
    assert trajectory.actions.shape == (30, 10)
    np.testing.assert_allclose(trajectory.torques_n_m_per_m, trajectory.actions * 1000.0)
    assert np.abs(trajectory.torques_n_m_per_m).max() <= TINY.amplitude_n_m_per_m
    np.testing.assert_allclose(trajectory.positions_m[0, :, 2], np.linspace(0, 1, 6), atol=1e-7)
    assert trajectory.metadata["rod_config"]["n_elements"] == 5
    assert "numpy" in trajectory.metadata["versions"]
    # the recorded arm moved under the recorded torques
    assert np.abs(trajectory.positions_m[-1, -1, :2]).max() > 1e-4


def test_batched_collection_is_bit_identical_to_one_arm_at_a_time(tmp_path):
    collect(tmp_path / "single", TINY_ROD, TINY, seed=9)
    collect(tmp_path / "batched", TINY_ROD, TINY, seed=9, arms_per_worker=4)
    for split in ("train", "val"):
        singles = trajectory_paths(tmp_path / "single", split)
        batched = trajectory_paths(tmp_path / "batched", split)
        assert [p.name for p in singles] == [p.name for p in batched]
        for a_path, b_path in zip(singles, batched, strict=True):
            a, b = load_trajectory(a_path), load_trajectory(b_path)
            np.testing.assert_array_equal(a.positions_m, b.positions_m)
            np.testing.assert_array_equal(a.orientations, b.orientations)
            np.testing.assert_array_equal(a.torques_n_m_per_m, b.torques_n_m_per_m)
            assert a.metadata == b.metadata


def test_step_protocol_holds_one_action_and_piecewise_redraws():
    rng = np.random.default_rng(0)
    step = action_schedule(CollectionProtocol(kind="step", duration_s=1.0), 0.01, rng)
    assert step.shape == (100, 10) and np.all(step == step[0])
    piecewise = action_schedule(CollectionProtocol(kind="piecewise", duration_s=5.0), 0.01, rng)
    changes = np.flatnonzero(np.any(np.diff(piecewise, axis=0) != 0, axis=1))
    holds = np.diff(changes)
    assert len(changes) >= 2 and holds.min() >= 50 and holds.max() <= 200


def test_interrupted_collection_resumes_without_loss_or_duplicates(tmp_path):
    reference = tmp_path / "reference"
    collect(reference, TINY_ROD, TINY, seed=5)
    interrupted = tmp_path / "interrupted"
    executor = ProcessPoolExecutor(max_workers=1)

    def kill_worker(done: int, total: int, eta_s: float) -> None:
        if done == 2:
            for pid in list(executor._processes):  # noqa: SLF001  (test: kill a worker)
                os.kill(pid, signal.SIGKILL)

    with pytest.raises(BrokenProcessPool):
        collect(interrupted, TINY_ROD, TINY, seed=5, executor=executor, progress=kill_worker)
    executor.shutdown()
    partial = trajectory_paths(interrupted, "train") + trajectory_paths(interrupted, "val")
    assert 2 <= len(partial) < 6
    incomplete = "train" if len(trajectory_paths(interrupted, "train")) < 4 else "val"
    with pytest.raises(DatasetError, match="resume"):
        load_split(interrupted, incomplete)
    assert not list(interrupted.rglob("*.tmp"))  # no half-written file
    collect(interrupted, TINY_ROD, TINY, seed=5)
    for split in ("train", "val"):
        names = [p.name for p in trajectory_paths(interrupted, split)]
        assert names == [p.name for p in trajectory_paths(reference, split)]
        for mine, theirs in zip(
            trajectory_paths(interrupted, split), trajectory_paths(reference, split), strict=True
        ):
            a, b = load_trajectory(mine), load_trajectory(theirs)
            np.testing.assert_array_equal(a.positions_m, b.positions_m)
            np.testing.assert_array_equal(a.actions, b.actions)


def test_a_different_dataset_in_the_same_folder_is_refused(tmp_path):
    collect(tmp_path, TINY_ROD, TINY, seed=1)
    with pytest.raises(DatasetError, match="different dataset"):
        collect(tmp_path, TINY_ROD, TINY, seed=2)


def test_missing_keys_and_corrupt_files_raise_clear_errors(tmp_path):
    collect(tmp_path, TINY_ROD, TINY, seed=1)
    path = trajectory_paths(tmp_path, "train")[0]
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files if k != "actions"}
    broken = tmp_path / "missing.npz"
    np.savez(broken, **arrays)
    with pytest.raises(DatasetError, match="missing keys"):
        load_trajectory(broken)
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(path.read_bytes()[:200])
    with pytest.raises(DatasetError, match="not a readable"):
        load_trajectory(truncated)
    with pytest.raises(DatasetError, match="no manifest"):
        load_split(tmp_path / "train", "train")


def test_bad_protocol_values_raise():
    with pytest.raises(ValueError, match="amplitude"):
        CollectionProtocol(amplitude_n_m_per_m=-1.0)
    with pytest.raises(ValueError, match="kind"):
        CollectionProtocol(kind="chirp")  # type: ignore[arg-type]

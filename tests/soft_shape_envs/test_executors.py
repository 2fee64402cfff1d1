"""Grids on Ray give the files of the process pool; a missing Ray names its extra."""

from __future__ import annotations

import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from soft_shape_envs.collect import CollectionProtocol, collect
from soft_shape_envs.config import RodConfig
from soft_shape_envs.dataset import load_trajectory, trajectory_paths
from soft_shape_envs.executors import RayExecutor, RayMissingError, make_executor

TINY_ROD = RodConfig(n_elements=5)
TINY = CollectionProtocol(
    kind="piecewise", duration_s=0.3, n_train=3, n_val=1, hold_min_s=0.05, hold_max_s=0.1
)


def test_collect_on_ray_writes_the_files_of_the_process_pool(tmp_path, local_ray):
    with ProcessPoolExecutor(max_workers=2) as pool:
        collect(tmp_path / "pool", TINY_ROD, TINY, seed=5, executor=pool)
    executor = RayExecutor()
    try:
        collect(tmp_path / "ray", TINY_ROD, TINY, seed=5, executor=executor, arms_per_worker=2)
    finally:
        executor.shutdown()
    assert local_ray.is_initialized()  # it joined the running Ray and left it up
    for split in ("train", "val"):
        pool_files = trajectory_paths(tmp_path / "pool", split)
        ray_files = trajectory_paths(tmp_path / "ray", split)
        assert [p.name for p in pool_files] == [p.name for p in ray_files] and pool_files
        for a_path, b_path in zip(pool_files, ray_files, strict=True):
            a, b = load_trajectory(a_path), load_trajectory(b_path)
            np.testing.assert_array_equal(a.positions_m, b.positions_m)
            np.testing.assert_array_equal(a.orientations, b.orientations)
            np.testing.assert_array_equal(a.actions, b.actions)
            assert a.metadata == b.metadata


def test_a_missing_ray_is_a_clear_error_naming_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now fails
    with pytest.raises(RayMissingError, match=r"soft-shape-envs\[ray\]"):
        make_executor("ray")
    with pytest.raises(ValueError, match="executor must be one of"):
        make_executor("dask")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="ray_address needs executor 'ray'"):
        make_executor("process", ray_address="auto")

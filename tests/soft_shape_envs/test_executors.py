"""Grids on Ray give the files of the process pool; a missing Ray names its extra; the
one job runner keeps job order, resumes from finished files and reports progress."""

from __future__ import annotations

import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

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


# -- the job runner ------------------------------------------------------------------------


def _square_to_file(folder: str, value: int) -> int:
    """A grid job: writes its result to its own file and returns it."""
    path = Path(folder) / f"{value}.txt"
    path.write_text(str(value * value))
    return value * value


def _fail_on(value: int, bad: int) -> int:
    if value == bad:
        raise RuntimeError(f"job {value} failed")
    return value


def _finished(job: tuple) -> bool:
    folder, value = job
    return (Path(folder) / f"{value}.txt").is_file()


@pytest.mark.parametrize("kind", ["inline", "process", "default"])
def test_run_jobs_returns_results_in_job_order_and_resumes_from_files(
    tmp_path: Path, kind: str
) -> None:
    from soft_shape_envs.executors import InlineExecutor, run_jobs

    jobs = [(str(tmp_path), v) for v in (3, 1, 2, 5)]
    executor = {"inline": InlineExecutor(), "process": ProcessPoolExecutor(2)}.get(kind)
    calls: list[tuple[int, int, float]] = []
    (tmp_path / "1.txt").write_text("1")  # a job finished before (an interrupted grid)
    results = run_jobs(
        _square_to_file,
        jobs,
        executor,
        finished=_finished,
        progress=lambda done, total, eta_s: calls.append((done, total, eta_s)),
    )
    assert results == [9, None, 4, 25]
    assert [(done, total) for done, total, _ in calls] == [(2, 4), (3, 4), (4, 4)]
    assert calls[-1][2] == 0.0 and all(eta >= 0.0 for _, _, eta in calls)
    # everything finished: nothing runs again
    assert run_jobs(_square_to_file, jobs, executor, finished=_finished) == [None] * 4
    if executor is not None:
        executor.shutdown()


def test_run_jobs_raises_the_first_failure_and_draws_a_tqdm_bar(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from soft_shape_envs.executors import InlineExecutor, run_jobs

    with pytest.raises(RuntimeError, match="job 2 failed"):
        run_jobs(_fail_on, [(1, 2), (2, 2), (3, 2)], InlineExecutor())
    run_jobs(_square_to_file, [(str(tmp_path), 4)], InlineExecutor(), progress=True, label="grid")
    err = capsys.readouterr().err
    assert "grid: 100%" in err and "1/1" in err  # tqdm's line: label, share, count, ETA


def test_progress_bar_callback_draws_a_tqdm_bar_that_closes_at_the_total(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from soft_shape_envs.executors import progress_bar_callback

    report = progress_bar_callback("trials")
    for done in (1, 2, 3):
        report(done, 3, 10.0 * (3 - done))
    err = capsys.readouterr().err
    assert "trials" in err and "3/3" in err and "100%" in err

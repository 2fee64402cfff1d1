"""Identification seeds: real collection and EDMD fits of tiny arms, cached and reused,
a cache of another protocol refused, the same models on Ray, and a Koopman-MPC row
whose runs are its identification seeds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from agents.experiments.identification_seeds import (
    DEFAULT_RECIPES,
    WALL_CLOCK_FILE,
    DatasetRecipe,
    IdentificationLayout,
    LiftRecipe,
    identification_choices,
    identification_models,
)
from agents.experiments.leaderboard import run_leaderboard
from agents.koopman.edmd import KoopmanModel
from agents.registry import AgentChoice
from soft_shape_envs.collect import CollectionProtocol
from soft_shape_envs.config import RodConfig
from soft_shape_envs.dataset import DatasetError

ENV_KWARGS = {"n_elements": 5, "max_episode_steps": 10}
ROD = RodConfig(n_elements=5)


def _protocol(kind: str, amplitude: float) -> CollectionProtocol:
    return CollectionProtocol(kind=kind, amplitude_n_m_per_m=amplitude, duration_s=1.0,
                              n_train=2, n_val=0)  # fmt: skip


TINY = (
    LiftRecipe("paper", "koopman", (DatasetRecipe("step", _protocol("piecewise", 40.0), 0),)),
    LiftRecipe(
        "strain",
        "strain",
        (
            DatasetRecipe("a600", _protocol("piecewise", 600.0), 3),
            DatasetRecipe("a1000", _protocol("piecewise", 1000.0), 4),
        ),
    ),
)


def _mtimes(root: Path) -> dict[str, int]:
    return {str(p): p.stat().st_mtime_ns for p in sorted(root.rglob("*")) if p.is_file()}


def test_each_seed_collects_its_own_data_and_a_second_call_reuses_the_cache(
    tmp_path: Path,
) -> None:
    layout = IdentificationLayout(tmp_path)
    models = identification_models(layout, [0, 1], ROD, recipes=TINY)
    assert models == {
        "paper": [tmp_path / "models" / "koopman_s0.npz", tmp_path / "models" / "koopman_s1.npz"],
        "strain": [tmp_path / "models" / "strain_s0.npz", tmp_path / "models" / "strain_s1.npz"],
    }
    paper_1 = KoopmanModel.load(models["paper"][1]).metadata
    strain_1 = KoopmanModel.load(models["strain"][1]).metadata
    # seed s collects with 10 s + offset: the seed-0 data are the offsets themselves
    assert KoopmanModel.load(models["paper"][0]).metadata["dataset"]["seeds"] == [0]
    assert paper_1["dataset"]["seeds"] == [10] and strain_1["dataset"]["seeds"] == [13, 14]
    assert paper_1["identification_seed"] == 1 and strain_1["lift"] == "strain"
    assert paper_1["dataset"]["samples"] == 2 * 100  # 2 trajectories of 1 s at 100 Hz
    for metadata in (paper_1, strain_1):
        assert metadata["collect_wall_clock_s"] > 0 and metadata["fit_wall_clock_s"] > 0
        assert metadata["identification_wall_clock_s"] == pytest.approx(
            metadata["collect_wall_clock_s"] + metadata["fit_wall_clock_s"]
        )
    first = KoopmanModel.load(models["paper"][0])
    second = KoopmanModel.load(models["paper"][1])
    assert not np.allclose(first.A_, second.A_)  # other data, another model
    record = json.loads((tmp_path / "data" / "s1" / "a600" / WALL_CLOCK_FILE).read_text())
    assert record["complete"] and record["wall_clock_s"] > 0

    before = _mtimes(tmp_path)
    assert identification_models(layout, [0, 1], ROD, recipes=TINY) == models
    assert _mtimes(tmp_path) == before  # nothing collected, fitted or rewritten
    # a lost model is refitted from the cached data alone, to the same numbers; data
    # collected without a record (by hand) are adopted, and their wall-clock is unknown
    models["paper"][1].unlink()
    (tmp_path / "data" / "s1" / "step" / WALL_CLOCK_FILE).unlink()
    identification_models(layout, [1], ROD, recipes=TINY)
    refitted = KoopmanModel.load(models["paper"][1])
    np.testing.assert_array_equal(refitted.A_, second.A_)
    assert refitted.metadata["identification_wall_clock_s"] is None
    assert refitted.metadata["fit_wall_clock_s"] > 0
    kept = {k: v for k, v in before.items() if "/data/" in k and not k.endswith(WALL_CLOCK_FILE)}
    assert {k: v for k, v in _mtimes(tmp_path / "data").items() if k in kept} == kept
    assert not (tmp_path / "data" / "s1" / "step" / WALL_CLOCK_FILE).exists()


def test_a_cache_of_another_identification_is_refused(tmp_path: Path) -> None:
    layout = IdentificationLayout(tmp_path)
    identification_models(layout, [0], ROD, recipes=TINY[:1])
    # the README's protocol (30 x 20 s steps) is not the cached 2 x 1 s piecewise model
    with pytest.raises(DatasetError, match="protocols"):
        identification_models(layout, [0], ROD, recipes=DEFAULT_RECIPES[:1])
    # another arm: the seed's model names its rod
    with pytest.raises(DatasetError, match="rod_config"):
        identification_models(layout, [0], RodConfig(n_elements=10), recipes=TINY[:1])
    with pytest.raises(ValueError, match="distinct"):
        identification_models(layout, [1, 1], ROD, recipes=TINY)


def test_identification_on_ray_fits_the_in_process_models(tmp_path: Path, local_ray) -> None:
    from soft_shape_envs.executors import RayExecutor

    executor = RayExecutor()
    try:
        on_ray = identification_models(
            IdentificationLayout(tmp_path / "ray"), [2], ROD, recipes=TINY, executor=executor
        )
    finally:
        executor.shutdown()
    here = identification_models(IdentificationLayout(tmp_path / "here"), [2], ROD, recipes=TINY)
    for lift in ("paper", "strain"):
        ours, theirs = (KoopmanModel.load(m[lift][0]) for m in (on_ray, here))
        np.testing.assert_array_equal(ours.A_, theirs.A_)
        np.testing.assert_array_equal(ours.B_, theirs.B_)


def test_a_koopman_row_has_one_run_per_identification_seed(tmp_path: Path) -> None:
    choices, record = identification_choices(
        tmp_path / "ident", [0, 1, 2], ENV_KWARGS, adaptive=False, recipes=TINY
    )
    assert [c.name for c in choices] == ["koopman-mpc"] * 6
    document = run_leaderboard(
        tmp_path / "board",
        [*choices, AgentChoice("zero")],
        tasks=("C",),
        env_kwargs=ENV_KWARGS,
        n_bootstrap=200,
        plots=False,
        identification=record,
    )
    rows = {row["agent"]: row for row in document["rows"]}
    assert set(rows) == {"koopman-mpc", "koopman-mpc-strain", "zero"}
    for agent in ("koopman-mpc", "koopman-mpc-strain"):
        row = rows[agent]
        runs = [r for r in document["runs"] if r["agent"] == agent]
        assert row["runs"] == 3 and [r["run"] for r in runs] == [
            f"{stem}_s{s}.npz" for stem in ["koopman" if agent == "koopman-mpc" else "strain"]
            for s in (0, 1, 2)
        ]  # fmt: skip
        errors = [r["summary"]["final_error_m"] for r in runs]
        assert row["final_error_m_ci_low"] <= min(errors) + 1e-12
        assert row["final_error_m_ci_high"] >= max(errors) - 1e-12 or len(set(errors)) == 1
        assert row["training_wall_clock_s"] == pytest.approx(
            np.mean([r["training_wall_clock_s"] for r in runs])
        )
        assert row["training_wall_clock_s"] > 0
    assert document["config"]["identification"]["seeds"] == [0, 1, 2]
    assert document["statistics"]["small_samples"][0]["runs"] == 3
    # one task: the best Koopman row against the zero action on C, no "all" repeating it
    (pair,) = document["statistics"]["probability_of_improvement"]
    assert pair["task"] == "C" and pair["y_agent"] == "zero" and pair["x_runs"] == 3


def test_leaderboard_cli_names_the_field_of_a_cache_it_refuses(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``softarm leaderboard --ident-seeds`` runs the README's protocols: a cache of a
    tiny one is refused before any evaluation, with the differing field named."""
    from agents.cli import main

    identification_models(IdentificationLayout(tmp_path), [0], ROD, recipes=TINY[:1])
    argv = ["leaderboard", "--out", str(tmp_path / "board"), "--ident-seeds", "0"]
    argv += ["--ident-root", str(tmp_path), "--agent", "zero", "--tasks", "C"]
    assert main([*argv, "--n-elements", "5", "--max-steps", "10"]) == 2
    error = capsys.readouterr().err
    assert "koopman_s0.npz: a cached model of another identification (protocols:" in error
    assert not (tmp_path / "board").exists()

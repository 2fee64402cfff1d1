"""``reproduce`` end to end on a tiny configuration (5 elements, short data, 10-step
episodes): every stage runs, the files appear, and the report's numbers are the
library's."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from agents.experiments.reproduce import ReproduceConfig, reproduce
from agents.koopman.edmd import KoopmanModel
from agents.koopman.lifts import lift_of
from agents.koopman.validation import validate
from soft_shape_envs.collect import CollectionProtocol
from soft_shape_envs.config import RodConfig
from soft_shape_envs.dataset import load_split
from soft_shape_envs.tasks import LETTERS

TINY = ReproduceConfig(
    rod=RodConfig(n_elements=5),
    protocol=CollectionProtocol(duration_s=0.5, n_train=3, n_val=2),
    strain_datasets=(
        (
            "tiny_piecewise",
            CollectionProtocol(
                kind="piecewise", amplitude_n_m_per_m=600.0, duration_s=0.5, n_train=3, n_val=0
            ),
            3,
        ),
    ),
    n_reachable=1,
    episode_steps=10,
    hold_steps=12,
)


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path, dict, list[str]]:
    root = tmp_path_factory.mktemp("reproduce")
    out, data, model = root / "results", root / "data" / "step", root / "models" / "k.npz"
    lines: list[str] = []
    document = reproduce(out, data, model, bench=False, log=lines.append, config=TINY)
    return out, data, model, document, lines


def test_reproduce_writes_the_report_the_figures_and_both_models(run) -> None:
    out, _, model, document, lines = run
    for name in ("reproduce.md", "reproduce.json", "fig2_validation.png"):
        assert (out / name).is_file(), name
    for suffix in ("", "_strain"):
        for figure in ("fig3_tip", "fig4_shapes", "fig5_s_errors"):
            assert (out / f"{figure}{suffix}.png").is_file()
    assert (out / "fig_tip_hold.png").is_file()
    assert lift_of(KoopmanModel.load(model)).name == "paper"
    assert lift_of(KoopmanModel.load(model.with_name("k_strain.npz"))).name == "strain"
    assert [line[:3] for line in lines if line[1:3] == "/6"] == ["1/6", "2/6", "3/6", "4/6", "5/6"]
    assert json.loads((out / "reproduce.json").read_text())["tasks"] == json.loads(
        json.dumps(document["tasks"])
    )


def test_reproduce_runs_every_task_with_both_lifts(run) -> None:
    _, _, _, document, _ = run
    expected = ["tip [0.1, 0.2, 0.3]", *LETTERS, "reachable shape 1", "large reachable shape 1"]
    expected.append("reachable tip 1")
    for key in ("tasks", "strain_tasks", "adaptive_tasks", "strain_adaptive_tasks"):
        rows = document[key]
        assert [row["task"] for row in rows] == expected
        assert all(row["steps"] == 10 and row["solver_failures"] == 0 for row in rows)
        assert all(len(row["errors_m"]) == 11 for row in rows)


def test_reproduce_holds_the_tip_target_with_every_koopman_agent(run) -> None:
    out, _, _, document, _ = run
    hold = document["tip_hold"]
    assert [row["agent"] for row in hold] == [
        "koopman-mpc",
        "koopman-mpc-adaptive",
        "koopman-mpc-strain",
        "koopman-mpc-strain-adaptive",
    ]
    for row in hold:
        assert len(row["errors_m"]) == 13 and row["solver_failures"] == 0
        assert row["control_ms_median"] > 0
    markdown = (out / "reproduce.md").read_text()
    assert "## The paper's tip target held for 0.12 s" in markdown
    assert markdown.count("| koopman-mpc-strain-adaptive | k_strain.npz |") == 1


def test_reproduce_reports_the_librarys_validation_numbers(run) -> None:
    out, data, model, document, _ = run
    report = validate(KoopmanModel.load(model), load_split(data, "val"))
    for key in ("min_mean_rmse_m", "max_mean_rmse_m", "horizon_rmse_m"):
        assert document["validation"][key] == pytest.approx(report[key], rel=1e-12)
    markdown = (out / "reproduce.md").read_text()
    assert f"| {report['min_mean_rmse_m']:.2e} m |" in markdown
    assert f"at commit `{document['commit']}`" in markdown and document["commit"] != ""

"""Leaderboard: IQM / bootstrap statistics, sample counts, a tiny end-to-end run."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from rliable import metrics as rliable_metrics

from agents.cli import main
from agents.evaluation import EpisodeRecord, RandomActionAgent
from agents.experiments.leaderboard import run_leaderboard
from agents.experiments.report import GENERATED_HEADER
from agents.experiments.robustness import summary_table
from agents.experiments.statistics import (
    ROW_FIELDS,
    AgentRun,
    board_statistics,
    equal_sample_comparison,
    interquartile_mean,
    iqm_statistic,
    iqm_with_ci,
    koopman_training_samples,
    learning_curve_plateau,
    performance_profile,
    probability_of_improvement,
    stratified_bootstrap_ci,
)
from agents.koopman.edmd import KoopmanModel
from agents.registry import AgentChoice, default_choices, find_runs
from agents.rl import train_ppo

torch.set_num_threads(1)

ENV_KWARGS = {"n_elements": 5, "max_episode_steps": 10}
TINY = {"n_steps": 32, "batch_size": 32, "n_epochs": 1, "policy_kwargs": {"net_arch": [16]}}
FIGURES = (
    "final_error.png",
    "learning_curves.png",
    "final_shapes.png",
    "aggregate_iqm.png",
    "performance_profile.png",
    "probability_of_improvement.png",
)
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
GRID_JSON = Path(__file__).resolve().parents[2] / "results" / "robustness" / "robustness.json"


# -- statistics ----------------------------------------------------------------------------


def test_interquartile_mean_of_known_numbers() -> None:
    assert interquartile_mean([1, 2, 3, 4, 100]) == pytest.approx(3.0)  # drops 1 and 100
    assert interquartile_mean(np.arange(1, 9)) == pytest.approx(4.5)  # mean of 3, 4, 5, 6
    assert interquartile_mean([8, 1, 7, 2]) == pytest.approx(4.5)  # unsorted: mean of 2, 7
    assert interquartile_mean([1, 2, 30]) == pytest.approx(11.0)  # n < 4: the mean
    assert interquartile_mean([5.0]) == 5.0
    with pytest.raises(ValueError):
        interquartile_mean([])


def test_iqm_with_ci_hand_computed() -> None:
    # one task: IQM of 1, 2, 3, 4, 100 drops 1 and 100
    assert iqm_with_ci([[1, 2, 3, 4, 100]])[0] == pytest.approx(3.0)
    # two values: the resamples' means are 0, 0.5, 0.5, 1 (n < 4), so the 95 % interval
    # is [0, 1]
    assert iqm_with_ci([[0.0, 1.0]]) == (0.5, 0.0, 1.0)
    # runs x tasks pooled: 6 values, one cut at each end -> mean of 2, 3, 4, 5; rliable's
    # aggregate_iqm of the (runs x tasks) matrix is the same number
    iqm, low, high = iqm_with_ci([[1, 2, 3], [4, 5, 100]])
    assert iqm == pytest.approx(3.5)
    assert iqm == pytest.approx(rliable_metrics.aggregate_iqm(np.array([[1, 4], [2, 5], [3, 100]])))
    assert 1.0 <= low < iqm < high <= 100.0
    # the bootstrap's vectorised IQM is rliable's on every resample shape
    draws = np.random.default_rng(3).random((7, 9))
    assert iqm_statistic(draws[:, :4], draws[:, 4:]) == pytest.approx(
        [rliable_metrics.aggregate_iqm(row) for row in draws]
    )
    with pytest.raises(ValueError, match="no values"):
        iqm_with_ci([[1.0], []])


def test_stratified_bootstrap_resamples_within_tasks() -> None:
    # a constant, and strata of one value each, do not vary
    assert iqm_with_ci([[3.0] * 7]) == (3.0, 3.0, 3.0)
    assert iqm_with_ci([[0.25], [0.75]]) == (0.5, 0.5, 0.5)
    # two tasks, all 0 on one and all 1 on the other: every stratified resample keeps ten
    # of each, so the pooled mean and IQM are exactly 0.5 (resampling the 20 pooled
    # values instead would give 0.3-0.7)
    strata = [np.zeros(10), np.ones(10)]
    assert iqm_with_ci(strata) == (0.5, 0.5, 0.5)
    low, high = stratified_bootstrap_ci(
        strata, lambda *s, axis=-1: np.mean(np.concatenate(s, axis), axis)
    )
    assert (low, high) == (0.5, 0.5)
    # seeded: the same seed gives the same interval, another seed another one
    values = np.random.default_rng(1).normal(size=400)
    mean = lambda *s, axis=-1: np.mean(s[0], axis=axis)  # noqa: E731
    interval = stratified_bootstrap_ci([values], mean, 4000, seed=2)
    assert stratified_bootstrap_ci([values], mean, 4000, seed=2) == interval
    assert stratified_bootstrap_ci([values], mean, 4000, seed=3) != interval
    # the mean's 95 % interval is about +- 1.96 sigma / sqrt(n) = +- 0.098 around it
    assert interval[0] < values.mean() < interval[1]
    assert (interval[1] - interval[0]) / 2 == pytest.approx(1.96 * values.std() / 20, rel=0.1)
    with pytest.raises(ValueError, match="confidence"):
        stratified_bootstrap_ci([values], mean, confidence=95)


def test_iqm_interval_covers_a_known_distribution() -> None:
    """The 95 % interval of the IQM of 30 standard normal draws holds its true value (0,
    by symmetry) in about 95 % of 200 samples (percentile bootstrap: slightly fewer)."""
    rng = np.random.default_rng(7)
    covered = 0
    for seed in range(200):
        _, low, high = iqm_with_ci([rng.normal(size=30)], n_resamples=1000, seed=seed)
        covered += low <= 0.0 <= high
    assert 0.88 <= covered / 200 <= 0.99


def test_performance_profile_of_a_small_example() -> None:
    # 4 runs over two tasks: 1 mm, 1 cm, 10 cm on one, 2 cm on the other
    profile = performance_profile([[0.001, 0.01, 0.1], [0.02]], taus=[0.005, 0.01, 0.05, 0.5])
    assert profile["fraction"] == [0.25, 0.25, 0.75, 1.0]  # "below": 1 cm is not < 1 cm
    assert profile["ci_low"][-1] == profile["ci_high"][-1] == 1.0  # every resample
    for low, value, high in zip(
        *(profile[k] for k in ("ci_low", "fraction", "ci_high")), strict=True
    ):
        assert low <= value <= high
    # the one-run task is fixed: at 5 cm the fraction is 1/4 + (runs of 3 below) / 4
    assert profile["ci_low"][2] >= 0.25 and profile["ci_high"][2] <= 1.0


def test_probability_of_improvement_certain_even_and_never() -> None:
    assert probability_of_improvement([[1, 2]], [[3, 4]]) == (1.0, 1.0, 1.0)
    assert probability_of_improvement([[3, 4]], [[1, 2]]) == (0.0, 0.0, 0.0)
    assert probability_of_improvement([[1, 2]], [[1, 2]])[0] == 0.5
    assert probability_of_improvement([[5.0]], [[5.0]]) == (0.5, 0.5, 0.5)
    # per task 3 of 4 pairs and a tie: averaged over tasks
    assert probability_of_improvement([[1, 3], [5]], [[2, 4], [5]])[0] == pytest.approx(0.625)
    x, y = np.random.default_rng(4).random((2, 6))
    p, low, high = probability_of_improvement([x], [y])
    assert p == pytest.approx(_pairs_lower(x, y))  # rliable's Mann-Whitney U / (n m)
    assert low <= p <= high
    with pytest.raises(ValueError, match="same tasks"):
        probability_of_improvement([[1.0], [2.0]], [[1.0]])


def _pairs_lower(x: np.ndarray, y: np.ndarray) -> float:
    """P(x < y) counted pair by pair (ties a half): the definition."""
    return float(np.mean([(a < b) + 0.5 * (a == b) for a in x for b in y]))


def test_koopman_training_samples_from_metadata() -> None:
    assert koopman_training_samples({"dataset": {"samples": 60_000, "n_train": 3}}) == 60_000
    assert koopman_training_samples({"dataset": {"n_train": 30}}) == 60_000
    protocol = {"n_train": 4, "duration_s": 5.0}
    assert koopman_training_samples({"dataset": {"protocol": protocol}}) == 2_000
    assert koopman_training_samples({}) is None


def _record(final_error_m: float) -> EpisodeRecord:
    return EpisodeRecord(
        seed=0,
        final_error_m=final_error_m,
        final_point_errors_m=[final_error_m],
        final_point_abs_xyz_m=[[final_error_m, 0.0, 0.0]],
        error_at_0p5s_m=final_error_m,
        time_to_1cm_s=None,
        success=False,
        episode_return=-1.0,
        steps=1,
        diverged=False,
        control_ms_median=1.0,
        control_ms_p95=1.0,
        errors_m=[final_error_m],
        final_achieved_m=[[0.0, 0.0, 0.0]],
        desired_m=[[0.0, 0.0, 0.0]],
    )


def test_equal_sample_comparison_takes_the_nearest_learning_curve_point() -> None:
    def curve(errors: list[float]) -> list[dict[str, float]]:
        return [{"env_steps": 20_000 * (k + 1), "final_error_m": e} for k, e in enumerate(errors)]

    runs = [
        AgentRun("koopman-mpc", "C", "paper", [_record(0.05)], training_samples=60_000),
        AgentRun("koopman-mpc-strain", "C", "strain", [_record(0.001)], training_samples=19_980),
        AgentRun("ppo", "C", "seed_0", [_record(0.1)], learning_curve=curve([0.4, 0.3, 0.2])),
        AgentRun("ppo", "C", "seed_1", [_record(0.1)], learning_curve=curve([0.5, 0.1, 0.4])),
        AgentRun("zero", "C", "zero", [_record(0.5)], training_samples=0),
    ]
    paper, strain = equal_sample_comparison(runs)
    assert paper["koopman_agent"] == "koopman-mpc" and paper["samples"] == 60_000
    assert paper["rl_agent"] == "ppo"
    assert paper["rl_env_steps"] == [60_000] and paper["rl_runs"] == 2
    assert paper["rl_final_error_m"] == pytest.approx(0.3)  # (0.2 + 0.4) / 2
    assert paper["koopman_final_error_m"] == pytest.approx(0.05)
    assert strain["rl_env_steps"] == [20_000]
    assert strain["rl_final_error_m"] == pytest.approx(0.45)
    assert equal_sample_comparison(runs[:2]) == []  # no PPO runs: nothing to compare


def test_board_statistics_compare_the_families_best_rows() -> None:
    """Koopman rows over identification seeds, an RL row over training seeds, a single
    run of the zero action: aggregates over tasks, profiles, pairs and small samples."""
    from agents.experiments.report import format_markdown
    from agents.experiments.statistics import aggregate

    def runs_of(agent: str, kind: str, errors: dict[str, list[float]]) -> list[AgentRun]:
        return [
            AgentRun(agent, task, f"s{i}", [_record(e)], training_samples_kind=kind)
            for task, values in errors.items()
            for i, e in enumerate(values)
        ]

    ident, steps = "identification samples", "env steps"
    runs = [
        *runs_of("koopman-mpc", ident, {"C": [0.05, 0.06, 0.07], "U": [0.2, 0.3, 0.4]}),
        *runs_of("koopman-mpc-strain", ident, {"C": [0.001, 0.002, 0.003], "U": [0.01] * 3}),
        *runs_of("ppo", steps, {"C": [0.01, 0.02, 0.03, 0.04, 0.05], "U": [0.5] * 5}),
        *runs_of("zero", "none", {"C": [0.4], "U": [0.5]}),
    ]
    rows = [
        aggregate([r for r in runs if r.task == t and r.agent == a], 200)
        for t in ("C", "U")
        for a in ("koopman-mpc", "koopman-mpc-strain", "ppo", "zero")
    ]
    stats = board_statistics(runs, rows, n_bootstrap=200)
    overall = {e["agent"]: e for e in stats["aggregate"]}
    strain = overall["koopman-mpc-strain"]
    assert strain["tasks"] == ["C", "U"] and strain["runs_per_task"] == {"C": 3, "U": 3}
    assert strain["final_error_m_iqm"] == pytest.approx(np.mean([0.002, 0.003, 0.01, 0.01]))
    assert overall["zero"]["final_error_m_ci_low"] == overall["zero"]["final_error_m_ci_high"]
    profile = stats["performance_profiles"]["agents"]["koopman-mpc-strain"]["fraction"]
    taus = np.array(stats["performance_profiles"]["tau_m"])
    assert profile[int(np.argmin(abs(taus - 0.02)))] == 1.0  # every run below 2 cm
    assert profile[0] == 0.0  # none below 10 um
    pairs = {
        (e["task"], e["x_agent"], e["y_agent"]): e for e in stats["probability_of_improvement"]
    }
    # the best of each registered family: strain (koopman), PPO (rl), zero (baseline)
    assert set(pairs) == {
        (t, x, y)
        for t in ("C", "U", "all")
        for x, y in [("koopman-mpc-strain", "ppo"), ("koopman-mpc-strain", "zero"), ("ppo", "zero")]
    }
    assert pairs["U", "koopman-mpc-strain", "ppo"]["probability"] == 1.0  # 1 cm vs 50 cm
    # C: each of strain's 3 runs (1-3 mm) beats each of PPO's 5 (1-5 cm)
    assert pairs["C", "koopman-mpc-strain", "ppo"]["probability"] == 1.0
    assert pairs["U", "ppo", "zero"]["probability"] == 0.5  # 50 cm each
    every = pairs["all", "koopman-mpc-strain", "ppo"]
    assert every["tasks"] == ["C", "U"] and (every["x_runs"], every["y_runs"]) == (6, 10)
    assert {(s["agent"], s["task"]) for s in stats["small_samples"]} == {
        (a, t) for a in ("koopman-mpc", "koopman-mpc-strain", "zero") for t in ("C", "U")
    }
    document = {
        "config": {"env_kwargs": {}, "tasks": ["C", "U"], "seeds": [0], "koopman_model": None,
                   "random_seed": 0},
        "budget": {"rl_env_steps_per_run": {}, "rl_runs_per_task": {},
                   "koopman_identification_samples": []},
        "commit": "abc", "created_utc": "now", "rows": rows, "statistics": stats,
    }  # fmt: skip
    markdown = format_markdown(document)
    assert "## Interval estimates over runs and tasks (rliable)" in markdown
    assert "Rows with fewer than 5 runs: koopman-mpc on C (3)" in markdown
    assert "| all | koopman-mpc-strain (koopman, 6 runs) | ppo (rl, 10 runs) | 1.00" in markdown


def test_learning_curve_plateau_compares_the_last_tenth_with_70_to_80_percent() -> None:
    from agents.experiments.report import _plateau

    def curve(errors: list[float], every: int = 10_000) -> list[dict[str, float]]:
        return [{"env_steps": every * (k + 1), "final_error_m": e} for k, e in enumerate(errors)]

    flat = [0.5] * 6 + [0.02, 0.03, 0.02, 0.02]  # 70-80 %: 0.03; last tenth: 0.02
    falling = [0.5] * 6 + [0.10, 0.09, 0.05, 0.04]  # 0.09 -> 0.04
    runs = [
        AgentRun("koopman-mpc-strain", "C", "strain", [_record(0.001)], training_samples=20_000),
        AgentRun("ppo", "C", "seed_0", [_record(0.02)], learning_curve=curve(flat)),
        AgentRun("ppo", "C", "seed_1", [_record(0.04)], learning_curve=curve(falling)),
        # a shorter run is judged on its own budget: 70-80 % of 50k is 40k, the end 50k
        AgentRun("sac", "C", "seed_0", [_record(0.1)], learning_curve=curve([1, 1, 1, 0.2, 0.1])),
        AgentRun("sac", "S", "seed_0", [_record(0.1)], learning_curve=curve([0.3])),
    ]
    ppo, sac = learning_curve_plateau(runs)
    assert (ppo["task"], ppo["rl_agent"], ppo["runs"]) == ("C", "ppo", 2)
    assert ppo["env_steps"] == [100_000]
    assert ppo["earlier_median_m"] == pytest.approx(0.06)  # median of 0.03 and 0.09
    assert ppo["late_median_m"] == pytest.approx(0.03)  # median of 0.02 and 0.04
    assert ppo["change_m_min"] == pytest.approx(-0.05)
    assert ppo["change_m_max"] == pytest.approx(-0.01)
    assert ppo["still_improving"] == 2  # 0.02 < 0.9 x 0.03 and 0.04 < 0.9 x 0.09
    assert sac["env_steps"] == [50_000] and sac["late_median_m"] == pytest.approx(0.1)
    assert sac["earlier_median_m"] == pytest.approx(0.2) and sac["still_improving"] == 1
    # S's single evaluation lies in neither stretch: no entry rather than a made-up one
    table = _plateau([ppo, sac])
    assert "| C | ppo | 100.0k | 6.00 | 3.00 | -5.00 to -1.00 | 2 of 2 |" in table
    assert table[1] == "## Have the learning curves flattened?"
    assert _plateau([]) == []


def test_random_action_agent_is_seeded_and_batched() -> None:
    obs = {"observation": np.zeros((3, 118), np.float32)}
    first, _ = RandomActionAgent(seed=4).predict(obs)
    second, _ = RandomActionAgent(seed=4).predict(obs)
    assert first.shape == (3, 10) and np.all(np.abs(first) <= 1.0)
    np.testing.assert_array_equal(first, second)


# -- end to end ----------------------------------------------------------------------------


@pytest.fixture
def koopman_path(arm_model: KoopmanModel, tmp_path: Path) -> Path:
    """The synthetic arm-like model of conftest.py, with the paper's dataset size."""
    arm_model.metadata["dataset"] = {"n_train": 30, "samples": 60_000}
    path = tmp_path / "koopman.npz"
    arm_model.save(path)
    return path


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return train_ppo(
        "C",
        64,
        0,
        1,
        tmp_path_factory.mktemp("ppo") / "C" / "seed_0",
        hyperparams=TINY,
        env_kwargs=ENV_KWARGS,
        progress_bar=False,
        eval_freq=32,
    )


def test_run_leaderboard_writes_tables_and_figures(
    tmp_path: Path, koopman_path: Path, ppo_run: Path
) -> None:
    out = tmp_path / "board"
    document = run_leaderboard(
        out,
        [
            *default_choices([koopman_path]),  # koopman-mpc (+ adaptive), zero, random
            AgentChoice("ppo", ppo_run.parent.parent),  # <folder>/C/seed_0: no tip run
        ],
        tasks=("tip", "C"),
        seeds=(0,),
        env_kwargs=ENV_KWARGS,
        n_bootstrap=200,
        robustness=GRID_JSON,
    )
    pairs = [(row["task"], row["agent"]) for row in document["rows"]]
    assert pairs == [
        ("tip", "koopman-mpc"),
        ("tip", "koopman-mpc-adaptive"),
        ("tip", "zero"),
        ("tip", "random"),
        ("C", "koopman-mpc"),
        ("C", "koopman-mpc-adaptive"),
        ("C", "ppo"),
        ("C", "zero"),
        ("C", "random"),
    ]
    rows = {(row["task"], row["agent"]): row for row in document["rows"]}
    for row in rows.values():
        assert set(ROW_FIELDS) <= set(row)
        assert (
            row["final_error_m_ci_low"] <= row["final_error_m_iqm"] <= row["final_error_m_ci_high"]
        )
        assert 0.0 <= row["success_rate"] <= 1.0
    # the zero action leaves the arm straight: tip error is the distance to the tip target
    tip_distance = float(np.linalg.norm(np.array([0.1, 0.2, 0.3]) - [0.0, 0.0, 1.0]))
    assert rows["tip", "zero"]["final_error_m"] == pytest.approx(tip_distance, abs=1e-6)
    assert rows["C", "koopman-mpc"]["training_samples"] == 60_000
    assert rows["C", "ppo"]["training_samples"] == 64
    assert rows["C", "ppo"]["training_wall_clock_s"] > 0
    assert rows["C", "zero"]["training_samples"] == 0

    saved = json.loads((out / "leaderboard.json").read_text())
    assert saved["format"] == "softarm-leaderboard"
    assert saved["generated_by"] == GENERATED_HEADER
    assert saved["config"]["env_kwargs"] == ENV_KWARGS and saved["commit"]
    assert saved["rows"] == json.loads(json.dumps(document["rows"]))
    assert saved["plateau"] == []  # evaluations at 32 and 64 steps: none at 70-80 %
    with open(out / "leaderboard.csv", newline="") as handle:
        table = list(csv.DictReader(handle))
    assert tuple(table[0]) == ROW_FIELDS and len(table) == 9
    assert float(table[2]["final_error_m"]) == pytest.approx(rows["tip", "zero"]["final_error_m"])
    markdown = (out / "leaderboard.md").read_text()
    assert GENERATED_HEADER in markdown.splitlines()[0]
    assert "| C | ppo |" in markdown and "60.0k" in markdown
    # C: the Koopman model's 60k samples (fixed and adaptive) vs PPO's curve
    fixed, adaptive = saved["equal_samples"]
    assert [fixed["koopman_agent"], adaptive["koopman_agent"]] == [
        "koopman-mpc",
        "koopman-mpc-adaptive",
    ]
    for equal in (fixed, adaptive):
        assert equal["task"] == "C" and equal["rl_env_steps"] == [64]
    assert "## At equal sample counts" in markdown and "| C | koopman-mpc | 60.0k |" in markdown
    stats = saved["statistics"]
    assert stats["method"]["seed"] == 0 and stats["method"]["n_bootstrap"] == 200
    assert {e["agent"] for e in stats["aggregate"]} == {a for _, a in pairs}
    assert any(
        e["task"] == "C" and e["y_agent"] == "ppo" for e in stats["probability_of_improvement"]
    )
    assert "Rows with fewer than 5 runs" in markdown
    for name in FIGURES:
        assert (out / name).read_bytes().startswith(PNG_MAGIC), name
    page = (out / "leaderboard.html").read_text()  # the page: every row, every figure
    board, grid = page.split('<table class="board grid" id="grid"')
    grid_lines = {  # one per agent, run and task group of the committed grid
        (entry["agent"], entry["run"], entry["group"])
        for entry in summary_table(json.loads(GRID_JSON.read_text()))
    }
    assert len(grid_lines) >= 30
    assert board.count('<tbody class="entry"') == 9
    assert grid.count('<tbody class="entry"') == len(grid_lines)
    assert all(f'<img src="{name}"' in page for name in FIGURES)
    assert not list(out.glob(".*.tmp"))  # atomic writes leave no temporaries


def test_leaderboard_cli_trains_missing_runs_then_ranks(
    tmp_path: Path, koopman_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    hyperparams = tmp_path / "tiny.yml"
    hyperparams.write_text(json.dumps({"default": TINY}))
    root, out = tmp_path / "runs", tmp_path / "board"
    argv = ["leaderboard", "--out", str(out), "--koopman-model", str(koopman_path)]
    argv += ["--rl-root", str(root), "--tasks", "U", "--episodes", "1", "--n-elements", "5"]
    argv += ["--max-steps", "10", "--timesteps", "32", "--rl-seeds", "2"]
    argv += ["--hyperparams", str(hyperparams), "--eval-freq", "32", "--no-progress"]
    assert main(argv) == 0
    assert "evaluations:" not in capsys.readouterr().err  # --no-progress: no bar at all
    assert sorted(p.name for p in (root / "ppo" / "U").iterdir()) == ["seed_0", "seed_1"]
    document = json.loads((out / "leaderboard.json").read_text())
    ppo = [row for row in document["rows"] if row["agent"] == "ppo"]
    assert len(ppo) == 1 and ppo[0]["runs"] == 2
    assert all((out / name).is_file() for name in FIGURES)
    # a third seed on other arms is refused before it trains: the row would mix them
    from agents.experiments.leaderboard import train_missing_runs

    with pytest.raises(
        ValueError, match=r"seed_0: trained with \w+ x 1 arms x 32 timesteps, .* x 2 arms"
    ):
        train_missing_runs(root, ["U"], 3, 32, 2, env_kwargs={"n_elements": 5},
                           hyperparams_path=hyperparams)  # fmt: skip
    assert not (root / "ppo" / "U" / "seed_2").exists()


def test_leaderboard_warns_when_ppo_was_trained_on_another_arm(
    tmp_path: Path, ppo_run: Path
) -> None:
    with pytest.warns(UserWarning, match=r"differ in \['n_elements'\]"):
        run_leaderboard(
            tmp_path,
            [AgentChoice("ppo", ppo_run)],
            tasks=("C",),
            env_kwargs={"n_elements": 10, "max_episode_steps": 3},
            plots=False,
        )


def test_leaderboard_rejects_a_ppo_run_of_another_task(
    tmp_path: Path, koopman_path: Path, ppo_run: Path
) -> None:
    with pytest.raises(ValueError, match="trained on task 'C'"):
        run_leaderboard(
            tmp_path, [AgentChoice("ppo", ppo_run)], tasks=("U",), env_kwargs=ENV_KWARGS
        )


def test_leaderboard_grid_on_ray_gives_the_in_process_tables(
    tmp_path: Path, koopman_path: Path, local_ray
) -> None:
    """Training (task x seed) and evaluation (per task) as Ray tasks: the same run
    folders' results and the same rows as the in-process grid."""
    from agents.experiments.leaderboard import train_missing_runs
    from soft_shape_envs.executors import RayExecutor

    options = {"hyperparams": TINY, "progress_bar": False, "eval_freq": 32}
    tasks = ("C",)
    executor = RayExecutor()
    try:
        trained = train_missing_runs(
            tmp_path / "ray_runs", tasks, 1, 64, 1, ENV_KWARGS, executor=executor, **options
        )
        assert [p.parent.name for p in trained] == ["C"]
        assert trained[0].parent.parent == tmp_path / "ray_runs" / "ppo"
        local = train_missing_runs(tmp_path / "runs", tasks, 1, 64, 1, ENV_KWARGS, **options)
        for ray_dir, local_dir in zip(sorted(trained), sorted(local), strict=True):
            ours = json.loads((ray_dir / "run.json").read_text())["final_evaluation"]
            theirs = json.loads((local_dir / "run.json").read_text())["final_evaluation"]
            assert ours["final_error_m"] == theirs["final_error_m"]  # seeded: the same run
        assert train_missing_runs(tmp_path / "ray_runs", tasks, 1, 64, 1, ENV_KWARGS) == []
        agents = default_choices([koopman_path], rl_root=tmp_path / "ray_runs")
        kwargs = {"tasks": tasks, "env_kwargs": ENV_KWARGS, "n_bootstrap": 50, "plots": False}
        on_ray = run_leaderboard(tmp_path / "b1", agents, executor=executor, **kwargs)
    finally:
        executor.shutdown()
    here = run_leaderboard(tmp_path / "b2", agents, **kwargs)

    def results(document: dict) -> list:
        return [
            (row["task"], row["agent"], row["final_error_m"], row["success_rate"])
            for row in document["rows"]
        ]

    assert results(on_ray) == results(here) and len(results(here)) == 5


def test_the_heldout_task_is_one_episode_on_each_of_the_20_heldout_targets(
    tmp_path: Path, koopman_path: Path
) -> None:
    document = run_leaderboard(
        tmp_path / "heldout",
        default_choices([koopman_path], adaptive=False),
        tasks=("heldout",),
        env_kwargs=ENV_KWARGS,
        n_bootstrap=50,
        plots=False,
    )
    rows = {row["agent"]: row for row in document["rows"]}
    assert set(rows) == {"koopman-mpc", "zero", "random"}
    for row in rows.values():
        assert row["task"] == "heldout" and row["episodes"] == 20 and row["runs"] == 1
        assert (
            row["final_error_m_ci_low"] <= row["final_error_m_iqm"] <= row["final_error_m_ci_high"]
        )
    [zero] = [run for run in document["runs"] if run["agent"] == "zero"]
    goals = {tuple(np.round(np.ravel(r["desired_m"]), 6)) for r in zero["episodes"]}
    assert len(goals) == 20  # every held-out target once


def test_the_leaderboard_ranks_sac_next_to_ppo_with_its_own_equal_sample_entry(
    tmp_path: Path, koopman_path: Path, ppo_run: Path
) -> None:
    from agents.rl.training import train_rl

    sac_tiny = {"learning_starts": 16, "batch_size": 16, "buffer_size": 1000}
    sac_tiny["policy_kwargs"] = {"net_arch": [16]}
    sac_run = train_rl(
        "sac", "C", 64, 0, 1, tmp_path / "sac" / "C" / "seed_0", hyperparams=sac_tiny,
        env_kwargs=ENV_KWARGS, progress_bar=False, eval_freq=32,
    )  # fmt: skip
    agents = [AgentChoice("koopman-mpc", koopman_path), AgentChoice("ppo", ppo_run)]
    agents += [AgentChoice("sac", sac_run), AgentChoice("zero"), AgentChoice("random")]
    (tmp_path / "board").mkdir()
    stale = tmp_path / "board" / "learning_curves_td3.png"  # from an earlier leaderboard
    stale.write_bytes(PNG_MAGIC)
    document = run_leaderboard(
        tmp_path / "board", agents, tasks=("C",), env_kwargs=ENV_KWARGS, n_bootstrap=50,
    )  # fmt: skip
    agents = [row["agent"] for row in document["rows"]]
    assert agents == ["koopman-mpc", "ppo", "sac", "zero", "random"]
    assert [e["rl_agent"] for e in document["equal_samples"]] == ["ppo", "sac"]
    assert document["budget"]["rl_env_steps_per_run"] == {"ppo": [64], "sac": [64]}
    markdown = (tmp_path / "board" / "leaderboard.md").read_text()
    assert "| C | sac |" in markdown and "SAC 64 env steps per run" in markdown
    assert "## RL configurations" in markdown and "| C | sac | `sac.yml` |" in markdown
    assert not stale.exists()  # no figure of an algorithm this leaderboard does not rank
    for algo in ("ppo", "sac"):  # one learning-curve figure per algorithm, too
        assert (tmp_path / "board" / f"learning_curves_{algo}.png").read_bytes()[:4] == PNG_MAGIC[
            :4
        ]
    with pytest.raises(ValueError, match="a sac run, listed as ppo"):
        run_leaderboard(tmp_path / "b", [AgentChoice("ppo", sac_run)], tasks=("C",),
                        env_kwargs=ENV_KWARGS, plots=False)  # fmt: skip
    # a second seed trained with other hyperparameters does not join the first's row
    other = train_rl(
        "sac", "C", 64, 1, 1, tmp_path / "sac" / "C" / "seed_1",
        hyperparams={**sac_tiny, "batch_size": 8}, env_kwargs=ENV_KWARGS, progress_bar=False,
        eval_freq=32,
    )  # fmt: skip
    with pytest.raises(ValueError, match="sac runs on C trained with different hyperparameters"):
        run_leaderboard(tmp_path / "c", [AgentChoice("sac", tmp_path / "sac")], tasks=("C",),
                        env_kwargs=ENV_KWARGS, plots=False)  # fmt: skip
    assert other.parent == sac_run.parent  # seeds 0 and 1 of one row
    # ... but ranks as a row of its own under a label: --agent sac@LABEL=DIR
    labelled = [AgentChoice.parse(f"sac@bs8={other}"), AgentChoice("sac", sac_run)]
    document = run_leaderboard(
        tmp_path / "labelled", labelled, tasks=("C",), env_kwargs=ENV_KWARGS, n_bootstrap=50
    )
    rows = [(r["agent"], r["family"], r["runs"]) for r in document["rows"]]
    assert rows == [("sac", "rl", 1), ("sac@bs8", "rl", 1)]  # after its agent's own row
    assert [r["source"] for r in document["runs"] if r["agent"] == "sac@bs8"] == [str(other)]
    assert "| C | sac@bs8 |" in (tmp_path / "labelled" / "leaderboard.md").read_text()
    with pytest.raises(ValueError, match="label after '@' must be letters"):
        AgentChoice.parse(f"sac@={other}")
    # below an --rl-root, a NAME@LABEL/ folder is a row of its own by default
    shutil.copytree(other, tmp_path / "rl" / "sac@bs8" / "C" / "seed_1")
    shutil.copytree(sac_run, tmp_path / "rl" / "sac" / "C" / "seed_0")
    chosen = [c.name for c in default_choices(rl_root=tmp_path / "rl") if c.source is not None]
    assert chosen[chosen.index("sac") :][:2] == ["sac", "sac@bs8"]  # right after its agent
    assert find_runs(tmp_path / "rl", "sac@bs8", "C") == [
        tmp_path / "rl" / "sac@bs8" / "C" / "seed_1"
    ]
    # ... nor does one with the same values on another number of arms, and an unfinished
    # run is refused: both from run.json, before anything is evaluated
    for name, edit, message in [
        ("arms", {"config": {"n_envs": 2}}, "different hyperparameters, arms or budgets"),
        ("budget", {"budget": {"timesteps": 128}}, r"x 1 arms x 128 timesteps: .*budget"),
        ("running", {"status": "running"}, "is 'running', not complete"),
    ]:
        copy = tmp_path / name / "C" / "seed_1"  # beside a copy of seed 0
        shutil.copytree(sac_run, tmp_path / name / "C" / "seed_0")
        shutil.copytree(sac_run, copy)
        record = json.loads((copy / "run.json").read_text())
        record["config"].update(edit.get("config", {}))
        record.update({k: v for k, v in edit.items() if k != "config"})
        (copy / "run.json").write_text(json.dumps(record))
        with pytest.raises(ValueError, match=message):
            run_leaderboard(tmp_path / name / "board", [AgentChoice("sac", tmp_path / name)],
                            tasks=("C",), env_kwargs=ENV_KWARGS, plots=False)  # fmt: skip
        assert not (tmp_path / name / "board").exists()


def test_the_configuration_table_names_every_file_a_rows_seeds_were_read_from() -> None:
    from agents.experiments.report import _configurations

    values = {"n_steps": 512, "gamma": 0.95}
    runs = [
        {
            "task": "U",
            "agent": "ppo",
            "hyperparams": values,
            "hyperparams_file": "ppo_native8.yml",
            "n_envs": 8,
        },
        {
            "task": "U",
            "agent": "ppo",
            "hyperparams": dict(values),
            "hyperparams_file": "mine.yml",
            "n_envs": 8,
        },
        {"task": "U", "agent": "zero", "hyperparams": None},
    ]
    [row] = [line for line in _configurations(runs) if line.startswith("| U |")]
    assert row.startswith("| U | ppo | `mine.yml`, `ppo_native8.yml` | `")
    assert row.endswith("| 8 | 2 |")


def test_the_standing_section_compares_the_best_rl_and_koopman_rows_in_numbers() -> None:
    from agents.experiments.report import _standing

    def row(agent: str, error_m: float, samples: int, kind: str, runs: int = 1) -> dict:
        return {
            "task": "C", "agent": agent, "runs": runs, "final_error_m_iqm": error_m,
            "training_samples": samples, "training_samples_kind": kind,
        }  # fmt: skip

    document = {
        "rows": [
            row("koopman-mpc", 0.097, 60_000, "identification samples"),
            row("koopman-mpc-strain", 0.0002, 20_000, "identification samples"),
            row("ppo", 0.0053, 1_000_000, "env steps", runs=5),
            row("sac", 0.018, 300_000, "env steps"),
            row("zero", 0.46, 0, "none"),
        ],
        "equal_samples": [
            {
                "task": "C",
                "koopman_agent": "koopman-mpc-strain",
                "rl_agent": "ppo",
                "samples": 20_000,
                "rl_final_error_m_iqm": 0.3518,
                "rl_env_steps": [19_968],
            },
        ],
    }
    [sentence] = [line for line in _standing(document) if line.startswith("- **C**")]
    assert "ppo (5 seeds), ends at 0.53 cm after 1.00M env steps, below 2 cm" in sentence
    assert "koopman-mpc-strain, ends at 0.02 cm from 20.0k" in sentence
    assert "26.5x Koopman-MPC's, with 50x the samples" in sentence
    assert "20.0k samples, ppo was at 35.18 cm (its evaluation nearest to them: 20.0k" in sentence
    # no ratio is invented from a missing sample count or a zero error
    document["rows"][2]["training_samples"] = None
    [sentence] = [line for line in _standing(document) if line.startswith("- **C**")]
    assert "after n/a env steps" in sentence and "26.5x Koopman-MPC's." in sentence
    document["rows"][1]["final_error_m_iqm"] = 0.0
    [sentence] = [line for line in _standing(document) if line.startswith("- **C**")]
    assert "ends at 0 cm from 20.0k identification samples." in sentence
    assert "Koopman-MPC's" not in sentence
    # a task without both kinds of agent has no sentence
    document["rows"] = [r for r in document["rows"] if r["agent"] != "ppo" and r["agent"] != "sac"]
    assert _standing(document) == []


def test_the_median_learning_curve_covers_the_steps_every_seed_reached() -> None:
    from types import SimpleNamespace

    from agents.experiments.report import _median_curve

    def run(points: dict[int, float]) -> SimpleNamespace:
        curve = [{"env_steps": s, "final_error_m": e} for s, e in points.items()]
        return SimpleNamespace(learning_curve=curve)

    seeds = [run({10: 0.5, 20: 0.1, 30: 0.02}), run({10: 0.3, 20: 0.2}), run({10: 0.1, 20: 0.4})]
    steps, errors_cm = _median_curve(seeds)
    assert steps == [10, 20] and errors_cm == pytest.approx([30.0, 20.0])
    # a resumed seed evaluates at shifted steps: it is interpolated, the median kept
    shifted = [run({10: 0.5, 20: 0.1}), run({5: 0.4, 15: 0.2, 25: 0.0})]
    steps, errors_cm = _median_curve(shifted)
    assert steps == [10, 15, 20] and errors_cm == pytest.approx([40.0, 25.0, 10.0])
    assert _median_curve([run({10: 0.5, 20: 0.1}), run({30: 0.2, 40: 0.1})]) == ([], [])


def test_the_held_out_task_and_its_robustness_cells_load_the_goal_tasks_runs(
    tmp_path: Path,
) -> None:
    from agents.rl.run import rl_run_dirs
    from soft_shape_envs.tasks import training_task

    assert [training_task(t) for t in ("heldout", "heldout-E x0.7", "C", "random")] == [
        "random", "random", "C", "random",
    ]  # fmt: skip
    for task, seed in (("random", 1), ("random", 0), ("C", 0)):
        (tmp_path / "sac" / task / f"seed_{seed}").mkdir(parents=True)
        (tmp_path / "sac" / task / f"seed_{seed}" / "model.zip").write_bytes(b"")
    (tmp_path / "sac" / "C" / "seed_1").mkdir()  # no model: not a run yet
    found = rl_run_dirs(tmp_path, ["sac", "td3"], ["heldout", "C"])
    assert [p.name for p in found["sac"]["heldout"]] == ["seed_0", "seed_1"]
    assert [p.parent.name for p in found["sac"]["heldout"]] == ["random", "random"]
    assert [p.name for p in found["sac"]["C"]] == ["seed_0"]
    assert found["td3"] == {"heldout": [], "C": []}

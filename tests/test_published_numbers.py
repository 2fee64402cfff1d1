"""The numbers the docs publish (from results/), as regressions.

The letters' residuals are fast (closed-form statics). The reproduction's headline
numbers rerun ``softarm reproduce`` without its timing (about 7 min on 2 cores from
scratch; set ``SOFTARM_DATA_DIR`` to a folder holding ``step_a40`` and the strain
datasets to reuse them) and are ``slow``: ``make test-slow``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from soft_shape_envs.config import RodConfig
from soft_shape_envs.shapes import generate_letters

ROOT = Path(__file__).resolve().parents[1]
PUBLISHED = json.loads((ROOT / "results" / "reproduce.json").read_text())

LETTER_RESIDUALS_CM = {"C": 0.54, "S": 2.90, "U": 1.04}
"""Environments page, "The letters": residual to the ideal letter at 600 N*m/m (tracking points)."""


def test_letter_references_fit_their_letters_as_published() -> None:
    document = generate_letters(RodConfig(), 600.0, n_starts=8)
    for letter, residual_cm in LETTER_RESIDUALS_CM.items():
        entry = document["letters"][letter]
        assert entry["mean_residual_tracking_points_m"] * 100 == pytest.approx(
            residual_cm, abs=0.005
        )
        assert max(map(abs, entry["torque_densities_n_m_per_m"])) <= 600.0


@pytest.fixture(scope="module")
def reproduction(tmp_path_factory: pytest.TempPathFactory) -> dict:
    from agents.experiments.reproduce import reproduce

    root = tmp_path_factory.mktemp("reproduce")
    data_root = Path(os.environ.get("SOFTARM_DATA_DIR", root / "data"))
    return reproduce(root / "results", data_root / "step_a40", root / "koopman.npz", bench=False)


@pytest.mark.slow
def test_validation_numbers_are_the_published_ones(reproduction: dict) -> None:
    validation, published = reproduction["validation"], PUBLISHED["validation"]
    assert validation["min_mean_rmse_m"] == pytest.approx(1.65e-4, abs=0.005e-4)  # published
    assert validation["max_mean_rmse_m"] == pytest.approx(3.42e-3, abs=0.005e-3)
    for key in ("min_mean_rmse_m", "max_mean_rmse_m", "horizon_rmse_m"):
        assert validation[key] == pytest.approx(published[key], rel=1e-6), key


@pytest.mark.slow
@pytest.mark.parametrize(
    ("rows", "final_cm"),
    [
        ("tasks", {"C": 9.70, "S": 2.76, "U": 23.34, "tip [0.1, 0.2, 0.3]": 60.93}),
        ("strain_tasks", {"C": 0.017, "S": 0.003, "U": 0.011, "tip [0.1, 0.2, 0.3]": 16.23}),
        (
            "strain_adaptive_tasks",
            {"C": 0.013, "S": 0.025, "U": 0.005, "tip [0.1, 0.2, 0.3]": 0.460},
        ),
    ],
)
def test_letter_and_tip_errors_are_the_published_ones(
    reproduction: dict, rows: str, final_cm: dict[str, float]
) -> None:
    ours = {row["task"]: row for row in reproduction[rows]}
    published = {row["task"]: row for row in PUBLISHED[rows]}
    assert list(ours) == list(published)
    for task, value_cm in final_cm.items():
        decimals = 3 if value_cm < 1 else 2
        assert round(ours[task]["final_error_m"] * 100, decimals) == pytest.approx(value_cm)
    for task, row in ours.items():
        assert row["final_error_m"] == pytest.approx(
            published[task]["final_error_m"], rel=1e-3, abs=1e-6
        ), task


@pytest.mark.slow
def test_the_adaptive_strain_agent_holds_the_tip_target_as_published(reproduction: dict) -> None:
    """Koopman-MPC page, "Adaptive Koopman-MPC": below 1 cm from 2.21 s to 10 s."""
    hold = {row["agent"]: row for row in reproduction["tip_hold"]}
    adaptive = hold["koopman-mpc-strain-adaptive"]
    assert adaptive["time_to_1cm_s"] == pytest.approx(2.21)
    assert adaptive["max_error_after_1cm_m"] < 0.01
    assert round(adaptive["final_error_m"] * 100, 3) == pytest.approx(0.389)
    assert hold["koopman-mpc-strain"]["time_to_1cm_s"] is None  # the fixed model never holds it

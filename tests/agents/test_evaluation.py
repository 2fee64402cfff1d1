"""The evaluator's figures: time_to_threshold's semantics and summarise."""

from __future__ import annotations

import pytest

from agents.evaluation import summarise, time_to_threshold


@pytest.mark.parametrize(
    ("errors", "expected_s"),
    [
        ([0.005, 0.004, 0.003], 0.0),  # below from the start
        ([0.05, 0.02, 0.009, 0.008], 0.2),  # the first sample of the final run below
        ([0.05, 0.009, 0.02, 0.008, 0.007], 0.3),  # a dip that does not last does not count
        ([0.05, 0.01, 0.009], 0.2),  # the threshold itself is not below it
        ([0.05, 0.009, 0.02], None),  # above at the end: never settled
        ([0.05], None),
    ],
)
def test_time_to_threshold_is_when_the_error_stays_below(
    errors: list[float], expected_s: float | None
) -> None:
    result = time_to_threshold(errors, dt_s=0.1, threshold_m=0.01)
    if expected_s is None:
        assert result is None
    else:
        assert result == pytest.approx(expected_s)


def test_summarise_of_nothing_raises() -> None:
    with pytest.raises(ValueError, match="no episode records"):
        summarise([])

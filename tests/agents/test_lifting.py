"""Observables: feature order, trajectory alignment, exact shifts, configs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agents.koopman.edmd import KoopmanModel
from agents.koopman.lifting import (
    ConcatObservable,
    DelayLift,
    FeatureObservable,
    Observable,
    observable_from_config,
    register_feature_function,
)
from agents.koopman.lifts import LIFTS, Lift, Output, OutputLayout, register_lift, register_output


def _trajectory(n_steps: int = 7, n_y: int = 18, n_u: int = 10) -> tuple[np.ndarray, np.ndarray]:
    outputs = np.arange((n_steps + 1) * n_y, dtype=float).reshape(n_steps + 1, n_y)
    inputs = -np.arange(n_steps * n_u, dtype=float).reshape(n_steps, n_u) - 1.0
    return outputs, inputs


def test_paper_lift_has_47_features_in_paper_order() -> None:
    lift = DelayLift()
    assert lift.n_features == 47
    names = lift.names
    assert names[0] == "y[k][0]" and names[17] == "y[k][17]"
    assert names[18] == "y[k-1][0]" and names[35] == "y[k-1][17]"
    assert names[36] == "u[k-1][0]" and names[45] == "u[k-1][9]"
    assert names[46] == "1"
    assert lift.output_indices == tuple(range(18))
    assert sum(s is None for s in lift.shifts) == 18


def test_lift_trajectory_aligns_rows_with_inputs() -> None:
    outputs, inputs = _trajectory()
    z = DelayLift().lift_trajectory(outputs, inputs)
    assert z.shape == (7, 47)  # samples k = 1..7
    for r in range(z.shape[0]):
        k = r + 1
        np.testing.assert_array_equal(z[r, :18], outputs[k])
        np.testing.assert_array_equal(z[r, 18:36], outputs[k - 1])
        np.testing.assert_array_equal(z[r, 36:46], inputs[k - 1])
        assert z[r, 46] == 1.0


def test_longer_delays_order_newest_first() -> None:
    outputs, inputs = _trajectory(n_steps=9, n_y=2, n_u=1)
    lift = DelayLift(n_outputs=2, n_inputs=1, delays=2, input_delays=3, constant=False)
    assert lift.first_index == 3
    z = lift.lift_trajectory(outputs, inputs)
    assert z.shape == (7, 2 * 3 + 3)
    expected = np.concatenate([outputs[3], outputs[2], outputs[1], inputs[2], inputs[1], inputs[0]])
    np.testing.assert_array_equal(z[0], expected)


@pytest.mark.parametrize(
    ("delays", "input_delays", "constant"),
    [(1, 1, True), (0, 0, True), (2, 1, False), (1, 3, True), (3, 0, True)],
)
def test_declared_shifts_hold_exactly_on_lifted_data(
    delays: int, input_delays: int, constant: bool
) -> None:
    rng = np.random.default_rng(0)
    outputs, inputs = rng.normal(size=(12, 4)), rng.normal(size=(11, 3))
    lift = DelayLift(4, 3, delays=delays, input_delays=input_delays, constant=constant)
    z = lift.lift_trajectory(outputs, inputs)
    u = inputs[lift.first_index :]
    assert z.shape == (12 - lift.first_index, 4 * (delays + 1) + 3 * input_delays + constant)
    for i, shift in enumerate(lift.shifts):
        if shift is None:
            continue
        source = z[:-1, shift.source] if shift.kind == "state" else u[:, shift.source]
        np.testing.assert_array_equal(z[1:, i], source)


def test_window_lift_matches_trajectory_lift() -> None:
    outputs, inputs = _trajectory()
    lift = DelayLift()
    z = lift.lift_trajectory(outputs, inputs)
    window = lift.lift(outputs[None, 3:5], inputs[None, 3:4])
    np.testing.assert_array_equal(window[0], z[3])


def test_bad_shapes_and_values_raise() -> None:
    outputs, inputs = _trajectory()
    lift = DelayLift()
    with pytest.raises(ValueError, match="inputs must be"):
        lift.lift_trajectory(outputs, inputs[:-1])
    with pytest.raises(ValueError, match="outputs must be"):
        lift.lift_trajectory(outputs[:, :17], inputs)
    with pytest.raises(ValueError, match="delays"):
        DelayLift(delays=-1)


def _frame_angles(orientations: np.ndarray) -> np.ndarray:
    return orientations[:, :, 0, 1]  # (N, 6)


def test_feature_observable_plugs_in_with_offsets_and_config() -> None:
    register_feature_function("test_frame_angles", _frame_angles)
    rng = np.random.default_rng(1)
    outputs, inputs = rng.normal(size=(9, 18)), rng.normal(size=(8, 10))
    orientations = rng.normal(size=(9, 6, 3, 3))
    lift = ConcatObservable(
        [DelayLift(), FeatureObservable("test_frame_angles", n_features=6, source="orientations")]
    )
    assert lift.n_features == 53
    assert lift.extra_sources == ("orientations",)
    assert lift.output_indices == tuple(range(18))
    z = lift.lift_trajectory(outputs, inputs, {"orientations": orientations})
    np.testing.assert_array_equal(z[:, 47:], orientations[1:, :, 0, 1])
    assert lift.shifts[46] is not None and lift.shifts[46].source == 46
    assert all(s is None for s in lift.shifts[47:])

    rebuilt = observable_from_config(lift.to_config())
    assert isinstance(rebuilt, Observable)
    np.testing.assert_array_equal(
        rebuilt.lift_trajectory(outputs, inputs, {"orientations": orientations}), z
    )
    with pytest.raises(ValueError, match="orientations"):
        lift.lift_trajectory(outputs, inputs)


def test_unregistered_feature_function_cannot_be_saved() -> None:
    lift = FeatureObservable(lambda x: x[:, :, 0, 0], n_features=6, name="anonymous_feature")
    with pytest.raises(ValueError, match="not registered"):
        lift.to_config()


def test_delay_config_round_trip() -> None:
    lift = DelayLift(delays=2, input_delays=1, constant=False)
    rebuilt = observable_from_config(lift.to_config())
    assert rebuilt.names == lift.names and rebuilt.shifts == lift.shifts
    with pytest.raises(ValueError, match="unknown observable"):
        observable_from_config({"type": "rbf"})


# ------------------------------------------------------------- the lift registry


def _random_model(n_outputs: int, lift: str | None = None) -> KoopmanModel:
    rng = np.random.default_rng(0)
    data = [(rng.normal(size=(120, n_outputs)), rng.normal(size=(119, 10)))]
    model = KoopmanModel(DelayLift(n_outputs=n_outputs)).fit(data, max_torque_density=1000.0)
    if lift is not None:
        model.metadata["lift"] = lift
    return model


def test_output_layout_is_read_from_the_model_file_or_inferred_for_older_files(
    tmp_path: Path,
) -> None:
    strain = _random_model(33, "strain")
    strain.metadata["outputs"] = LIFTS["strain"].layout.to_metadata()
    strain.save(tmp_path / "strain.npz")
    layout = OutputLayout.of_model(KoopmanModel.load(tmp_path / "strain.npz"))
    assert layout.blocks == (("positions", 18), ("strains", 15))
    assert layout.rows("strains") == tuple(range(18, 33))
    # files from before the layout was recorded: by their lift, or 18 outputs = positions
    legacy = _random_model(33, "strain")
    assert OutputLayout.of_model(legacy).blocks == layout.blocks
    assert OutputLayout.of_model(_random_model(18)).blocks == (("positions", 18),)
    with pytest.raises(ValueError, match=r"records no output layout; refit it with `softarm"):
        OutputLayout.of_model(_random_model(7))
    wrong = _random_model(18)
    wrong.metadata["outputs"] = LIFTS["strain"].layout.to_metadata()
    with pytest.raises(ValueError, match="has 33 rows, its lift 18"):
        OutputLayout.of_model(wrong)
    with pytest.raises(ValueError, match="no 'strains' outputs; its outputs: \\['positions'\\]"):
        OutputLayout.of_model(_random_model(18)).rows("strains")


def test_a_lift_builds_its_observable_and_checks_it_against_its_outputs() -> None:
    paper, strain = LIFTS["paper"], LIFTS["strain"]
    assert paper.build_observable(2).n_features == 3 * 18 + 2 * 10 + 1  # d = d_u = 2
    assert strain.n_outputs == 33 and strain.build_observable().n_features == 77
    odd = Lift("odd", "", ("positions",), observable=lambda n, d: DelayLift(n_outputs=n + 1))
    with pytest.raises(ValueError, match="its observable takes 19 outputs"):
        odd.build_observable()
    with pytest.raises(ValueError, match=r"unknown outputs \['curvature'\]; registered"):
        register_lift(Lift("curvy", "", ("positions", "curvature")))
    assert "curvy" not in LIFTS
    with pytest.raises(ValueError, match="already registered"):
        register_output(Output("positions", 18, lambda a: a["positions"], "m"))

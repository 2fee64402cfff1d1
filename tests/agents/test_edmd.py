"""EDMD fit, prediction, Eq. 11 validation error and the model file format."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agents.koopman.edmd import KoopmanModel, ModelFileError, NotFittedError
from agents.koopman.lifting import DelayLift
from soft_shape_envs.dataset import Trajectory


def _dataset(plant: Any, make_inputs: Callable[..., np.ndarray], seed: int, n: int = 3) -> list:
    rng = np.random.default_rng(seed)
    data = []
    for _ in range(n):
        inputs = make_inputs(rng, 200, 7, 500.0)  # N*m/m: large next to metre outputs
        data.append((plant.simulate(inputs), inputs))
    return data


def test_fit_recovers_known_delay_system(delay_plant: Any, input_factory: Callable) -> None:
    model = KoopmanModel().fit(_dataset(delay_plant, input_factory, seed=0))
    A, B, C = model.A_, model.B_, model.C_
    assert A is not None and B is not None and C is not None
    assert A.shape == (47, 47) and B.shape == (47, 10) and C.shape == (18, 47)
    np.testing.assert_allclose(A[:18, :18], delay_plant.A1, atol=1e-8)
    np.testing.assert_allclose(A[:18, 18:36], delay_plant.A2, atol=1e-8)
    np.testing.assert_allclose(A[:18, 36:46], delay_plant.B2, atol=1e-10)
    np.testing.assert_allclose(A[:18, 46], delay_plant.c, atol=1e-8)
    np.testing.assert_allclose(B[:18], delay_plant.B1, atol=1e-10)
    # shift rows are exact, not fitted
    np.testing.assert_array_equal(A[18:36], np.eye(18, 47))
    np.testing.assert_array_equal(A[36:46], 0.0)
    np.testing.assert_array_equal(B[36:46], np.eye(10))
    np.testing.assert_array_equal(B[18:36], 0.0)
    np.testing.assert_array_equal(A[46], np.eye(47)[46])
    np.testing.assert_array_equal(C, np.eye(18, 47))
    assert model.metadata["fit_residual_rms_m"] < 1e-10
    true_companion = np.block([[delay_plant.A1, delay_plant.A2], [np.eye(18), np.zeros((18, 18))]])
    true_radius = np.max(np.abs(np.linalg.eigvals(true_companion)))
    assert model.metadata["spectral_radius"] == pytest.approx(true_radius, abs=1e-7)


def test_one_step_and_rollout_match_held_out_data(
    delay_plant: Any, input_factory: Callable
) -> None:
    model = KoopmanModel().fit(_dataset(delay_plant, input_factory, seed=0))
    outputs, inputs = _dataset(delay_plant, input_factory, seed=99, n=1)[0]
    z = model.observable.lift_trajectory(outputs, inputs)
    np.testing.assert_allclose(model.predict(z[:-1], inputs[1:]), z[1:], atol=1e-9)
    predicted = model.rollout(z[0], inputs[1:])
    assert predicted.shape == (200, 18)
    np.testing.assert_allclose(predicted, outputs[1:], atol=1e-8)
    assert np.max(model.validation_errors((outputs, inputs))) < 1e-8


def test_batched_rollout_equals_single_rollouts(arm_model: KoopmanModel) -> None:
    rng = np.random.default_rng(3)
    z0 = rng.normal(size=(4, 47))
    inputs = rng.normal(size=(4, 12, 10))
    batched = arm_model.rollout(z0, inputs)
    assert batched.shape == (4, 13, 18)
    for i in range(4):
        np.testing.assert_allclose(batched[i], arm_model.rollout(z0[i], inputs[i]), atol=1e-12)


def test_ridge_keeps_shift_rows_exact(delay_plant: Any, input_factory: Callable) -> None:
    data = _dataset(delay_plant, input_factory, seed=0)
    exact = KoopmanModel().fit(data)
    ridged = KoopmanModel().fit(data, ridge=1e-2)
    assert ridged.A_ is not None and exact.A_ is not None and ridged.B_ is not None
    np.testing.assert_array_equal(ridged.A_[18:], exact.A_[18:])
    np.testing.assert_array_equal(ridged.B_[36:46], np.eye(10))
    assert np.linalg.norm(ridged.A_[:18, :46]) < np.linalg.norm(exact.A_[:18, :46])
    assert ridged.metadata["fit_residual_rms_m"] > exact.metadata["fit_residual_rms_m"]
    with pytest.raises(ValueError, match="ridge"):
        KoopmanModel().fit(data, ridge=-1.0)


def test_lift_initial_matches_trajectory_lift(arm_model: KoopmanModel) -> None:
    rng = np.random.default_rng(4)
    outputs, inputs = rng.normal(size=(6, 18)), rng.normal(size=(5, 10))
    z = arm_model.observable.lift_trajectory(outputs, inputs)
    np.testing.assert_array_equal(arm_model.lift_initial(outputs[2:4], inputs[2]), z[2])
    with pytest.raises(ValueError, match="y_hist"):
        arm_model.lift_initial(outputs[3], inputs[2])


def _trajectory(plant: Any, inputs_n_m_per_m: np.ndarray, scale: float) -> Trajectory:
    outputs = plant.simulate(inputs_n_m_per_m)
    n = outputs.shape[0]
    return Trajectory(
        times_s=np.arange(n) * 0.01,
        positions_m=outputs.reshape(n, 6, 3),
        orientations=np.tile(np.eye(3), (n, 6, 1, 1)),
        velocities_m_per_s=np.zeros((n, 6, 3)),
        actions=inputs_n_m_per_m / scale,
        torques_n_m_per_m=inputs_n_m_per_m,
        metadata={},
    )


def test_fit_on_trajectories_uses_torques_and_records_action_scale(
    arm_plant: Any, input_factory: Callable
) -> None:
    rng = np.random.default_rng(5)
    trajectories = [_trajectory(arm_plant, input_factory(rng, 300, 3, 300.0), 300.0)]
    model = KoopmanModel().fit(trajectories, dataset_info={"name": "synthetic"})
    assert model.max_torque_density == pytest.approx(300.0)
    assert model.metadata["input_units"] == "N*m/m"
    assert model.metadata["dataset"] == {"name": "synthetic"}
    # the arm-like outputs span a 10-dim affine subspace, so coefficients are not
    # unique; the predictions on held-out data are
    held_out = input_factory(rng, 80, 10, 300.0)
    errors = model.validation_errors(_trajectory(arm_plant, held_out, 300.0))
    assert errors.shape == (80,) and np.max(errors) < 1e-9


def test_validation_error_is_eq_11(arm_model: KoopmanModel, arm_plant: Any) -> None:
    rng = np.random.default_rng(6)
    inputs = rng.uniform(-200, 200, size=(40, 10))
    outputs = arm_plant.simulate(inputs)
    assert arm_model.A_ is not None
    arm_model.A_ = arm_model.A_.copy()
    arm_model.A_[:18, 46] += 1e-3  # constant drift of 1 mm per step in every output
    errors = arm_model.validation_errors((outputs, inputs))
    z = arm_model.observable.lift_trajectory(outputs, inputs)
    predicted = arm_model.rollout(z[0], inputs[1:])
    expected = np.sqrt(np.mean((predicted - outputs[1:]) ** 2, axis=1)) / 1.0
    assert errors.shape == (40,)
    assert errors[0] == 0.0 and errors[1] == pytest.approx(1e-3, rel=1e-9)
    np.testing.assert_allclose(errors, expected, rtol=1e-12)
    np.testing.assert_allclose(
        arm_model.validation_errors((outputs, inputs), length_m=2.0), expected / 2.0
    )


def test_save_load_round_trip(arm_model: KoopmanModel, tmp_path: Path) -> None:
    path = tmp_path / "models" / "koopman.npz"
    arm_model.save(path)
    assert sorted(p.name for p in path.parent.iterdir()) == ["koopman.npz"]  # no temp files
    loaded = KoopmanModel.load(path)
    for name in ("A_", "B_", "C_"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(arm_model, name))
    assert loaded.metadata["fit_residual_rms_m"] == arm_model.metadata["fit_residual_rms_m"]
    assert loaded.observable.names == arm_model.observable.names
    assert loaded.max_torque_density == arm_model.max_torque_density
    rng = np.random.default_rng(7)
    z0, inputs = rng.normal(size=47), rng.normal(size=(10, 10))
    np.testing.assert_array_equal(loaded.rollout(z0, inputs), arm_model.rollout(z0, inputs))
    with np.load(path, allow_pickle=False) as data:
        assert int(data["format_version"]) == 1
        assert json.loads(str(data["metadata_json"]))["observable"]["type"] == "delay"


def _rewrite(path: Path, **changes: Any) -> None:
    with np.load(path, allow_pickle=False) as data:
        arrays = {key: data[key] for key in data.files}
    arrays.update(changes)
    arrays = {key: value for key, value in arrays.items() if value is not None}
    np.savez(path, **arrays)


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        ("missing_file", "not found"),
        ("random_bytes", "corrupt or truncated"),
        ("truncated", "corrupt or truncated"),
        ("missing_key", "missing keys"),
        ("version", "format_version 99"),
        ("bad_metadata", "bad metadata_json"),
        ("wrong_shape", "A has shape"),
        ("pickle", "corrupt or truncated"),
    ],
)
def test_damaged_model_files_raise_model_file_error(
    arm_model: KoopmanModel, tmp_path: Path, damage: str, message: str
) -> None:
    path = tmp_path / "model.npz"
    arm_model.save(path)
    if damage == "missing_file":
        path = tmp_path / "absent.npz"
    elif damage == "random_bytes":
        path.write_bytes(np.random.default_rng(0).bytes(2000))
    elif damage == "truncated":
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    elif damage == "missing_key":
        _rewrite(path, C=None)
    elif damage == "version":
        _rewrite(path, format_version=np.array(99))
    elif damage == "bad_metadata":
        _rewrite(path, metadata_json=np.array("{not json"))
    elif damage == "wrong_shape":
        _rewrite(path, A=np.zeros((5, 5)))
    elif damage == "pickle":
        with path.open("wb") as handle:
            np.save(handle, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(ModelFileError, match=message) as info:
        KoopmanModel.load(path)
    assert str(path) in str(info.value)
    assert isinstance(info.value, ValueError)


def test_unfitted_model_raises() -> None:
    model = KoopmanModel(DelayLift())
    with pytest.raises(NotFittedError):
        model.rollout(np.zeros(47), np.zeros((3, 10)))
    with pytest.raises(ValueError, match="at least one"):
        model.fit([])

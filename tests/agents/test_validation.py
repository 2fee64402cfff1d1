"""Open-loop validation (Eq. 11) and the MPC-horizon RMSE on a known linear plant.

conftest's arm-like plant is exactly representable in the paper's lift, so the fitted
model predicts it exactly. A model with a known error (a constant drift of 1 mm per
step) is off by exactly 1 mm after one step; at longer horizons the oracle is the
definition stepped one matrix product at a time, independent of ``rollout``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from agents.koopman.edmd import KoopmanModel
from agents.koopman.validation import MPC_HORIZON_STEPS, horizon_rmse_m, validate
from soft_shape_envs.dataset import Trajectory

DRIFT_M = 1e-3


def trajectory(plant: Any, inputs: np.ndarray) -> Trajectory:
    outputs = plant.simulate(inputs)
    n = outputs.shape[0]
    return Trajectory(
        times_s=np.arange(n) * 0.01,
        positions_m=outputs.reshape(n, 6, 3),
        orientations=np.tile(np.eye(3), (n, 6, 1, 1)),
        velocities_m_per_s=np.zeros((n, 6, 3)),
        actions=inputs / 200.0,
        torques_n_m_per_m=inputs,
        metadata={},
    )


def drifted(model: KoopmanModel) -> KoopmanModel:
    """The model plus a constant drift of ``DRIFT_M`` per step in every output."""
    assert model.A_ is not None
    wrong = KoopmanModel(model.observable)
    wrong.A_, wrong.B_, wrong.C_ = model.A_.copy(), model.B_, model.C_
    wrong.A_[:18, 46] += DRIFT_M  # z[46] is the constant 1
    wrong.metadata = dict(model.metadata)
    return wrong


def oracle_horizon_rmse(
    model: KoopmanModel, outputs: np.ndarray, inputs: np.ndarray, horizon: int, stride: int
) -> float:
    """The definition, step by step: from the true lifted state at every stride-th
    sample, ``z <- A z + B u`` with the recorded inputs, then ``y = C z``."""
    A, B, C = model.A_, model.B_, model.C_
    assert A is not None and B is not None and C is not None
    squared = []
    for k in range(1, outputs.shape[0] - horizon, stride):  # the lift starts at k = 1
        z = np.concatenate([outputs[k], outputs[k - 1], inputs[k - 1], [1.0]])
        for j in range(horizon):
            z = A @ z + B @ inputs[k + j]
        squared.append((C @ z - outputs[k + horizon]) ** 2)
    return float(np.sqrt(np.mean(squared)))


@pytest.fixture
def inputs() -> np.ndarray:
    rng = np.random.default_rng(11)
    return np.repeat(rng.uniform(-200.0, 200.0, size=(12, 10)), 10, axis=0)  # 120 steps


def test_an_exact_model_validates_to_zero(
    arm_model: KoopmanModel, arm_plant: Any, inputs: np.ndarray
) -> None:
    report = validate(arm_model, [trajectory(arm_plant, inputs)] * 2)
    assert report["n_trajectories"] == 2 and report["horizon_steps"] == MPC_HORIZON_STEPS
    assert report["max_mean_rmse_m"] < 1e-9 and report["horizon_rmse_m"] < 1e-9


@pytest.mark.parametrize(("horizon", "stride"), [(1, 1), (5, 3), (25, 10)])
def test_horizon_rmse_equals_the_drifted_plant_stepped_independently(
    arm_model: KoopmanModel, arm_plant: Any, inputs: np.ndarray, horizon: int, stride: int
) -> None:
    outputs = arm_plant.simulate(inputs)
    model = drifted(arm_model)
    value = horizon_rmse_m(model, outputs, inputs, horizon, stride)
    expected = oracle_horizon_rmse(model, outputs, inputs, horizon, stride)
    assert value == pytest.approx(expected, rel=1e-9)
    if horizon == 1:
        assert value == pytest.approx(DRIFT_M, rel=1e-9)  # one step: exactly the drift
    assert value > DRIFT_M * min(horizon, 2) * 0.99  # the drift accumulates


def test_validation_report_is_eq_11_over_time_and_points(
    arm_model: KoopmanModel, arm_plant: Any, inputs: np.ndarray
) -> None:
    model = drifted(arm_model)
    data = trajectory(arm_plant, inputs)
    report = validate(model, [data])
    [run] = report["trajectories"]
    errors = model.validation_errors((data.outputs(), inputs))
    np.testing.assert_allclose(run["errors_m"], errors, rtol=1e-12)  # Eq. 11
    assert run["mean_rmse_m"] == pytest.approx(np.mean(errors), rel=1e-12)
    assert report["min_mean_rmse_m"] == report["max_mean_rmse_m"] == run["mean_rmse_m"]
    # mean over time of Err(t)^2 = mean over the 18 coordinates of the per-point MSE / 3
    point_rmse_m = np.asarray(report["point_rmse_mm"]) / 1e3
    assert np.mean(np.square(run["errors_m"])) == pytest.approx(
        np.sum(point_rmse_m**2) / 18, rel=1e-9
    )
    assert point_rmse_m[0] > 0  # the drift moves even the base point of this model
    outputs = data.outputs()
    assert run["horizon_rmse_m"] == pytest.approx(
        oracle_horizon_rmse(model, outputs, inputs, MPC_HORIZON_STEPS, 10), rel=1e-9
    )
    with pytest.raises(ValueError, match="no validation trajectories"):
        validate(model, [])
    with pytest.raises(ValueError, match="too short"):
        horizon_rmse_m(model, outputs[:20], inputs[:19], MPC_HORIZON_STEPS)

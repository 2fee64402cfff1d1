"""Open-loop validation of a Koopman model (the paper's Eq. 11 and Fig. 2).

The model runs from the first lifted state of each validation trajectory with the
recorded inputs only; no measurement corrects it along the way. Eq. 11 is computed on
the 18 tracking-point coordinates for every lift (a lift's outputs must hold the
``positions`` block: a strain-lift model also predicts them, they are in its state).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.koopman.edmd import FloatArray, KoopmanModel
from agents.koopman.lifts import OutputLayout, lift_of
from soft_shape_envs.dataset import Trajectory

MPC_HORIZON_STEPS = 25


def model_data(
    model: KoopmanModel, trajectories: Sequence[Trajectory]
) -> list[tuple[FloatArray, FloatArray]]:
    """``(Y, U)`` pairs in the model's output space (its lift's, see
    :mod:`agents.koopman.lifts`)."""
    return lift_of(model).model_data(trajectories)


def horizon_rmse_m(
    model: KoopmanModel,
    outputs: FloatArray,
    inputs: FloatArray,
    horizon: int,
    stride: int = 10,
    extras: dict[str, FloatArray] | None = None,
) -> float:
    """RMSE [m] of the 18 positions ``horizon`` steps after every ``stride``-th sample,
    each prediction started from the true lifted state there (as the MPC uses it)."""
    observable = model.observable
    k0 = observable.first_index
    lifted = observable.lift_trajectory(outputs, inputs, extras)
    starts = np.arange(k0, outputs.shape[0] - horizon, stride)
    if len(starts) == 0:
        raise ValueError(f"trajectory too short for a {horizon}-step horizon")
    windows = inputs[starts[:, None] + np.arange(horizon)[None, :]]
    predicted = model.rollout(lifted[starts - k0], windows)[:, -1]
    rows = list(OutputLayout.of_model(model).rows("positions"))
    return float(np.sqrt(np.mean((predicted[:, rows] - outputs[starts + horizon][:, rows]) ** 2)))


def validate(
    model: KoopmanModel, trajectories: Sequence[Trajectory], length_m: float = 1.0
) -> dict[str, Any]:
    """Eq. 11 error over time per trajectory and its summaries.

    Returns:
        JSON-ready report: ``mean_rmse_m`` per trajectory (Eq. 11 averaged over time),
        ``min_mean_rmse_m`` / ``max_mean_rmse_m`` (the paper: 6.78e-4 / 35e-4 m),
        ``point_rmse_mm`` (per tracking point, over all trajectories and times),
        ``horizon_rmse_m`` (at the MPC's 25-step horizon) and ``errors_m`` (Err(t)).
    """
    if not trajectories:
        raise ValueError("no validation trajectories")
    per_trajectory = []
    squared_by_point = []
    rows = list(OutputLayout.of_model(model).rows("positions"))
    k0 = model.observable.first_index
    for trajectory, (outputs, inputs, extras) in zip(
        trajectories, lift_of(model).training_data(trajectories), strict=True
    ):
        z = model.observable.lift_trajectory(outputs, inputs, extras)
        predicted = model.rollout(z[0], inputs[k0:])[:, rows]
        diff = predicted - outputs[k0:, rows]
        errors = np.sqrt(np.mean(diff**2, axis=1)) / length_m  # Eq. 11
        squared_by_point.append(np.sum(diff.reshape(len(diff), -1, 3) ** 2, axis=2).mean(axis=0))
        per_trajectory.append(
            {
                "mean_rmse_m": float(errors.mean()),
                "final_rmse_m": float(errors[-1]),
                "horizon_rmse_m": horizon_rmse_m(
                    model, outputs, inputs, MPC_HORIZON_STEPS, extras=extras
                ),
                "errors_m": errors.tolist(),
                "times_s": trajectory.times_s[k0:].tolist(),
            }
        )
    means = np.array([t["mean_rmse_m"] for t in per_trajectory])
    point_rmse = np.sqrt(np.mean(squared_by_point, axis=0))
    return {
        "n_trajectories": len(trajectories),
        "min_mean_rmse_m": float(means.min()),
        "max_mean_rmse_m": float(means.max()),
        "mean_mean_rmse_m": float(means.mean()),
        "horizon_steps": MPC_HORIZON_STEPS,
        "horizon_rmse_m": float(np.mean([t["horizon_rmse_m"] for t in per_trajectory])),
        "point_rmse_mm": (point_rmse * 1e3).tolist(),
        "trajectories": per_trajectory,
    }


def plot_validation(report: dict[str, Any], path: Path) -> None:
    """Fig. 2: Err(t) of the best and the worst validation trajectory."""
    from matplotlib.figure import Figure

    runs = report["trajectories"]
    means = [run["mean_rmse_m"] for run in runs]
    figure = Figure(figsize=(6, 3.5), dpi=100)
    ax = figure.add_subplot()
    for index, label, color in (
        (int(np.argmin(means)), "least error", "tab:green"),
        (int(np.argmax(means)), "largest error", "tab:blue"),
    ):
        run = runs[index]
        ax.plot(
            run["times_s"],
            run["errors_m"],
            color=color,
            label=f"{label} (val {index}, mean {run['mean_rmse_m']:.2e} m)",
        )
    ax.set_xlabel("time [s]")
    ax.set_ylabel("Err(t) (Eq. 11) [m]")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    figure.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path)

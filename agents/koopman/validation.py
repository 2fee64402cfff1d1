"""Open-loop validation of a Koopman model (the paper's Eq. 11 and Fig. 2).

The model runs from the first lifted state of each validation trajectory with the
recorded inputs only; no measurement corrects it along the way.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.koopman.edmd import KoopmanModel, trajectory_extras
from soft_shape_envs.dataset import Trajectory

MPC_HORIZON_STEPS = 25


def horizon_rmse_m(
    model: KoopmanModel, trajectory: Trajectory, horizon: int, stride: int = 10
) -> float:
    """RMSE [m] of the 18 outputs ``horizon`` steps after every ``stride``-th sample,
    each prediction started from the true lifted state there (as the MPC uses it)."""
    outputs = trajectory.outputs()
    inputs = trajectory.torques_n_m_per_m
    observable = model.observable
    k0 = observable.first_index
    lifted = observable.lift_trajectory(outputs, inputs, _extras(model, trajectory))
    starts = np.arange(k0, outputs.shape[0] - horizon, stride)
    if len(starts) == 0:
        raise ValueError(f"trajectory too short for a {horizon}-step horizon")
    windows = inputs[starts[:, None] + np.arange(horizon)[None, :]]
    predicted = model.rollout(lifted[starts - k0], windows)[:, -1]
    return float(np.sqrt(np.mean((predicted - outputs[starts + horizon]) ** 2)))


def _extras(model: KoopmanModel, trajectory: Trajectory) -> Any:
    return trajectory_extras(trajectory) if model.observable.extra_sources else None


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
    for trajectory in trajectories:
        errors = model.validation_errors(trajectory, length_m=length_m)
        outputs = trajectory.outputs()
        k0 = model.observable.first_index
        z = model.observable.lift_trajectory(
            outputs, trajectory.torques_n_m_per_m, _extras(model, trajectory)
        )
        predicted = model.rollout(z[0], trajectory.torques_n_m_per_m[k0:])
        diff = (predicted - outputs[k0:]).reshape(len(predicted), -1, 3)
        squared_by_point.append(np.sum(diff**2, axis=2).mean(axis=0))
        per_trajectory.append(
            {
                "mean_rmse_m": float(errors.mean()),
                "final_rmse_m": float(errors[-1]),
                "horizon_rmse_m": horizon_rmse_m(model, trajectory, MPC_HORIZON_STEPS),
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

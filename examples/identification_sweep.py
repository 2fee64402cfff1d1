"""Validation error (Eq. 11) against torque amplitude, for both protocols and both lifts.

Expects the datasets of the docs' "Identification" section (``softarm collect``),
and prints a Markdown table. Every model is validated on the *step* protocol's
validation trajectories of its amplitude (the paper's metric).

    python examples/identification_sweep.py > results/identification_sweep.md
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from agents.identification import fit_model
from agents.koopman.lifts import LIFTS
from agents.koopman.strain import STRAIN_ROWS
from agents.koopman.validation import model_data, validate
from soft_shape_envs.dataset import load_split

# amplitude [N*m/m] -> (step dataset, piecewise dataset)
DATASETS = {
    40: ("data/step_a40", "data/piecewise_a40"),
    150: ("data/sweep_step_a150", "data/sweep_piecewise_a150"),
    600: ("data/sweep_step_a600", "data/sweep_piecewise_a600"),
}


def main() -> None:
    print(
        "| amplitude [N*m/m] | training protocol | lift | min mean RMSE [m] | "
        "max mean RMSE [m] | RMSE at 25 steps [m] | open-loop strain error / strain |"
    )
    print("|---:|---|---|---:|---:|---:|---:|")
    for amplitude, (step_dir, piecewise_dir) in DATASETS.items():
        validation = load_split(Path(step_dir), "val")
        for protocol, train_dir in (("step", step_dir), ("piecewise", piecewise_dir)):
            for lift in LIFTS:
                model = fit_model([Path(train_dir)], lift)
                report = validate(model, validation)
                strain = (
                    f"{relative_strain_error(model, validation):.1%}" if lift == "strain" else ""
                )
                print(
                    f"| {amplitude} | {protocol} | {lift} | {report['min_mean_rmse_m']:.2e} | "
                    f"{report['max_mean_rmse_m']:.2e} | {report['horizon_rmse_m']:.2e} | "
                    f"{strain} |",
                    flush=True,
                )


def relative_strain_error(model, trajectories) -> float:
    """Open-loop RMS error of the 15 segment strains over their RMS value."""
    errors, magnitudes = [], []
    rows = list(STRAIN_ROWS)
    for outputs, inputs in model_data(model, trajectories):
        z = model.observable.lift_trajectory(outputs, inputs)
        predicted = model.rollout(z[0], inputs[1:])[:, rows]
        errors.append(np.mean((predicted - outputs[1:, rows]) ** 2))
        magnitudes.append(np.mean(outputs[1:, rows] ** 2))
    return float(np.sqrt(np.mean(errors) / np.mean(magnitudes)))


if __name__ == "__main__":
    main()

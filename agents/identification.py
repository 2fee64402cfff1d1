"""System identification: a Koopman model fitted by EDMD on collected datasets.

The data layer below (``soft_shape_envs.dataset``) reads the trajectory files; the lift
registry (:mod:`agents.koopman.lifts`) says which outputs each lift regresses.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from agents.koopman.edmd import (
    PROCESS_NOISE_KEY,
    KoopmanModel,
    model_residuals,
    process_noise_record,
    residual_covariance,
)
from agents.koopman.lifts import get_lift, lift_of
from soft_shape_envs.dataset import DatasetError, load_split, read_manifest


def fit_model(
    data_dirs: Sequence[Path | str], lift: str = "paper", delays: int = 1, ridge: float = 0.0
) -> KoopmanModel:
    """EDMD fit of the named lift on the training splits of one or more datasets.

    Args:
        data_dirs: dataset folders (``softarm collect``); they must share the rod
            config and the action scale.
        lift: a registered lift (``"paper"``: z = [y_k, y_{k-1}, u_{k-1}, 1] on the 18
            tracking-point coordinates; ``"strain"``: the same delay lift on
            y = [positions (18), segment strains (15)]); the model is built from the
            outputs and the observable it names (:mod:`agents.koopman.lifts`).
        delays: output delays d, passed to the lift's observable.
        ridge: ridge weight of the regression.

    Returns:
        The fitted model; ``metadata["lift"]`` names the lift, ``metadata["outputs"]``
        its output layout, ``metadata["dataset"]`` the data it came from.

    Raises:
        ValueError: an unknown lift.
        DatasetError: the datasets do not share the rod config and action scale.
    """
    spec = get_lift(lift)
    folders = [Path(d) for d in data_dirs]
    manifests = [read_manifest(d) for d in folders]
    rods = {json.dumps(m["rod_config"], sort_keys=True) for m in manifests}
    scales = {m["max_torque_density_n_m_per_m"] for m in manifests}
    if len(rods) > 1 or len(scales) > 1:
        raise DatasetError("datasets to fit together must share the rod config and action scale")
    trajectories = [t for d in folders for t in load_split(d, "train")]
    model = KoopmanModel(spec.build_observable(delays))
    model.fit(
        spec.training_data(trajectories),
        ridge=ridge,
        max_torque_density=float(scales.pop()),
        dataset_info={
            "paths": [str(d) for d in folders],
            "protocols": [m["protocol"] for m in manifests],
            "seeds": [m["seed"] for m in manifests],
            "rod_config": manifests[0]["rod_config"],
            "n_train": len(trajectories),
            "samples": int(sum(t.n_steps for t in trajectories)),
        },
    )
    model.metadata["lift"] = spec.name
    model.metadata["outputs"] = spec.layout.to_metadata()
    return model


def process_noise_from_data(
    model: KoopmanModel, data_dirs: Sequence[Path | str] | None = None
) -> dict[str, Any]:
    """The process-noise record of a model file fitted before fits recorded it.

    Recomputes the identification residuals of the model's regressed rows on the
    training splits of ``data_dirs`` (default: the folders its metadata says it was
    fitted on) and returns their covariance as :func:`agents.koopman.edmd.
    process_noise_record` writes it; the model is not changed.

    Raises:
        DatasetError: no dataset folder is given or recorded, or one is missing (the
            message says how to get a model that records its process noise).
    """
    if data_dirs is None:
        data_dirs = model.metadata.get("dataset", {}).get("paths") or []
    folders = [Path(d) for d in data_dirs]
    missing = [str(d) for d in folders if not d.is_dir()]
    if not folders or missing:
        raise DatasetError(
            f"the model records no {PROCESS_NOISE_KEY!r} covariance (fitted before fits "
            f"recorded it) and its identification data {missing or 'is not recorded'} "
            "cannot be read: refit it with `softarm fit`, or pass the dataset folders"
        )
    spec = lift_of(model)
    trajectories = [t for d in folders for t in load_split(d, "train")]
    residual = model_residuals(model, spec.training_data(trajectories))
    rows = [i for i, s in enumerate(model.observable.shifts) if s is None]
    covariance = residual_covariance(residual, model.n_features + model.n_inputs)
    record = process_noise_record(rows, covariance)
    record["source"] = f"one-step residuals recomputed on {[str(d) for d in folders]}"
    return record

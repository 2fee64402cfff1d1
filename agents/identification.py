"""System identification: a Koopman model fitted by EDMD on collected datasets.

The data layer below (``soft_shape_envs.dataset``) reads the trajectory files; the lift
registry (:mod:`agents.koopman.lifts`) says which outputs each lift regresses.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from agents.koopman.edmd import KoopmanModel
from agents.koopman.lifts import get_lift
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

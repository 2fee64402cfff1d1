"""Two lifts with a new output block, one with a feature observable, registered from
outside."""

import numpy as np

from agents.koopman.lifting import (
    ConcatObservable,
    DelayLift,
    FeatureObservable,
    register_feature_function,
)
from agents.koopman.lifts import Lift, Output, register_lift, register_output


def centroid(arrays):
    return np.asarray(arrays["positions"]).mean(axis=-2)  # (..., 3) [m]


def tip_axis(orientations):
    return np.asarray(orientations)[:, 5, :, 2]  # d3 of the tip frame (N, 3)


def with_tip_axis(n_outputs, delays):
    return ConcatObservable(
        [
            DelayLift(n_outputs=n_outputs, n_inputs=10, delays=delays),
            FeatureObservable("plugin_lift.tip_axis", n_features=3, n_outputs=n_outputs),
        ]
    )


register_output(Output("centroid", 3, centroid, "m"))
register_feature_function("plugin_lift.tip_axis", tip_axis)
register_lift(Lift("centroid", "positions and their centroid", ("positions", "centroid")))
register_lift(
    Lift(
        name="centroid-tip-axis",
        description="the same, and the tip frame's d3 axis as regressed features",
        outputs=("positions", "centroid"),
        observable=with_tip_axis,
    )
)

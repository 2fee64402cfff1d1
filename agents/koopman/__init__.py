"""Koopman models: observables (lifting), EDMD regression and the lift registry."""

from agents.koopman.edmd import KoopmanModel, ModelFileError, NotFittedError
from agents.koopman.lifting import (
    ConcatObservable,
    DelayLift,
    FeatureObservable,
    Observable,
    Shift,
    register_feature_function,
)
from agents.koopman.lifts import (
    LIFTS,
    OUTPUTS,
    Lift,
    Output,
    OutputLayout,
    get_lift,
    lift_of,
    register_lift,
    register_output,
)

__all__ = [
    "ConcatObservable",
    "DelayLift",
    "FeatureObservable",
    "LIFTS",
    "Lift",
    "OUTPUTS",
    "Output",
    "OutputLayout",
    "KoopmanModel",
    "ModelFileError",
    "NotFittedError",
    "Observable",
    "Shift",
    "get_lift",
    "lift_of",
    "register_feature_function",
    "register_lift",
    "register_output",
]

"""Koopman models: observables (lifting) and EDMD regression."""

from agents.koopman.edmd import KoopmanModel, ModelFileError, NotFittedError
from agents.koopman.lifting import (
    ConcatObservable,
    DelayLift,
    FeatureObservable,
    Observable,
    Shift,
    register_feature_function,
)

__all__ = [
    "ConcatObservable",
    "DelayLift",
    "FeatureObservable",
    "KoopmanModel",
    "ModelFileError",
    "NotFittedError",
    "Observable",
    "Shift",
    "register_feature_function",
]

"""Controllers for the soft-arm suite; they see the arm only through observations and files.

Nothing here imports PyElastica.
"""

from agents.base import Predictor
from agents.koopman.edmd import KoopmanModel, ModelFileError
from agents.mpc.agent import KoopmanMPCAgent
from agents.mpc.settings import MPCSettings

__all__ = [
    "KoopmanMPCAgent",
    "KoopmanModel",
    "MPCSettings",
    "ModelFileError",
    "Predictor",
]

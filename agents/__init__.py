"""Controllers for the soft-arm suite; they see the arm only through observations and files.

Nothing here imports PyElastica, torch or a QP solver at import time: Koopman-MPC needs
the ``[mpc]`` extra when it solves, the RL baselines (``agents.rl``) the ``[rl]`` extra.
"""

from agents.base import Predictor
from agents.koopman.edmd import KoopmanModel, ModelFileError
from agents.mpc.agent import KoopmanMPCAgent, load_agent
from agents.mpc.settings import MPCSettings
from agents.registry import AGENTS, make_agent

__all__ = [
    "AGENTS",
    "KoopmanMPCAgent",
    "KoopmanModel",
    "MPCSettings",
    "ModelFileError",
    "Predictor",
    "load_agent",
    "make_agent",
]

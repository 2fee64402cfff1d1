"""Condensed linear MPC on a Koopman model."""

from agents.mpc.agent import KoopmanMPCAgent, load_agent
from agents.mpc.qp import (
    CondensedMPC,
    MPCController,
    OSQPSolver,
    QpsolversSolver,
    make_solver,
)
from agents.mpc.settings import MPCSettings

__all__ = [
    "CondensedMPC",
    "KoopmanMPCAgent",
    "MPCController",
    "MPCSettings",
    "OSQPSolver",
    "QpsolversSolver",
    "load_agent",
    "make_solver",
]

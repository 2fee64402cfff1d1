"""Condensed linear MPC on a Koopman model."""

from agents.mpc.agent import KoopmanMPCAgent, load_agent
from agents.mpc.qp import (
    QP_SOLVERS,
    CondensedMPC,
    MPCController,
    OSQPSolver,
    QPResult,
    QPSolver,
    QpsolversSolver,
    make_solver,
    register_solver,
)
from agents.mpc.settings import MPCSettings

__all__ = [
    "CondensedMPC",
    "KoopmanMPCAgent",
    "MPCController",
    "MPCSettings",
    "OSQPSolver",
    "QPResult",
    "QPSolver",
    "QP_SOLVERS",
    "QpsolversSolver",
    "load_agent",
    "make_solver",
    "register_solver",
]

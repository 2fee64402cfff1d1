"""Condensed linear MPC on a Koopman model."""

from agents.mpc.agent import KoopmanMPCAgent, load_agent
from agents.mpc.qp import (
    QP_SOLVERS,
    CondensedMPC,
    MPCController,
    OSQPSolver,
    ProxsuiteSolver,
    QPResult,
    QPSolver,
    QpsolversSolver,
    WarmStart,
    make_solver,
    register_solver,
)
from agents.mpc.settings import (
    AdaptationSettings,
    CostSettings,
    DelaySettings,
    EstimatorSettings,
    MPCSettings,
    SolverSettings,
)

__all__ = [
    "AdaptationSettings",
    "CondensedMPC",
    "CostSettings",
    "DelaySettings",
    "EstimatorSettings",
    "KoopmanMPCAgent",
    "MPCController",
    "MPCSettings",
    "OSQPSolver",
    "ProxsuiteSolver",
    "QPResult",
    "QPSolver",
    "QP_SOLVERS",
    "QpsolversSolver",
    "SolverSettings",
    "WarmStart",
    "load_agent",
    "make_solver",
    "register_solver",
]

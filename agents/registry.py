"""The agent registry: every agent the suite can evaluate, by name.

``softarm evaluate --agent NAME``, the leaderboard (its rows, their order and colours)
and anything else that builds agents by name ask this table. A name that is not
registered raises ``ValueError`` listing the registered ones. Adding an agent is one
:func:`register_agent` call with a factory.

Factories import their agent's package when called: looking a name up never imports
torch (RL baselines) or a QP solver (Koopman-MPC).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from agents.base import Predictor

SourceKind = Literal["model file", "run folder"]


@dataclass(frozen=True)
class AgentContext:
    """What a factory may use to build its agent.

    Attributes:
        source: the model file or run folder (agents that need one).
        max_torque_density: the env's action scale [N*m/m].
        seed: seed of a stochastic baseline.
        mpc_solver: the QP solver of an MPC agent (``--mpc-solver``; None: its default).
    """

    source: Path | None
    max_torque_density: float
    seed: int = 0
    mpc_solver: str | None = None


@dataclass(frozen=True)
class AgentSpec:
    """One registered agent.

    Attributes:
        name: the registry key (``--agent``, leaderboard rows).
        description: one line for ``--help``.
        factory: builds the predictor from an :class:`AgentContext`.
        source: what the agent is loaded from (``None``: nothing, a fixed baseline).
        colour: its colour in the leaderboard's figures (a matplotlib colour).
        extra: the install extra its factory needs (``None``: the base install).
    """

    name: str
    description: str
    factory: Callable[[AgentContext], Predictor]
    source: SourceKind | None
    colour: str
    extra: str | None = None


AGENTS: dict[str, AgentSpec] = {}
"""Registered agents by name; the leaderboard lists them in this order."""


def register_agent(spec: AgentSpec) -> AgentSpec:
    """Add ``spec`` to :data:`AGENTS` (``ValueError`` if the name is taken)."""
    if spec.name in AGENTS:
        raise ValueError(f"agent {spec.name!r} is already registered")
    AGENTS[spec.name] = spec
    return spec


def get_agent_spec(name: str) -> AgentSpec:
    """The registered agent ``name`` (``ValueError`` listing the registered ones)."""
    try:
        return AGENTS[name]
    except KeyError:
        raise ValueError(f"unknown agent {name!r}; registered: {', '.join(AGENTS)}") from None


def make_agent(
    name: str,
    source: Path | str | None = None,
    max_torque_density: float = 1000.0,
    seed: int = 0,
    mpc_solver: str | None = None,
) -> Predictor:
    """Build the registered agent ``name`` for an env of action scale ``max_torque_density``
    (an MPC agent with the QP solver ``mpc_solver`` when given).

    Raises:
        ValueError: ``name`` is not registered, or it needs a ``source`` and got none.
    """
    spec = get_agent_spec(name)
    if spec.source is not None and source is None:
        raise ValueError(f"agent {name!r} needs a {spec.source} (--model)")
    context = AgentContext(
        source=None if source is None else Path(source),
        max_torque_density=float(max_torque_density),
        seed=seed,
        mpc_solver=mpc_solver,
    )
    return spec.factory(context)


def _koopman_mpc(lift: str | None, adaptive: bool = False) -> Callable[[AgentContext], Predictor]:
    def build(context: AgentContext) -> Predictor:
        from agents.koopman.lifts import lift_of
        from agents.mpc.agent import load_agent

        assert context.source is not None
        solver = {} if context.mpc_solver is None else {"solver": context.mpc_solver}
        agent = load_agent(
            context.source,
            adaptive=adaptive,
            max_torque_density=context.max_torque_density,
            **solver,
        )
        found = lift_of(agent.model).name
        if lift is not None and found != lift:
            raise ValueError(f"{context.source}: a {found!r}-lift model, not a {lift!r}-lift one")
        return agent

    return build


def _rl_run(context: AgentContext) -> Predictor:
    """An SB3 run folder (PPO, SAC or TD3: its run.json names the algorithm)."""
    from agents.rl.agent import RLAgent

    assert context.source is not None
    return RLAgent.load(context.source)


def _zero(context: AgentContext) -> Predictor:
    from agents.evaluation import ConstantAgent

    return ConstantAgent(np.zeros(10, np.float32))


def _random(context: AgentContext) -> Predictor:
    from agents.evaluation import RandomActionAgent

    return RandomActionAgent(context.seed)


register_agent(
    AgentSpec(
        "koopman-mpc",
        "Koopman-MPC on a fitted model file (the variant its lift registers)",
        _koopman_mpc(None),
        "model file",
        "tab:blue",
        "mpc",
    )
)
register_agent(
    AgentSpec(
        "koopman-mpc-strain",
        "Koopman-MPC tracking strains (a strain-lift model file)",
        _koopman_mpc("strain"),
        "model file",
        "tab:green",
        "mpc",
    )
)
register_agent(
    AgentSpec(
        "koopman-mpc-adaptive",
        "Koopman-MPC whose model keeps learning online (recursive least squares), any lift",
        _koopman_mpc(None, adaptive=True),
        "model file",
        "tab:cyan",
        "mpc",
    )
)
register_agent(
    AgentSpec(
        "koopman-mpc-strain-adaptive",
        "the strain-lift Koopman-MPC whose model keeps learning online",
        _koopman_mpc("strain", adaptive=True),
        "model file",
        "tab:olive",
        "mpc",
    )
)
register_agent(
    AgentSpec(
        "ppo",
        "a trained SB3 PPO run folder (softarm train --algo ppo)",
        _rl_run,
        "run folder",
        "tab:orange",
        "rl",
    )
)
register_agent(
    AgentSpec(
        "sac",
        "a trained SB3 SAC run folder (softarm train --algo sac)",
        _rl_run,
        "run folder",
        "tab:purple",
        "rl",
    )
)
register_agent(
    AgentSpec(
        "td3",
        "a trained SB3 TD3 run folder (softarm train --algo td3)",
        _rl_run,
        "run folder",
        "tab:brown",
        "rl",
    )
)
register_agent(AgentSpec("zero", "zero action: the arm stays straight", _zero, None, "tab:gray"))
register_agent(AgentSpec("random", "uniform random actions (seeded)", _random, None, "tab:red"))

"""The lift registry: one entry per lift, naming its outputs, its data and its agent.

A model file records its lift by name (``metadata["lift"]``, written by
:func:`agents.identification.fit_model`). Everything that depends on the lift asks this
registry: the fit (which outputs to build from a trajectory), the validation (the same),
the agent that controls with the model (:func:`agents.mpc.load_agent`) and the
leaderboard's row name. Adding a lift is one :func:`register_lift` call.

The agent class is named by its import path (``"module:Class"``) and imported on
demand, so this module (the model layer) never imports the controllers above it.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from agents.koopman.edmd import FloatArray, KoopmanModel
from agents.koopman.strain import N_STRAIN_MODEL_OUTPUTS, strain_training_data
from soft_shape_envs.dataset import Trajectory

ModelData = Callable[[Sequence[Trajectory]], list[tuple[FloatArray, FloatArray]]]


@dataclass(frozen=True)
class Lift:
    """One lift of the tracking-point observations.

    Attributes:
        name: what ``softarm fit --lift`` and the model file call it.
        description: one line for ``--help`` and the README.
        n_outputs: size of the model's output y (the lift is the delay lift on it).
        model_data: trajectories -> ``(Y (T + 1, n_outputs), U (T, 10) [N*m/m])`` pairs.
        agent_class: ``"module:Class"`` of the Koopman-MPC agent for such a model.
        agent_name: the agent registry's (and the leaderboard's) name for that agent.
        adaptive_agent_class: ``"module:Class"`` of its adaptive variant (the model
            keeps learning online, :mod:`agents.mpc.adaptive`).
        adaptive_agent_name: the registry's and leaderboard's name for that variant.
    """

    name: str
    description: str
    n_outputs: int
    model_data: ModelData
    agent_class: str
    agent_name: str
    adaptive_agent_class: str
    adaptive_agent_name: str

    def registry_name(self, adaptive: bool = False) -> str:
        """The agent registry's name of this lift's agent (or of its adaptive variant)."""
        return self.adaptive_agent_name if adaptive else self.agent_name

    def load_agent_class(self, adaptive: bool = False) -> type[Any]:
        """Import and return :attr:`agent_class` (:attr:`adaptive_agent_class`)."""
        path = self.adaptive_agent_class if adaptive else self.agent_class
        module_name, _, class_name = path.partition(":")
        return getattr(importlib.import_module(module_name), class_name)  # type: ignore[no-any-return]


LIFTS: dict[str, Lift] = {}
"""Registered lifts by name, in registration order."""


def register_lift(lift: Lift) -> Lift:
    """Add ``lift`` to :data:`LIFTS` (``ValueError`` if the name is taken)."""
    if lift.name in LIFTS:
        raise ValueError(f"lift {lift.name!r} is already registered")
    LIFTS[lift.name] = lift
    return lift


def get_lift(name: str) -> Lift:
    """The registered lift ``name`` (``ValueError`` listing the registered ones)."""
    try:
        return LIFTS[name]
    except KeyError:
        raise ValueError(f"unknown lift {name!r}; registered: {sorted(LIFTS)}") from None


def lift_of(model: KoopmanModel | Mapping[str, Any]) -> Lift:
    """The lift of a model (or of its metadata).

    ``metadata["lift"]`` when recorded; model files from before it was recorded are
    matched by their number of outputs.
    """
    metadata = model.metadata if isinstance(model, KoopmanModel) else model
    name = metadata.get("lift")
    if name is not None:
        return get_lift(str(name))
    if isinstance(model, KoopmanModel):
        matches = [lift for lift in LIFTS.values() if lift.n_outputs == model.n_outputs]
        if len(matches) == 1:
            return matches[0]
    return LIFTS["paper"]


def _position_data(trajectories: Sequence[Trajectory]) -> list[tuple[FloatArray, FloatArray]]:
    return [(t.outputs(), t.torques_n_m_per_m) for t in trajectories]


register_lift(
    Lift(
        name="paper",
        description="the paper's: z = [y_k, y_{k-1}, u_{k-1}, 1] on the 18 tracking-point "
        "coordinates (47 observables)",
        n_outputs=18,
        model_data=_position_data,
        agent_class="agents.mpc.agent:KoopmanMPCAgent",
        agent_name="koopman-mpc",
        adaptive_agent_class="agents.mpc.adaptive:AdaptiveKoopmanMPCAgent",
        adaptive_agent_name="koopman-mpc-adaptive",
    )
)
register_lift(
    Lift(
        name="strain",
        description="the same delay lift on y = [positions (18), segment strains (15)] "
        "(77 observables); the MPC tracks strains",
        n_outputs=N_STRAIN_MODEL_OUTPUTS,
        model_data=strain_training_data,
        agent_class="agents.mpc.strain_agent:StrainKoopmanMPCAgent",
        agent_name="koopman-mpc-strain",
        adaptive_agent_class="agents.mpc.adaptive:AdaptiveStrainKoopmanMPCAgent",
        adaptive_agent_name="koopman-mpc-strain-adaptive",
    )
)

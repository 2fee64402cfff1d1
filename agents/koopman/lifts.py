"""The lift registry: one entry per lift, naming its outputs, its observable and its agent.

A lift says two things about a Koopman model:

- its **outputs** y: named blocks computed from what the arm reports at a sample
  (:class:`Output`: the tracking-point positions, the segment strains, or a block a
  plugin registers with :func:`register_output`), concatenated in order;
- its **observable**: how the lifted state z is built from those outputs and the
  inputs (:mod:`agents.koopman.lifting`: :class:`DelayLift`, :class:`FeatureObservable`,
  :class:`ConcatObservable`, ...), by a function of the output size and the delays.

:func:`agents.identification.fit_model` builds both and records them in the model file
(``metadata["lift"]``, ``metadata["outputs"]`` and the observable's config). The agent
reads the output layout from the file (:meth:`OutputLayout.of_model`), so a lift with
new outputs controls with :class:`~agents.mpc.agent.KoopmanMPCAgent` (which tracks the
``positions`` block wherever it is) and needs no agent subclass and no
``register_agent`` call. Adding a lift is one :func:`register_lift` call.

The agent class is named by its import path (``"module:Class"``) and imported on
demand, so this module (the model layer) never imports the controllers above it.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.koopman.edmd import FloatArray, KoopmanModel, trajectory_extras
from agents.koopman.lifting import DelayLift, Observable
from agents.koopman.strain import segment_strains
from soft_shape_envs.dataset import Trajectory
from soft_shape_envs.layout import ACTION_DIM

OutputFunction = Callable[[Mapping[str, FloatArray]], FloatArray]
"""Per-sample arrays -> one output block ``(..., size)``. The arrays (leading batch
axes ``...``): ``"positions"`` ``(..., 6, 3)`` [m], ``"orientations"`` ``(..., 6, 3, 3)``
(columns d1, d2, d3 of the tracking frames), ``"velocities"`` ``(..., 6, 3)`` [m/s]."""

ObservableBuilder = Callable[[int, int], Observable]
"""``(n_outputs, delays) -> Observable``: a lift's observable for its output size and
the ``softarm fit --delays`` value."""


@dataclass(frozen=True)
class Output:
    """One named block of model outputs.

    Attributes:
        name: what lifts and model files call it.
        size: number of output rows.
        function: computes the block from the per-sample arrays (:data:`OutputFunction`).
        units: of its values, for docs and errors.
    """

    name: str
    size: int
    function: OutputFunction
    units: str


OUTPUTS: dict[str, Output] = {}
"""Registered output blocks by name."""


def register_output(output: Output) -> Output:
    """Add ``output`` to :data:`OUTPUTS` (``ValueError`` if the name is taken)."""
    if output.name in OUTPUTS:
        raise ValueError(f"output {output.name!r} is already registered")
    if output.size < 1:
        raise ValueError(f"output {output.name!r} must have at least one row")
    OUTPUTS[output.name] = output
    return output


@dataclass(frozen=True)
class OutputLayout:
    """The model's outputs y as ``(name, size)`` blocks in order.

    Attributes:
        blocks: ``((name, size), ...)``.
    """

    blocks: tuple[tuple[str, int], ...]

    @classmethod
    def of_names(cls, names: Sequence[str]) -> OutputLayout:
        """The layout of registered outputs ``names`` (``ValueError`` naming the others)."""
        unknown = [name for name in names if name not in OUTPUTS]
        if unknown:
            raise ValueError(
                f"unknown outputs {unknown}; registered: {sorted(OUTPUTS)} (a plugin that "
                "registers them must be loaded: softarm --plugin MODULE)"
            )
        return cls(tuple((name, OUTPUTS[name].size) for name in names))

    @classmethod
    def of_model(cls, model: KoopmanModel) -> OutputLayout:
        """The layout a model file records (``metadata["outputs"]``); for files from
        before it was recorded, that of the registered lift it names or of the paper's
        lift when it has 18 outputs.

        Raises:
            ValueError: the layout is unknown or does not match the model's size.
        """
        recorded = model.metadata.get("outputs")
        if recorded is not None:
            layout = cls(tuple((str(b["name"]), int(b["size"])) for b in recorded))
        elif model.metadata.get("lift") in LIFTS:
            layout = LIFTS[str(model.metadata["lift"])].layout
        elif model.n_outputs == LIFTS["paper"].layout.size:
            layout = LIFTS["paper"].layout
        else:
            raise ValueError(
                f"the model has {model.n_outputs} outputs and records no output layout; "
                "refit it with `softarm fit --lift NAME`"
            )
        if layout.size != model.n_outputs:
            raise ValueError(
                f"the model's output layout {layout.blocks} has {layout.size} rows, its "
                f"lift {model.n_outputs}; refit it with `softarm fit --lift NAME`"
            )
        return layout

    @property
    def size(self) -> int:
        """Number of output rows n_y."""
        return sum(size for _, size in self.blocks)

    @property
    def names(self) -> tuple[str, ...]:
        """The output blocks' names, in order."""
        return tuple(name for name, _ in self.blocks)

    def rows(self, name: str) -> tuple[int, ...]:
        """The rows of y that block ``name`` occupies (``ValueError`` if absent)."""
        offset = 0
        for block, size in self.blocks:
            if block == name:
                return tuple(range(offset, offset + size))
            offset += size
        raise ValueError(f"the model has no {name!r} outputs; its outputs: {list(self.names)}")

    def compute(self, arrays: Mapping[str, FloatArray]) -> FloatArray:
        """Outputs y ``(..., n_y)`` from the per-sample arrays (:data:`OutputFunction`)."""
        blocks = []
        for name, size in OutputLayout.of_names(self.names).blocks:
            block = np.asarray(OUTPUTS[name].function(arrays), dtype=np.float64)
            if block.shape[-1] != size:
                raise ValueError(f"output {name!r} returned {block.shape}, expected (..., {size})")
            blocks.append(block)
        return np.concatenate(blocks, axis=-1)

    def to_metadata(self) -> list[dict[str, Any]]:
        """JSON form for ``metadata["outputs"]``."""
        return [{"name": n, "size": s, "units": OUTPUTS[n].units} for n, s in self.blocks]


def delay_observable(n_outputs: int, delays: int) -> Observable:
    """The paper's delay lift ``z = [y_k, .., y_{k-d}, u_{k-1}, 1]`` on the outputs."""
    return DelayLift(n_outputs=n_outputs, n_inputs=ACTION_DIM, delays=delays)


@dataclass(frozen=True)
class Lift:
    """One lift: outputs, observable and the agent that controls with such a model.

    Attributes:
        name: what ``softarm fit --lift`` and the model file call it.
        description: one line for ``--help`` and the docs.
        outputs: names of registered :class:`Output` blocks, in order (y).
        observable: builds the observable from the output size and the delays (default
            :func:`delay_observable`, the paper's delay lift).
        agent_class: ``"module:Class"`` of its Koopman-MPC agent (default the plain
            agent, which reads the outputs from the model file and tracks positions).
        agent_name: the agent registry's (and the leaderboard's) name for that agent.
        adaptive_agent_class: ``"module:Class"`` of its adaptive variant (the model
            keeps learning online, :mod:`agents.mpc.adaptive`).
        adaptive_agent_name: the registry's and leaderboard's name for that variant.
    """

    name: str
    description: str
    outputs: tuple[str, ...] = ("positions",)
    observable: ObservableBuilder = delay_observable
    agent_class: str = "agents.mpc.agent:KoopmanMPCAgent"
    agent_name: str = "koopman-mpc"
    adaptive_agent_class: str = "agents.mpc.adaptive:AdaptiveKoopmanMPCAgent"
    adaptive_agent_name: str = "koopman-mpc-adaptive"

    @property
    def layout(self) -> OutputLayout:
        """The output layout of :attr:`outputs`."""
        return OutputLayout.of_names(self.outputs)

    @property
    def n_outputs(self) -> int:
        """Size of the model's output y."""
        return self.layout.size

    def build_observable(self, delays: int = 1) -> Observable:
        """The observable of a model of this lift (checked against the outputs)."""
        observable = self.observable(self.n_outputs, delays)
        if observable.n_outputs != self.n_outputs or observable.n_inputs != ACTION_DIM:
            raise ValueError(
                f"lift {self.name!r}: its observable takes {observable.n_outputs} outputs and "
                f"{observable.n_inputs} inputs; its outputs {self.outputs} are "
                f"{self.n_outputs} rows and the arm has {ACTION_DIM} inputs"
            )
        return observable

    def model_data(self, trajectories: Sequence[Trajectory]) -> list[tuple[FloatArray, FloatArray]]:
        """``(Y (T + 1, n_outputs), U (T, 10) [N*m/m])`` per trajectory."""
        return [(self.trajectory_outputs(t), t.torques_n_m_per_m) for t in trajectories]

    def training_data(
        self, trajectories: Sequence[Trajectory]
    ) -> list[tuple[FloatArray, FloatArray, dict[str, FloatArray]]]:
        """:meth:`model_data` with each trajectory's per-sample extras, for
        :meth:`KoopmanModel.fit` (observables such as :class:`FeatureObservable` read them)."""
        return [
            (self.trajectory_outputs(t), t.torques_n_m_per_m, trajectory_extras(t))
            for t in trajectories
        ]

    def trajectory_outputs(self, trajectory: Trajectory) -> FloatArray:
        """The outputs y of every sample of a trajectory ``(T + 1, n_outputs)``."""
        arrays = {
            "positions": trajectory.positions_m,
            "orientations": trajectory.orientations,
            "velocities": trajectory.velocities_m_per_s,
        }
        return self.layout.compute(arrays)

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
    """Add ``lift`` to :data:`LIFTS` (``ValueError`` if the name is taken or it names an
    unregistered output)."""
    if lift.name in LIFTS:
        raise ValueError(f"lift {lift.name!r} is already registered")
    OutputLayout.of_names(lift.outputs)
    LIFTS[lift.name] = lift
    return lift


def get_lift(name: str) -> Lift:
    """The registered lift ``name`` (``ValueError`` listing the registered ones)."""
    try:
        return LIFTS[name]
    except KeyError:
        raise ValueError(
            f"unknown lift {name!r}; registered: {sorted(LIFTS)} (a lift from a plugin needs "
            "the plugin loaded: softarm --plugin MODULE)"
        ) from None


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


def _positions(arrays: Mapping[str, FloatArray]) -> FloatArray:
    positions = np.asarray(arrays["positions"], dtype=np.float64)
    return positions.reshape(*positions.shape[:-2], -1)


def _strains(arrays: Mapping[str, FloatArray]) -> FloatArray:
    return segment_strains(arrays["orientations"])


register_output(Output("positions", 18, _positions, "m"))
register_output(Output("strains", 15, _strains, "rad"))

register_lift(
    Lift(
        name="paper",
        description="the paper's: z = [y_k, y_{k-1}, u_{k-1}, 1] on the 18 tracking-point "
        "coordinates (47 observables)",
    )
)
register_lift(
    Lift(
        name="strain",
        description="the same delay lift on y = [positions (18), segment strains (15)] "
        "(77 observables); the MPC tracks strains",
        outputs=("positions", "strains"),
        agent_class="agents.mpc.strain_agent:StrainKoopmanMPCAgent",
        agent_name="koopman-mpc-strain",
        adaptive_agent_class="agents.mpc.adaptive:AdaptiveStrainKoopmanMPCAgent",
        adaptive_agent_name="koopman-mpc-strain-adaptive",
    )
)

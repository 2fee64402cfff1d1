"""Observables (lifting functions) for EDMD, separate from the regression.

An observable maps a short history of outputs and inputs to lifted features::

    z_k = psi(y_k, y_{k-1}, ..., y_{k-d}, u_{k-1}, ..., u_{k-d_u}, extras_k)

Each feature also declares how it evolves one step ahead when that is known
exactly (a :class:`Shift`): a delayed output ``y_{k-j}`` at ``k + 1`` is the feature
``y_{k-j+1}`` at ``k``, the newest input delay ``u_k`` is the applied input, the constant
stays 1. :class:`~agents.koopman.edmd.KoopmanModel` sets those rows of ``A`` and ``B``
exactly and regresses only the rest (features with ``shift is None``).

Windows are chronological: ``outputs`` ``(N, d + 1, n_outputs)`` with ``[:, -1]`` the
current sample y_k, ``inputs`` ``(N, d_u, n_inputs)`` with ``[:, -1]`` = u_{k-1}.
Features are ordered newest first, as in the paper: ``[y_k, y_{k-1}, u_{k-1}, 1]``.

``extras`` carry per-sample arrays other than the outputs (e.g. ``"orientations"``
``(N, 6, 3, 3)``) for observables such as a future strain-space lift; see
:class:`FeatureObservable`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
ExtraSource = Literal["orientations", "velocities"]
"""Per-sample arrays an observable may read besides the outputs (positions)."""


@dataclass(frozen=True)
class Shift:
    """Exact one-step evolution of a feature: ``z_{k+1}[i] = z_k[source]`` or ``u_k[source]``.

    Attributes:
        kind: ``"state"`` (copy lifted feature ``source`` of step k) or ``"input"``
            (copy component ``source`` of the applied input u_k).
        source: index into z_k (own-observable numbering) or into u_k.
    """

    kind: Literal["state", "input"]
    source: int


class Observable(ABC):
    """A block of lifted features computed from an output/input history."""

    n_outputs: int
    n_inputs: int

    @property
    @abstractmethod
    def names(self) -> tuple[str, ...]:
        """One readable name per feature, e.g. ``"y[k-1][3]"``."""

    @property
    @abstractmethod
    def shifts(self) -> tuple[Shift | None, ...]:
        """Per feature: its exact shift, or ``None`` if it must be regressed."""

    @property
    @abstractmethod
    def output_delays(self) -> int:
        """Number d of past output samples needed (window holds d + 1 samples)."""

    @property
    @abstractmethod
    def input_delays(self) -> int:
        """Number d_u of past inputs needed (u_{k-1} .. u_{k-d_u})."""

    @property
    def extra_sources(self) -> tuple[ExtraSource, ...]:
        """Names of the per-sample extra arrays this observable reads."""
        return ()

    @property
    def output_indices(self) -> tuple[int, ...] | None:
        """Indices of the current outputs y_k within the features, if present."""
        return None

    @property
    def n_features(self) -> int:
        """Size of the lifted state: one feature per name."""
        return len(self.names)

    @abstractmethod
    def lift(
        self,
        outputs: FloatArray,
        inputs: FloatArray,
        extras: Mapping[str, FloatArray] | None = None,
    ) -> FloatArray:
        """Lift N windows.

        Args:
            outputs: ``(N, >= d + 1, n_outputs)`` chronological, ``[:, -1]`` = y_k.
            inputs: ``(N, >= d_u, n_inputs)`` chronological, ``[:, -1]`` = u_{k-1}.
            extras: per-sample arrays at sample k, each ``(N, ...)``.

        Returns:
            ``(N, n_features)`` lifted features.
        """

    @abstractmethod
    def to_config(self) -> dict[str, Any]:
        """JSON-serialisable description, inverse of :func:`observable_from_config`."""

    # ---------------------------------------------------------------- trajectories

    @property
    def first_index(self) -> int:
        """First sample k of a trajectory with a full history: ``max(d, d_u)``."""
        return max(self.output_delays, self.input_delays)

    def lift_trajectory(
        self,
        outputs: FloatArray,
        inputs: FloatArray,
        extras: Mapping[str, FloatArray] | None = None,
    ) -> FloatArray:
        """Lift a whole trajectory at once.

        Args:
            outputs: ``(T + 1, n_outputs)`` samples y_0 .. y_T.
            inputs: ``(T, n_inputs)``; input k acts between samples k and k + 1.
            extras: per-sample arrays ``(T + 1, ...)``.

        Returns:
            ``(T + 1 - k0, n_features)`` with row r the lifted state z_{k0 + r}, where
            k0 = :attr:`first_index`. Row r pairs with input ``inputs[k0 + r]``.
        """
        outputs = np.asarray(outputs, dtype=np.float64)
        inputs = np.asarray(inputs, dtype=np.float64)
        if outputs.ndim != 2 or outputs.shape[1] != self.n_outputs:
            raise ValueError(
                f"outputs must be (T + 1, {self.n_outputs}), got shape {outputs.shape}"
            )
        if inputs.ndim != 2 or inputs.shape != (outputs.shape[0] - 1, self.n_inputs):
            raise ValueError(
                f"inputs must be (T, {self.n_inputs}) = ({outputs.shape[0] - 1}, "
                f"{self.n_inputs}) for {outputs.shape[0]} output samples, got {inputs.shape}"
            )
        k0 = self.first_index
        n_samples = outputs.shape[0]
        if n_samples <= k0:
            raise ValueError(f"trajectory has {n_samples} samples, needs more than {k0}")
        ks = np.arange(k0, n_samples)
        d, du = self.output_delays, self.input_delays
        out_idx = ks[:, None] + np.arange(-d, 1)[None, :]
        windows_y = outputs[out_idx]
        if du > 0:
            windows_u = inputs[ks[:, None] + np.arange(-du, 0)[None, :]]
        else:
            windows_u = np.zeros((ks.size, 0, self.n_inputs))
        windows_x = None
        if extras is not None:
            windows_x = {key: np.asarray(value)[ks] for key, value in extras.items()}
        return self.lift(windows_y, windows_u, windows_x)


def _check_windows(obs: Observable, outputs: FloatArray, inputs: FloatArray) -> None:
    d, du = obs.output_delays, obs.input_delays
    if outputs.ndim != 3 or outputs.shape[1] < d + 1 or outputs.shape[2] != obs.n_outputs:
        raise ValueError(
            f"outputs window must be (N, >= {d + 1}, {obs.n_outputs}), got {outputs.shape}"
        )
    if inputs.ndim != 3 or inputs.shape[1] < du or inputs.shape[2] != obs.n_inputs:
        raise ValueError(f"inputs window must be (N, >= {du}, {obs.n_inputs}), got {inputs.shape}")
    if inputs.shape[0] != outputs.shape[0]:
        raise ValueError(f"{outputs.shape[0]} output windows but {inputs.shape[0]} input windows")


class DelayLift(Observable):
    """The paper's delay-coordinate lift with degree-1 polynomials.

    ``z_k = [y_k, y_{k-1}, ..., y_{k-d}, u_{k-1}, ..., u_{k-d_u}, 1]``; with the
    defaults (18 outputs, 10 inputs, d = d_u = 1) that is 18 + 18 + 10 + 1 = 47 features.
    Only the y_k features are regressed; every other feature is an exact shift.

    Args:
        n_outputs: size of y (18: six tracking points, xyz, row-major) [m].
        n_inputs: size of u (10 control-point torque densities) [N*m/m].
        delays: number d of delayed outputs.
        input_delays: number d_u of delayed inputs; ``None`` means ``delays``.
        constant: append the constant feature 1 (affine model).
    """

    def __init__(
        self,
        n_outputs: int = 18,
        n_inputs: int = 10,
        delays: int = 1,
        input_delays: int | None = None,
        constant: bool = True,
    ) -> None:
        input_delays = delays if input_delays is None else input_delays
        for name, value, low in (
            ("n_outputs", n_outputs, 1),
            ("n_inputs", n_inputs, 1),
            ("delays", delays, 0),
            ("input_delays", input_delays, 0),
        ):
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < low:
                raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
        self.n_outputs = int(n_outputs)
        self.n_inputs = int(n_inputs)
        self.delays = int(delays)
        self.input_delays_ = int(input_delays)
        self.constant = bool(constant)

    @property
    def output_delays(self) -> int:
        return self.delays

    @property
    def input_delays(self) -> int:
        return self.input_delays_

    @property
    def output_indices(self) -> tuple[int, ...]:
        return tuple(range(self.n_outputs))

    @property
    def names(self) -> tuple[str, ...]:
        ny, nu = self.n_outputs, self.n_inputs
        out = [f"y[k][{i}]" for i in range(ny)]
        out += [f"y[k-{j}][{i}]" for j in range(1, self.delays + 1) for i in range(ny)]
        out += [f"u[k-{j}][{i}]" for j in range(1, self.input_delays + 1) for i in range(nu)]
        if self.constant:
            out.append("1")
        return tuple(out)

    @property
    def shifts(self) -> tuple[Shift | None, ...]:
        ny, nu = self.n_outputs, self.n_inputs
        out: list[Shift | None] = [None] * ny
        # y_{k+1-j} at step k+1 is y_{k-(j-1)} at step k
        for j in range(1, self.delays + 1):
            out += [Shift("state", (j - 1) * ny + i) for i in range(ny)]
        u0 = (self.delays + 1) * ny
        for j in range(1, self.input_delays + 1):
            if j == 1:
                out += [Shift("input", i) for i in range(nu)]
            else:
                out += [Shift("state", u0 + (j - 2) * nu + i) for i in range(nu)]
        if self.constant:
            out.append(Shift("state", len(out)))
        return tuple(out)

    def lift(
        self,
        outputs: FloatArray,
        inputs: FloatArray,
        extras: Mapping[str, FloatArray] | None = None,
    ) -> FloatArray:
        outputs = np.asarray(outputs, dtype=np.float64)
        inputs = np.asarray(inputs, dtype=np.float64)
        _check_windows(self, outputs, inputs)
        n = outputs.shape[0]
        parts = [outputs[:, ::-1][:, : self.delays + 1].reshape(n, -1)]
        if self.input_delays:
            parts.append(inputs[:, ::-1][:, : self.input_delays].reshape(n, -1))
        if self.constant:
            parts.append(np.ones((n, 1)))
        return np.concatenate(parts, axis=1)

    def to_config(self) -> dict[str, Any]:
        return {
            "type": "delay",
            "n_outputs": self.n_outputs,
            "n_inputs": self.n_inputs,
            "delays": self.delays,
            "input_delays": self.input_delays,
            "constant": self.constant,
        }

    def __repr__(self) -> str:
        return (
            f"DelayLift(n_outputs={self.n_outputs}, n_inputs={self.n_inputs}, "
            f"delays={self.delays}, input_delays={self.input_delays}, constant={self.constant})"
        )


FeatureFunction = Callable[[FloatArray], FloatArray]
"""Maps a per-sample array ``(N, ...)`` to features ``(N, n_features)``."""

FEATURE_FUNCTIONS: dict[str, FeatureFunction] = {}
"""Registered feature functions, so that models using them can be saved and loaded."""


def register_feature_function(name: str, function: FeatureFunction) -> None:
    """Register ``function`` under ``name`` for :class:`FeatureObservable` configs."""
    FEATURE_FUNCTIONS[name] = function


class FeatureObservable(Observable):
    """Regressed features computed from one per-sample extra array at sample k.

    The plug-in point for e.g. a strain-space lift (relative rotations of consecutive
    tracking frames from ``"orientations"``). All its features are regressed.

    Args:
        function: ``(N, ...) -> (N, n_features)``, or the name of a registered one.
        n_features: number of features produced.
        source: which per-sample array to read.
        n_outputs: size of y (only to check window shapes).
        n_inputs: size of u (only to check window shapes).
        name: feature name prefix, and the registry key when saved.
    """

    def __init__(
        self,
        function: FeatureFunction | str,
        n_features: int,
        source: ExtraSource = "orientations",
        n_outputs: int = 18,
        n_inputs: int = 10,
        name: str | None = None,
    ) -> None:
        if isinstance(function, str):
            if function not in FEATURE_FUNCTIONS:
                raise ValueError(
                    f"feature function {function!r} is not registered (a plugin's: load it "
                    "first, softarm --plugin MODULE)"
                )
            name = function if name is None else name
            function = FEATURE_FUNCTIONS[function]
        if n_features < 1:
            raise ValueError(f"n_features must be >= 1, got {n_features}")
        self.function = function
        self.source = source
        self.n_outputs = n_outputs
        self.n_inputs = n_inputs
        self.name = name if name is not None else getattr(function, "__name__", "feature")
        self._n_features = int(n_features)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f"{self.name}[{i}]" for i in range(self._n_features))

    @property
    def shifts(self) -> tuple[Shift | None, ...]:
        return (None,) * self._n_features

    @property
    def output_delays(self) -> int:
        return 0

    @property
    def input_delays(self) -> int:
        return 0

    @property
    def extra_sources(self) -> tuple[ExtraSource, ...]:
        return (self.source,)

    def lift(
        self,
        outputs: FloatArray,
        inputs: FloatArray,
        extras: Mapping[str, FloatArray] | None = None,
    ) -> FloatArray:
        if extras is None or self.source not in extras:
            raise ValueError(f"observable {self.name!r} needs the per-sample array {self.source!r}")
        values = np.asarray(self.function(np.asarray(extras[self.source])), dtype=np.float64)
        if values.shape != (outputs.shape[0], self._n_features):
            raise ValueError(
                f"feature function {self.name!r} returned {values.shape}, expected "
                f"({outputs.shape[0]}, {self._n_features})"
            )
        return values

    def to_config(self) -> dict[str, Any]:
        if FEATURE_FUNCTIONS.get(self.name) is not self.function:
            raise ValueError(
                f"feature function {self.name!r} is not registered; call "
                "register_feature_function() so the model can be saved and loaded"
            )
        return {
            "type": "features",
            "function": self.name,
            "n_features": self._n_features,
            "source": self.source,
            "n_outputs": self.n_outputs,
            "n_inputs": self.n_inputs,
        }


class ConcatObservable(Observable):
    """Concatenation of observables sharing the same output/input sizes."""

    def __init__(self, parts: Sequence[Observable]) -> None:
        if not parts:
            raise ValueError("ConcatObservable needs at least one part")
        self.parts = tuple(parts)
        self.n_outputs = parts[0].n_outputs
        self.n_inputs = parts[0].n_inputs
        for part in parts:
            if (part.n_outputs, part.n_inputs) != (self.n_outputs, self.n_inputs):
                raise ValueError("all parts must have the same n_outputs and n_inputs")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(name for part in self.parts for name in part.names)

    @property
    def shifts(self) -> tuple[Shift | None, ...]:
        out: list[Shift | None] = []
        for part in self.parts:
            offset = len(out)
            for shift in part.shifts:
                if shift is not None and shift.kind == "state":
                    shift = Shift("state", shift.source + offset)
                out.append(shift)
        return tuple(out)

    @property
    def output_delays(self) -> int:
        return max(part.output_delays for part in self.parts)

    @property
    def input_delays(self) -> int:
        return max(part.input_delays for part in self.parts)

    @property
    def extra_sources(self) -> tuple[ExtraSource, ...]:
        return tuple(dict.fromkeys(s for part in self.parts for s in part.extra_sources))

    @property
    def output_indices(self) -> tuple[int, ...] | None:
        offset = 0
        for part in self.parts:
            if part.output_indices is not None:
                return tuple(offset + i for i in part.output_indices)
            offset += part.n_features
        return None

    def lift(
        self,
        outputs: FloatArray,
        inputs: FloatArray,
        extras: Mapping[str, FloatArray] | None = None,
    ) -> FloatArray:
        return np.concatenate([part.lift(outputs, inputs, extras) for part in self.parts], axis=1)

    def to_config(self) -> dict[str, Any]:
        return {"type": "concat", "parts": [part.to_config() for part in self.parts]}


def observable_from_config(config: Mapping[str, Any]) -> Observable:
    """Rebuild an observable from :meth:`Observable.to_config` output.

    Raises:
        ValueError: unknown type or bad fields.
    """
    kind = config.get("type")
    if kind == "delay":
        return DelayLift(
            n_outputs=int(config["n_outputs"]),
            n_inputs=int(config["n_inputs"]),
            delays=int(config["delays"]),
            input_delays=int(config["input_delays"]),
            constant=bool(config["constant"]),
        )
    if kind == "features":
        return FeatureObservable(
            function=str(config["function"]),
            n_features=int(config["n_features"]),
            source=config["source"],
            n_outputs=int(config["n_outputs"]),
            n_inputs=int(config["n_inputs"]),
        )
    if kind == "concat":
        return ConcatObservable([observable_from_config(part) for part in config["parts"]])
    raise ValueError(f"unknown observable type {kind!r}")

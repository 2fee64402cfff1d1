"""EDMD with inputs: a linear Koopman model fitted by least squares (paper Eqs. 7, 9).

The lifted state z_k = psi(...) (see :mod:`agents.koopman.lifting`) evolves as::

    z_{k+1} = A z_k + B u_k        (Eq. 9: min sum_k ||z_{k+1} - A z_k - B u_k||^2)
    y_k     = C z_k                (Eq. 7: min sum_k ||y_k - C z_k||^2)

Only the rows of ``[A B]`` for regressed features (y_k for the paper's lift) are
unknown. The shift rows (delayed outputs, delayed inputs, the constant) are set
exactly; fitting them by ridge regression would corrupt them. Because y_k is itself a
feature, the Eq. 7 solution is exact and ``C`` is a selection matrix.

Inputs u are physical torque densities [N*m/m] (``Trajectory.torques_n_m_per_m``).
"""

from __future__ import annotations

import io
import json
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.koopman.lifting import DelayLift, Observable, observable_from_config
from soft_shape_envs.dataset import Trajectory, atomic_write_bytes

FloatArray = NDArray[np.float64]

MODEL_FORMAT = "softarm-koopman-model"
MODEL_FORMAT_VERSION = 1
MODEL_KEYS = ("format_version", "A", "B", "C", "metadata_json")

TrainingData = (
    Trajectory
    | tuple[FloatArray, FloatArray]
    | tuple[FloatArray, FloatArray, Mapping[str, FloatArray]]
)
"""A trajectory, or ``(Y (T+1, n_y), U (T, m))`` with optional per-sample extras."""


PROCESS_NOISE_KEY = "process_noise"
"""Metadata key of the identification residuals' covariance (:func:`process_noise_record`)."""


class ModelFileError(ValueError):
    """A model file is missing, corrupt, truncated or of another format version."""


class NotFittedError(RuntimeError):
    """The model has not been fitted or loaded yet."""


def trajectory_extras(trajectory: Trajectory) -> dict[str, FloatArray]:
    """Per-sample extra arrays of a trajectory, keyed as observables expect."""
    return {
        "orientations": trajectory.orientations,
        "velocities": trajectory.velocities_m_per_s,
    }


def _unpack(
    item: TrainingData,
) -> tuple[FloatArray, FloatArray, Mapping[str, FloatArray] | None]:
    if isinstance(item, Trajectory):
        return item.outputs(), item.torques_n_m_per_m, trajectory_extras(item)
    if len(item) == 2:
        outputs, inputs = item[0], item[1]
        return np.asarray(outputs, np.float64), np.asarray(inputs, np.float64), None
    outputs, inputs, extras = item  # type: ignore[misc]
    return np.asarray(outputs, np.float64), np.asarray(inputs, np.float64), extras


def infer_max_torque_density(trajectories: Sequence[Trajectory]) -> float | None:
    """Action scale [N*m/m] such that ``torques = actions * scale``, if consistent."""
    ratios = []
    for trajectory in trajectories:
        actions, torques = trajectory.actions, trajectory.torques_n_m_per_m
        mask = np.abs(actions) > 1e-3
        if mask.any():
            ratios.append(torques[mask] / actions[mask])
    if not ratios:
        return None
    values = np.concatenate(ratios)
    scale = float(np.median(values))
    if scale <= 0 or not np.allclose(values, scale, rtol=1e-3):
        return None
    return scale


class KoopmanModel:
    """Linear Koopman model ``z_{k+1} = A_ z_k + B_ u_k``, ``y_k = C_ z_k``.

    Args:
        observable: the lift; defaults to the paper's ``DelayLift()`` (n_b = 47).

    Attributes:
        A_: ``(n_b, n_b)`` lifted-state transition.
        B_: ``(n_b, m)`` input matrix, per unit of physical input [N*m/m].
        C_: ``(n_y, n_b)`` output map (selects y_k) [m].
        metadata: lift config, dataset info, input units, fit residual.
    """

    def __init__(self, observable: Observable | None = None) -> None:
        self.observable: Observable = DelayLift() if observable is None else observable
        self.A_: FloatArray | None = None
        self.B_: FloatArray | None = None
        self.C_: FloatArray | None = None
        self.metadata: dict[str, Any] = {}

    # ------------------------------------------------------------------ properties

    @property
    def n_features(self) -> int:
        """Size of the lifted state z."""
        return self.observable.n_features

    @property
    def n_outputs(self) -> int:
        """Size of the output y."""
        return self.observable.n_outputs

    @property
    def n_inputs(self) -> int:
        """Size of the input u (the action)."""
        return self.observable.n_inputs

    @property
    def is_fitted(self) -> bool:
        """True once ``A_`` (and ``B_``, ``C_``) are fitted or loaded."""
        return self.A_ is not None

    @property
    def max_torque_density(self) -> float | None:
        """Action scale [N*m/m] recorded at fit time (``None`` if unknown)."""
        value = self.metadata.get("max_torque_density_n_m_per_m")
        return None if value is None else float(value)

    def _matrices(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        if self.A_ is None or self.B_ is None or self.C_ is None:
            raise NotFittedError("KoopmanModel is not fitted: call fit() or load()")
        return self.A_, self.B_, self.C_

    # ------------------------------------------------------------------------- fit

    def fit(
        self,
        trajectories: Sequence[TrainingData],
        ridge: float = 0.0,
        max_torque_density: float | None = None,
        dataset_info: Mapping[str, Any] | None = None,
    ) -> KoopmanModel:
        """Fit the regressed rows of ``[A B]`` by (ridge) least squares, Eq. 9.

        The regressors ``[z_k, u_k]`` are standardised (centred when the lift has a
        constant feature, scaled to unit spread) before the solve and the coefficients
        are mapped back, so inputs in N*m/m and positions in m condition equally well.
        ``ridge`` penalises the standardised coefficients (not the constant).

        Args:
            trajectories: ``Trajectory`` objects (inputs: ``torques_n_m_per_m``) or
                ``(Y (T+1, n_y), U (T, m)[, extras])`` tuples.
            ridge: Tikhonov weight >= 0 on standardised coefficients.
            max_torque_density: action scale [N*m/m] to record; inferred from
                trajectories (torques / actions) when omitted.
            dataset_info: extra JSON-serialisable provenance for ``metadata``.

        Returns:
            ``self``.
        """
        if not np.isfinite(ridge) or ridge < 0:
            raise ValueError(f"ridge must be finite and >= 0, got {ridge}")
        if len(trajectories) == 0:
            raise ValueError("fit needs at least one trajectory")
        obs = self.observable
        z_now, z_next, u_now = _snapshot_pairs(obs, trajectories)
        nb, m = obs.n_features, obs.n_inputs
        if z_now.shape[0] < nb + m:
            raise ValueError(
                f"{z_now.shape[0]} snapshot pairs cannot determine {nb + m} coefficients per row"
            )
        shifts = obs.shifts
        regressed = np.array([i for i, s in enumerate(shifts) if s is None], dtype=int)
        A, B = _shift_rows(shifts, nb, m)
        regressors = np.concatenate([z_now, u_now], axis=1)
        targets = z_next[:, regressed]
        coef = _standardised_lstsq(regressors, targets, ridge, _constant_columns(shifts))
        A[regressed] = coef[:, :nb]
        B[regressed] = coef[:, nb:]
        residual = targets - regressors @ coef.T
        self.A_, self.B_, self.C_ = A, B, _output_map(obs)
        noise = residual_covariance(residual, n_parameters=nb + m)
        if max_torque_density is None:
            max_torque_density = infer_max_torque_density(
                [t for t in trajectories if isinstance(t, Trajectory)]
            )
        self.metadata = {
            "format": MODEL_FORMAT,
            "observable": obs.to_config(),
            "input_units": "N*m/m",
            "output_units": "m",
            "max_torque_density_n_m_per_m": max_torque_density,
            "ridge": float(ridge),
            "n_trajectories": len(trajectories),
            "n_snapshot_pairs": int(z_now.shape[0]),
            "fit_residual_rms_m": float(np.sqrt(np.mean(residual**2))),
            "fit_residual_max_m": float(np.max(np.abs(residual))),
            PROCESS_NOISE_KEY: process_noise_record(regressed.tolist(), noise),
            # without the constant feature, whose eigenvalue is exactly 1
            "spectral_radius": _spectral_radius(A, _constant_columns(shifts)),
            "dataset": dict(dataset_info) if dataset_info is not None else {},
        }
        return self

    # ----------------------------------------------------------------- prediction

    def lift_initial(
        self,
        y_hist: FloatArray,
        u_prev: FloatArray,
        extras: Mapping[str, FloatArray] | None = None,
    ) -> FloatArray:
        """Lifted state z_k from a short history.

        Args:
            y_hist: ``(d + 1, n_y)`` chronological outputs y_{k-d} .. y_k [m].
            u_prev: ``(d_u, m)`` chronological inputs u_{k-d_u} .. u_{k-1} [N*m/m]
                (``(m,)`` is accepted when d_u = 1).
            extras: per-sample arrays at sample k (without a batch axis).

        Returns:
            ``(n_b,)`` lifted state.
        """
        obs = self.observable
        y_hist = np.asarray(y_hist, dtype=np.float64)
        u_prev = np.asarray(u_prev, dtype=np.float64)
        if u_prev.ndim == 1:
            u_prev = u_prev.reshape(-1, obs.n_inputs) if u_prev.size else u_prev.reshape(0, -1)
        if y_hist.shape != (obs.output_delays + 1, obs.n_outputs):
            raise ValueError(
                f"y_hist must be ({obs.output_delays + 1}, {obs.n_outputs}), got {y_hist.shape}"
            )
        if u_prev.shape != (obs.input_delays, obs.n_inputs):
            raise ValueError(
                f"u_prev must be ({obs.input_delays}, {obs.n_inputs}), got {u_prev.shape}"
            )
        batch_extras = None
        if extras is not None:
            batch_extras = {key: np.asarray(value)[None] for key, value in extras.items()}
        if u_prev.shape[0] == 0:
            u_prev = np.zeros((0, obs.n_inputs))
        return obs.lift(y_hist[None], u_prev[None], batch_extras)[0]

    def predict(self, z: FloatArray, u: FloatArray) -> FloatArray:
        """One step ``z_{k+1} = A z_k + B u_k``; z ``(n_b,)`` or ``(batch, n_b)``, u [N*m/m]."""
        A, B, _ = self._matrices()
        return np.asarray(z) @ A.T + np.asarray(u) @ B.T

    def output(self, z: FloatArray) -> FloatArray:
        """Outputs ``y = C z`` [m]: ``(..., n_b) -> (..., n_y)``."""
        _, _, C = self._matrices()
        return np.asarray(z) @ C.T

    def rollout(self, z0: FloatArray, inputs: FloatArray) -> FloatArray:
        """Open-loop output prediction.

        Args:
            z0: ``(n_b,)`` or ``(batch, n_b)`` initial lifted state.
            inputs: ``(n_steps, m)`` or ``(batch, n_steps, m)`` [N*m/m].

        Returns:
            ``(n_steps + 1, n_y)`` or ``(batch, n_steps + 1, n_y)`` outputs y_0 .. y_N [m].
        """
        A, B, C = self._matrices()
        z = np.asarray(z0, dtype=np.float64)
        inputs = np.asarray(inputs, dtype=np.float64)
        batched = inputs.ndim == 3
        if batched:
            if z.ndim == 1:
                z = np.broadcast_to(z, (inputs.shape[0], z.shape[0]))
            if z.shape != (inputs.shape[0], A.shape[0]):
                raise ValueError(f"z0 must be ({inputs.shape[0]}, {A.shape[0]}), got {z.shape}")
        elif inputs.ndim != 2 or z.shape != (A.shape[0],):
            raise ValueError(
                f"expected z0 ({A.shape[0]},) and inputs (n_steps, m), got "
                f"{z.shape} and {inputs.shape}"
            )
        if inputs.shape[-1] != B.shape[1]:
            raise ValueError(f"inputs must have {B.shape[1]} columns, got {inputs.shape[-1]}")
        n_steps = inputs.shape[-2]
        # B u for all steps at once; then the recursion is one matmul per step.
        bu = inputs @ B.T
        states = np.empty((*z.shape[:-1], n_steps + 1, A.shape[0]))
        states[..., 0, :] = z
        At = A.T
        for k in range(n_steps):
            z = z @ At + bu[..., k, :]
            states[..., k + 1, :] = z
        return states @ C.T

    def validation_errors(self, trajectory: TrainingData, length_m: float = 1.0) -> FloatArray:
        """Paper Eq. 11 along an open-loop rollout driven by the recorded inputs only.

        ``Err(t_i) = (1 / L) sqrt(mean_j (x_j(t_i) - x_j_ref(t_i))^2)`` over the n_y = 18
        states, from the first lifted state z_{k0} (k0 = max delay).

        Returns:
            ``(T + 1 - k0,)`` errors [dimensionless: m / m] at samples k0 .. T.
        """
        outputs, inputs, extras = _unpack(trajectory)
        obs = self.observable
        k0 = obs.first_index
        z = obs.lift_trajectory(outputs, inputs, extras)
        predicted = self.rollout(z[0], inputs[k0:])
        diff = predicted - outputs[k0:]
        return np.sqrt(np.mean(diff**2, axis=1)) / length_m

    # ------------------------------------------------------------------------ io

    def save(self, path: Path | str) -> None:
        """Write ``A_``, ``B_``, ``C_`` and ``metadata_json`` to ``.npz``, atomically."""
        A, B, C = self._matrices()
        metadata = dict(self.metadata)
        metadata["format"] = MODEL_FORMAT
        metadata["observable"] = self.observable.to_config()
        arrays: dict[str, Any] = {
            "format_version": np.array(MODEL_FORMAT_VERSION),
            "A": A,
            "B": B,
            "C": C,
            "metadata_json": np.array(json.dumps(metadata, sort_keys=True)),
        }
        atomic_write_bytes(Path(path), lambda handle: np.savez(handle, **arrays))

    @classmethod
    def load(cls, path: Path | str) -> KoopmanModel:
        """Read a model written by :meth:`save`.

        Raises:
            ModelFileError: missing, unreadable, truncated, wrong version, missing keys,
                bad metadata or inconsistent shapes.
        """
        path = Path(path)
        if not path.is_file():
            raise ModelFileError(f"Koopman model file not found: {path}")
        try:
            raw = path.read_bytes()
            with np.load(io.BytesIO(raw), allow_pickle=False) as data:
                missing = [key for key in MODEL_KEYS if key not in data.files]
                if missing:
                    raise ModelFileError(
                        f"{path}: not a Koopman model file, missing keys {missing}"
                    )
                arrays = {key: data[key] for key in MODEL_KEYS}
        except ModelFileError:
            raise
        except (zipfile.BadZipFile, OSError, EOFError, ValueError, KeyError) as error:
            raise ModelFileError(
                f"{path}: corrupt or truncated Koopman model file ({type(error).__name__}: {error})"
            ) from error
        try:
            version = int(arrays["format_version"])
        except (TypeError, ValueError) as error:
            raise ModelFileError(f"{path}: unreadable format_version") from error
        if version != MODEL_FORMAT_VERSION:
            raise ModelFileError(
                f"{path}: model format_version {version}, this package reads "
                f"{MODEL_FORMAT_VERSION}; refit with `softarm fit`"
            )
        try:
            metadata = json.loads(str(arrays["metadata_json"]))
            if not isinstance(metadata, dict):
                raise TypeError("metadata is not a JSON object")
            if metadata.get("format") != MODEL_FORMAT:
                raise ValueError(f"format {metadata.get('format')!r} is not {MODEL_FORMAT!r}")
            observable = observable_from_config(metadata["observable"])
        except (ValueError, KeyError, TypeError) as error:
            raise ModelFileError(f"{path}: bad metadata_json ({error})") from error
        A, B, C = (np.asarray(arrays[k], dtype=np.float64) for k in ("A", "B", "C"))
        nb, m, ny = observable.n_features, observable.n_inputs, observable.n_outputs
        for name, array, shape in (
            ("A", A, (nb, nb)),
            ("B", B, (nb, m)),
            ("C", C, (ny, nb)),
        ):
            if array.shape != shape:
                raise ModelFileError(
                    f"{path}: {name} has shape {array.shape}, the lift needs {shape}"
                )
            if not np.all(np.isfinite(array)):
                raise ModelFileError(f"{path}: {name} contains non-finite values")
        model = cls(observable)
        model.A_, model.B_, model.C_ = A, B, C
        model.metadata = metadata
        return model

    def __repr__(self) -> str:
        state = "fitted" if self.is_fitted else "unfitted"
        return f"KoopmanModel({self.observable!r}, {state}, n_b={self.n_features})"


def residual_covariance(residual: FloatArray, n_parameters: int) -> FloatArray:
    """Covariance of one-step residuals, unbiased for a least-squares fit.

    Args:
        residual: ``(N, n_rows)`` one-step errors ``z_{k+1} - A z_k - B u_k`` of the
            regressed rows [their units, m and rad].
        n_parameters: coefficients fitted per row (n_b + m), subtracted from N.

    Returns:
        ``(n_rows, n_rows)`` ``residual^T residual / (N - n_parameters)``.
    """
    residual = np.asarray(residual, dtype=np.float64)
    dof = residual.shape[0] - n_parameters
    if residual.ndim != 2 or dof < 1:
        raise ValueError(
            f"residuals {residual.shape} leave no degrees of freedom for {n_parameters} "
            "coefficients per row"
        )
    covariance: FloatArray = residual.T @ residual / dof
    return 0.5 * (covariance + covariance.T)


def process_noise_record(rows: Sequence[int], covariance: FloatArray) -> dict[str, Any]:
    """The JSON record of the process-noise covariance that ``metadata`` keeps under
    :data:`PROCESS_NOISE_KEY`: the regressed rows of z it applies to and their
    ``(n_rows, n_rows)`` residual covariance [units of z squared]; the shift rows are
    exact and have none."""
    return {
        "rows": [int(r) for r in rows],
        "covariance": np.asarray(covariance, dtype=np.float64).tolist(),
        "source": "one-step residuals of the identification fit",
    }


def model_residuals(model: KoopmanModel, trajectories: Sequence[TrainingData]) -> FloatArray:
    """One-step residuals of a fitted model's regressed rows on ``trajectories``:
    ``(N, n_regressed)`` of ``z_{k+1} - A z_k - B u_k`` (what :meth:`KoopmanModel.fit`
    records, recomputed for a model file written before it did)."""
    A, B, _ = model._matrices()
    obs = model.observable
    z_now, z_next, u_now = _snapshot_pairs(obs, trajectories)
    regressed = [i for i, s in enumerate(obs.shifts) if s is None]
    predicted = z_now @ A[regressed].T + u_now @ B[regressed].T
    residual: FloatArray = z_next[:, regressed] - predicted
    return residual


def _snapshot_pairs(
    obs: Observable, trajectories: Sequence[TrainingData]
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Lifted snapshot pairs of every trajectory, stacked: ``z_k``, ``z_{k+1}``, ``u_k``."""
    lifted_now, lifted_next, inputs_now = [], [], []
    for item in trajectories:
        outputs, inputs, extras = _unpack(item)
        z = obs.lift_trajectory(outputs, inputs, extras)
        lifted_now.append(z[:-1])
        lifted_next.append(z[1:])
        inputs_now.append(inputs[obs.first_index :])
    return np.concatenate(lifted_now), np.concatenate(lifted_next), np.concatenate(inputs_now)


def _shift_rows(shifts: Sequence[Any], nb: int, m: int) -> tuple[FloatArray, FloatArray]:
    """``A`` and ``B`` with the exact shift rows set and the regressed rows zero."""
    A = np.zeros((nb, nb))
    B = np.zeros((nb, m))
    for i, shift in enumerate(shifts):
        if shift is None:
            continue
        if shift.kind == "state":
            A[i, shift.source] = 1.0
        else:
            B[i, shift.source] = 1.0
    return A, B


def _output_map(obs: Observable) -> FloatArray:
    """``C`` of Eq. 7: it selects y_k, which the observable must contain."""
    out_idx = obs.output_indices
    if out_idx is None:
        raise ValueError("the observable must contain the current outputs y_k (Eq. 7)")
    C = np.zeros((obs.n_outputs, obs.n_features))
    C[np.arange(obs.n_outputs), list(out_idx)] = 1.0
    return C


def _constant_columns(shifts: Sequence[Any]) -> list[int]:
    """Features whose shift maps them onto themselves (constants)."""
    return [
        i for i, s in enumerate(shifts) if s is not None and s.kind == "state" and s.source == i
    ]


def _spectral_radius(A: FloatArray, constant_columns: list[int]) -> float:
    keep = np.setdiff1d(np.arange(A.shape[0]), constant_columns)
    return float(np.max(np.abs(np.linalg.eigvals(A[np.ix_(keep, keep)])))) if keep.size else 0.0


def _standardised_lstsq(
    regressors: FloatArray,
    targets: FloatArray,
    ridge: float,
    constant_columns: list[int],
) -> FloatArray:
    """Solve ``targets ≈ regressors @ coef.T`` on standardised regressors.

    Returns:
        ``(n_targets, n_regressors)`` coefficients in the original units.
    """
    n_reg = regressors.shape[1]
    has_constant = bool(constant_columns)
    varying = np.ones(n_reg, dtype=bool)
    varying[constant_columns] = False
    mean = np.zeros(n_reg)
    if has_constant:
        mean[varying] = regressors[:, varying].mean(axis=0)
    scale = np.sqrt(np.mean((regressors - mean) ** 2, axis=0))
    scale[~varying] = 1.0
    scale[scale < 1e-12] = 1.0
    x = (regressors - mean) / scale
    if has_constant:
        x[:, ~varying] = regressors[:, ~varying]
    y = targets
    if ridge > 0:
        penalty = np.sqrt(ridge * x.shape[0]) * np.diag(varying.astype(float))
        x = np.concatenate([x, penalty])
        y = np.concatenate([y, np.zeros((n_reg, y.shape[1]))])
    coef_std, *_ = np.linalg.lstsq(x, y, rcond=None)
    coef = (coef_std / scale[:, None]).T
    if has_constant:
        c = constant_columns[0]
        offset = (mean[varying] / scale[varying]) @ coef_std[varying]
        coef[:, c] = coef_std[c] - offset
        for extra in constant_columns[1:]:
            coef[:, extra] = coef_std[extra]
    return coef

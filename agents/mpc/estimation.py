"""State estimation for the Koopman MPC: a Kalman filter on the lifted linear model.

The identified model (:mod:`agents.koopman.edmd`) with the offset-free disturbance d
exactly as the QP predicts with it (:mod:`agents.mpc.qp`: a constant one-step output
disturbance, injected into the lifted state by ``E = C^+``) is the filter's model::

    z_{k+1} = A z_k + B u_k + E d_k + w_k     w_k ~ N(0, Q)     (Q: identification residuals)
    d_{k+1} = d_k + w^d_k                     w^d_k ~ N(0, Q_d)
    y_k     = C z_k + v_k                     v_k ~ N(0, R)     (R: the stated sensor model)

- ``Q`` is the covariance of the one-step residuals of the fit on the regressed rows of
  z (recorded in the model file at fit time, :data:`agents.koopman.edmd.PROCESS_NOISE_KEY`);
  the shift rows (delayed outputs, inputs, the constant) are exact and have none.
- ``R`` is the sensor model ``observation_noise_std`` sigma of the env (positions sigma,
  orientation entries sigma / L; :func:`soft_shape_envs.perturbations.noise_scales`)
  carried through the agent's observation-to-output map ``y(obs)`` to first order:
  ``R = J diag(s^2) J^T``, ``J = dy/dobs`` by central differences at the episode's
  first observation (exact for the positions; the strains are smooth in the frames).
- ``Q_d = g^2 / (1 - g) R`` for the gain g (``kalman_disturbance_gain``): the
  random walk whose steady-state Kalman gain, with z known, is g, which is what
  ``d <- d + g (error - d)`` is without a state estimate.

Each step is the textbook predict-update on the augmented state x = [z; d]::

    x^- = F x + G u,  P^- = F P F^T + blkdiag(Q, Q_d)     (F = [[A, E], [0, I]], G = [B; 0])
    S = H P^- H^T + R,  K = P^- H^T S^-1                   (H = [C, 0])
    x = x^- + K (y - H x^-),  P = (I - K H) P^- (I - K H)^T + K R K^T  (Joseph form)

started from the lift of the first measurement with ``P_0 = J_z R J_z^T`` (J_z the
lift's sensitivity to its outputs) and ``d_0 = 0`` with the disturbance's steady-state
variance ``g / (1 - g) R``. The filtered z feeds the QP and d its offset; the adaptive
agents' recursive least squares learns from the filtered states (a transition's error
is then the part of the innovation the filter gives the state, not the sensor noise).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.stats
from numpy.typing import NDArray

from agents.koopman.edmd import PROCESS_NOISE_KEY, KoopmanModel
from soft_shape_envs.perturbations import noise_scales

FloatArray = NDArray[np.float64]

DIFFERENCE_STEP = 1e-6
"""Central-difference step of the sensor Jacobian dy/dobs [units of the observation]."""


def process_noise_covariance(model: KoopmanModel, scale: float = 1.0) -> FloatArray:
    """The ``(n_b, n_b)`` process-noise covariance Q of a model: its recorded residual
    covariance on the regressed rows (times ``scale``), zero on the exact shift rows.

    A model file fitted before fits recorded it gets it from its identification data
    (:func:`agents.identification.process_noise_from_data`, which raises a
    ``DatasetError`` saying what to do when that data is gone); the result is cached
    in ``model.metadata``, the file is not changed.
    """
    record = model.metadata.get(PROCESS_NOISE_KEY)
    if record is None:
        from agents.identification import process_noise_from_data

        record = process_noise_from_data(model)
        model.metadata[PROCESS_NOISE_KEY] = record
    rows = np.asarray(record["rows"], dtype=int)
    block = np.asarray(record["covariance"], dtype=np.float64)
    if block.shape != (rows.size, rows.size):
        raise ValueError(
            f"process noise covariance {block.shape} does not match its {rows.size} rows"
        )
    Q = np.zeros((model.n_features, model.n_features))
    Q[np.ix_(rows, rows)] = scale * block
    return Q


def measurement_covariance(
    outputs: Callable[[FloatArray], FloatArray],
    observation: FloatArray,
    std_m: float,
    length_m: float,
) -> FloatArray:
    """``(n_y, n_y)`` covariance R of the model outputs under the sensor model.

    Args:
        outputs: the agent's map from observations ``(n, 118)`` to outputs ``(n, n_y)``.
        observation: ``(118,)`` the observation to linearise at.
        std_m: the sensor's ``observation_noise_std`` sigma [m].
        length_m: the arm's length L [m] (orientation entries have sigma / L).

    Returns:
        ``J diag(s^2) J^T`` with ``s`` the env's per-entry noise scales and
        ``J = dy/dobs`` by central differences.
    """
    scales = noise_scales(std_m, length_m)
    noisy = np.flatnonzero(scales > 0)
    base = np.asarray(observation, dtype=np.float64)
    probes = np.repeat(base[None], 2 * noisy.size, axis=0)
    probes[2 * np.arange(noisy.size), noisy] += DIFFERENCE_STEP
    probes[2 * np.arange(noisy.size) + 1, noisy] -= DIFFERENCE_STEP
    values = outputs(probes)
    jacobian = ((values[0::2] - values[1::2]) / (2 * DIFFERENCE_STEP)).T  # (n_y, n_noisy)
    R = (jacobian * scales[noisy] ** 2) @ jacobian.T
    return 0.5 * (R + R.T)


def disturbance_noise(gain: float, R: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(Q_d, P_d0)`` of the output disturbance for gain g in [0, 1): the random
    walk ``g^2 / (1 - g) R`` whose steady-state gain is g when z is known, and that
    filter's steady-state prior ``g / (1 - g) R`` as the start."""
    if not 0.0 <= gain < 1.0:
        raise ValueError(
            f"kalman_disturbance_gain must be in [0, 1) with the Kalman estimator, got {gain!r} "
            "(1 gives the disturbance the whole innovation)"
        )
    return gain**2 / (1.0 - gain) * R, gain / (1.0 - gain) * R


@dataclass
class _FilterState:
    x: FloatArray  # [z; d] (n_b + n_d,)
    P: FloatArray  # (n_b + n_d, n_b + n_d)


class LiftedKalmanFilter:
    """Kalman filter of a lifted linear model with an optional constant disturbance.

    Args:
        C: ``(n_y, n_b)`` output map.
        process_noise: ``(n_b, n_b)`` Q of z.
        measurement_noise: ``(n_y, n_y)`` R, positive definite.
        disturbance_noise: ``(n_y, n_y)`` Q_d of the disturbance d, or None for a
            filter without d.
        disturbance_injection: ``(n_b, n_y)`` E, how d moves z each step (default
            ``C^+``, the QP's).

    Attributes:
        gain_: ``(n_b + n_d, n_y)`` the Kalman gain of the last update.
        innovation_nis_: the last update's normalised innovation squared
            ``nu^T S^-1 nu`` (chi-square with n_y degrees of freedom when the model
            and the noise covariances are right) [1].
    """

    def __init__(
        self,
        C: FloatArray,
        process_noise: FloatArray,
        measurement_noise: FloatArray,
        disturbance_noise: FloatArray | None = None,
        disturbance_injection: FloatArray | None = None,
    ) -> None:
        self.C = np.asarray(C, dtype=np.float64)
        n_y, n_b = self.C.shape
        self.R = np.asarray(measurement_noise, dtype=np.float64)
        Q = np.asarray(process_noise, dtype=np.float64)
        if Q.shape != (n_b, n_b) or self.R.shape != (n_y, n_y):
            raise ValueError(
                f"Q must be ({n_b}, {n_b}) and R ({n_y}, {n_y}) for C {self.C.shape}; "
                f"got {Q.shape} and {self.R.shape}"
            )
        self.n_d = 0 if disturbance_noise is None else n_y
        n = n_b + self.n_d
        self.Q = np.zeros((n, n))
        self.Q[:n_b, :n_b] = Q
        self.H = np.zeros((n_y, n))
        self.H[:, :n_b] = self.C
        self.E: FloatArray = np.zeros((n_b, self.n_d))
        if disturbance_noise is not None:
            self.Q[n_b:, n_b:] = disturbance_noise
            injection = (
                np.linalg.pinv(self.C) if disturbance_injection is None else disturbance_injection
            )
            self.E = np.asarray(injection, dtype=np.float64)
        self.gain_ = np.zeros((n, n_y))
        self.innovation_nis_ = 0.0
        self._state: _FilterState | None = None

    @property
    def n_states(self) -> int:
        """Length of the augmented state [z; d]."""
        return self.H.shape[1]

    def start(
        self, z0: FloatArray, covariance: FloatArray, disturbance_covariance: FloatArray | None
    ) -> None:
        """Start at ``z0`` ``(n_b,)`` with covariance ``(n_b, n_b)`` (and d = 0 with
        ``disturbance_covariance`` ``(n_y, n_y)`` when the filter has d)."""
        n_b = self.C.shape[1]
        x = np.zeros(self.n_states)
        x[:n_b] = z0
        P = np.zeros((self.n_states, self.n_states))
        P[:n_b, :n_b] = covariance
        if self.n_d:
            if disturbance_covariance is None:
                raise ValueError("this filter has a disturbance: give its start covariance")
            P[n_b:, n_b:] = disturbance_covariance
        self._state = _FilterState(x, P)

    def step(self, y: FloatArray, A: FloatArray, B: FloatArray, u: FloatArray) -> FloatArray:
        """Predict with ``(A, B)`` and the applied input ``u`` (physical units), then
        update with the measurement ``y`` ``(n_y,)``; returns the state [z; d]."""
        if self._state is None:
            raise RuntimeError("start() the filter before its first step")
        n_b = self.C.shape[1]
        x, P = self._state.x, self._state.P
        F = np.eye(self.n_states)
        F[:n_b, :n_b] = A
        F[:n_b, n_b:] = self.E
        x = F @ x
        x[:n_b] += B @ u
        P = F @ P @ F.T + self.Q
        S = scipy.linalg.cho_factor(self.H @ P @ self.H.T + self.R)
        K = scipy.linalg.cho_solve(S, self.H @ P).T
        innovation = np.asarray(y, dtype=np.float64) - self.H @ x
        self.innovation_nis_ = float(innovation @ scipy.linalg.cho_solve(S, innovation))
        x = x + K @ innovation
        I_KH = np.eye(self.n_states) - K @ self.H
        P = I_KH @ P @ I_KH.T + K @ self.R @ K.T
        self._state = _FilterState(x, 0.5 * (P + P.T))
        self.gain_ = K
        return x

    @property
    def state(self) -> FloatArray:
        """The current [z; d] estimate."""
        if self._state is None:
            raise RuntimeError("the filter has not started")
        return self._state.x

    @property
    def covariance(self) -> FloatArray:
        """The current covariance of [z; d]."""
        if self._state is None:
            raise RuntimeError("the filter has not started")
        return self._state.P


def lift_sensitivity(lift: Callable[[FloatArray], FloatArray], y: FloatArray) -> FloatArray:
    """``(n_b, n_y)`` dz/dy of a lift at a history that repeats ``y`` (an episode's
    start), by central differences."""
    y = np.asarray(y, dtype=np.float64)
    columns = []
    for j in range(y.size):
        step = np.zeros_like(y)
        step[j] = DIFFERENCE_STEP
        columns.append((lift(y + step) - lift(y - step)) / (2 * DIFFERENCE_STEP))
    return np.stack(columns, axis=1)


class LiftedStateEstimator:
    """One :class:`LiftedKalmanFilter` per env of an agent, restarted each episode.

    Args:
        model: the identified model (Q from its residuals).
        outputs: the agent's observation-to-output map ``(n, 118) -> (n, n_y)``.
        lift: the lifted state of an episode's start from its first outputs
            ``(n_y,) -> (n_b,)`` (the agent's delay coordinates all at y_0).
        std_m: the sensor model's ``observation_noise_std`` sigma [m], > 0.
        length_m: the arm's length [m] (orientation noise sigma / L).
        disturbance_gain: g of the disturbance random walk (0: no disturbance states).
        process_noise_scale: multiplies the recorded Q [1].
        innovation_gate: probability p of the chi-square(n_y) quantile that the
            last innovation must exceed for :meth:`unexplained` (None: always True).
    """

    def __init__(
        self,
        model: KoopmanModel,
        outputs: Callable[[FloatArray], FloatArray],
        lift: Callable[[FloatArray], FloatArray],
        std_m: float,
        length_m: float,
        disturbance_gain: float,
        process_noise_scale: float = 1.0,
        innovation_gate: float | None = None,
    ) -> None:
        if not std_m > 0:
            raise ValueError(f"the Kalman filter needs a sensor noise std > 0 [m], got {std_m!r}")
        assert model.C_ is not None
        self.C = model.C_
        self.Q = process_noise_covariance(model, process_noise_scale)
        self._regressed = np.array([i for i, s in enumerate(model.observable.shifts) if s is None])
        self._outputs, self._lift = outputs, lift
        self.std_m, self.length_m = float(std_m), float(length_m)
        self.disturbance_gain = float(disturbance_gain)
        disturbance_noise(self.disturbance_gain, np.eye(1))  # the gain's range, now
        self.gate = None
        if innovation_gate is not None:
            self.gate = float(scipy.stats.chi2.ppf(innovation_gate, self.C.shape[0]))
        self.filters: dict[int, LiftedKalmanFilter] = {}

    def data_weight(self, env_index: int) -> float:
        """``sigma_0^2 / (sigma_0^2 + sigma_f^2)`` in (0, 1]: how much of the noise-free
        data quality env ``env_index``'s filtered states keep, with sigma_0^2 the mean
        identification residual variance of the regressed rows (Q) and sigma_f^2 the
        mean posterior variance of the filtered state on them (P). The adaptive agents
        bound their parameter covariance by ``max_trace`` times it: the same absolute
        parameter uncertainty as on noise-free data, so the gain falls as noise rises."""
        kalman = self.filters.get(env_index)
        if kalman is None:
            return 1.0
        rows = self._regressed
        noise_free = float(np.mean(np.diag(self.Q)[rows]))
        filtered = float(np.mean(np.diag(kalman.covariance)[rows]))
        return noise_free / (noise_free + filtered) if noise_free > 0 else 1.0

    def unexplained(self, env_index: int) -> bool:
        """True when env ``env_index``'s last innovation is more than the sensor noise
        and the model's residuals explain (its normalised innovation squared beyond the
        gate's chi-square quantile): a transition the adaptive agents learn from."""
        kalman = self.filters.get(env_index)
        if self.gate is None or kalman is None:
            return True
        return kalman.innovation_nis_ > self.gate

    def reset(self) -> None:
        """Forget every env's filter (each restarts at its next observation)."""
        self.filters.clear()

    def step(
        self,
        env_index: int,
        observation: FloatArray,
        y: FloatArray,
        z_measured: FloatArray,
        u: FloatArray,
        A: FloatArray,
        B: FloatArray,
        start: bool,
    ) -> tuple[FloatArray, FloatArray | None]:
        """The filtered ``(z, d)`` of env ``env_index`` after measurement ``y``.

        Args:
            observation: ``(118,)`` the sensed observation (linearisation point of R
                at an episode's start).
            y: ``(n_y,)`` its outputs; z_measured: ``(n_b,)`` their lift (the start).
            u: ``(m,)`` the input applied over the last step [N*m/m].
            A, B: the model the last step is predicted with.
            start: a new episode (the filter restarts at ``z_measured``).

        Returns:
            The filtered lifted state ``(n_b,)`` and the disturbance ``(n_y,)`` (None
            without disturbance states).
        """
        kalman = self.filters.get(env_index)
        n_b = self.C.shape[1]
        if start or kalman is None:
            R = measurement_covariance(self._outputs, observation, self.std_m, self.length_m)
            Q_d = P_d = None
            if self.disturbance_gain > 0:
                Q_d, P_d = disturbance_noise(self.disturbance_gain, R)
            kalman = LiftedKalmanFilter(self.C, self.Q, R, Q_d)
            J = lift_sensitivity(self._lift, y)
            kalman.start(z_measured, J @ R @ J.T, P_d)
            self.filters[env_index] = kalman
            x = kalman.state
        else:
            x = kalman.step(y, A, B, u)
        return x[:n_b].copy(), (x[n_b:].copy() if kalman.n_d else None)

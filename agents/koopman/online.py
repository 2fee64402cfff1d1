"""Online identification: recursive least squares on the regressed rows of ``[A B]``.

The EDMD fit (:mod:`agents.koopman.edmd`) solves ``theta = argmin sum_k ||t_k - theta
x_k||^2`` once, offline, with regressors ``x_k = [z_k; u_k]`` and targets ``t_k`` the
regressed features of ``z_{k+1}``. :class:`RecursiveLeastSquares` keeps solving it as
transitions arrive, with rank-one updates (Zhang & Rowley's online DMD; O(n^2) per
step for n regressors), exponential forgetting ``lambda`` and a prior at the offline
model::

    theta_k = argmin_theta  sum_{i <= k} lambda^{k-i} ||t_i - theta x_i||^2
                            + lambda^k tr((theta - theta_0) S P_0^{-1} S (theta - theta_0)^T)

The regressors are scaled by fixed per-regressor scales ``s`` before the update
(``S = diag(1 / s)``) so that positions in m and torques in N*m/m condition alike;
``P`` is the covariance of the scaled problem.

Safeguards for a controller that holds a set point (low excitation), where plain
forgetting divides ``P`` by ``lambda`` every step along directions the data no longer
excite and the gain winds up:

- an error dead-zone: no update while the prediction error's norm is below
  ``dead_zone`` (nothing to learn from what the model already predicts);
- a bounded covariance: after each update ``trace(P)`` is scaled back to at most
  ``max_trace`` (constant-trace normalisation), which caps the gain in every direction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class RLSSettings:
    """Settings of :class:`RecursiveLeastSquares`.

    Attributes:
        forgetting: lambda in (0, 1]; 1 keeps every transition (no forgetting), 0.99
            has a memory of about 100 steps (1 s at Ts = 0.01 s).
        prior_variance: P_0 = prior_variance * I on the scaled regressors; small
            values trust the offline model, large ones let the first transitions
            override it.
        dead_zone: prediction-error norm below which a transition is skipped (units
            of the targets, m for positions); 0 updates on every transition.
        max_trace: upper bound on trace(P) (None: unbounded).
        bound_before_update: apply the bound before each update as well as after it,
            so the prior ``P_0`` never meets a transition unbounded (the adaptive
            agents' ``bound_prior_under_noise``: one noisy transition must not
            override the offline model).
    """

    forgetting: float = 1.0
    prior_variance: float = 1.0
    dead_zone: float = 0.0
    max_trace: float | None = None
    bound_before_update: bool = False

    def __post_init__(self) -> None:
        if not 0.0 < self.forgetting <= 1.0:
            raise ValueError(f"forgetting must be in (0, 1], got {self.forgetting}")
        if not (np.isfinite(self.prior_variance) and self.prior_variance > 0):
            raise ValueError(f"prior_variance must be > 0, got {self.prior_variance}")
        if not (np.isfinite(self.dead_zone) and self.dead_zone >= 0):
            raise ValueError(f"dead_zone must be >= 0, got {self.dead_zone}")
        if self.max_trace is not None and not (np.isfinite(self.max_trace) and self.max_trace > 0):
            raise ValueError(f"max_trace must be > 0 or None, got {self.max_trace}")


class RecursiveLeastSquares:
    """Rank-one recursive least squares for ``t ~ theta x`` (all target rows share x).

    Args:
        theta0: ``(n_targets, n_regressors)`` prior coefficients (the offline fit).
        scales: ``(n_regressors,)`` positive regressor scales (typical magnitudes).
        settings: forgetting, prior and safeguards.

    Attributes:
        theta_: ``(n_targets, n_regressors)`` current coefficients (physical units).
        n_updates: transitions that changed the estimate.
        n_skipped: transitions inside the dead-zone.
    """

    def __init__(
        self, theta0: FloatArray, scales: FloatArray, settings: RLSSettings | None = None
    ) -> None:
        theta0 = np.asarray(theta0, dtype=np.float64)
        scales = np.asarray(scales, dtype=np.float64)
        if theta0.ndim != 2:
            raise ValueError(f"theta0 must be (n_targets, n_regressors), got {theta0.shape}")
        if scales.shape != (theta0.shape[1],) or not (scales > 0).all():
            raise ValueError(
                f"scales must be ({theta0.shape[1]},) positive values, got shape {scales.shape}"
            )
        self.settings = RLSSettings() if settings is None else settings
        self._scales = scales
        self._theta0 = theta0.copy()
        self.reset()

    def reset(self) -> None:
        """Back to the prior: ``theta = theta0``, ``P = P_0``, counters zero."""
        n = self._theta0.shape[1]
        self._theta_scaled = self._theta0 * self._scales  # theta x = (theta s) (x / s)
        self.covariance_ = np.eye(n) * self.settings.prior_variance
        self.n_updates = 0
        self.n_skipped = 0

    @property
    def theta_(self) -> FloatArray:
        return self._theta_scaled / self._scales

    def predict(self, x: FloatArray) -> FloatArray:
        """Targets the current estimate predicts for regressors ``x`` (n_regressors,)."""
        return self._theta_scaled @ (np.asarray(x, dtype=np.float64) / self._scales)

    def update(self, x: FloatArray, target: FloatArray, trace_scale: float = 1.0) -> bool:
        """Take one transition into the estimate.

        Args:
            x: ``(n_regressors,)`` regressors ``[z_k; u_k]``.
            target: ``(n_targets,)`` the observed regressed features of ``z_{k+1}``.
            trace_scale: multiplies ``max_trace`` for this update, in (0, 1] (the
                adaptive agents' noise weighting, :mod:`agents.mpc.estimation`).

        Returns:
            True if the estimate changed (False inside the dead-zone).
        """
        settings = self.settings
        if settings.bound_before_update and settings.max_trace is not None:
            self.bound_trace(settings.max_trace * trace_scale)
        scaled = np.asarray(x, dtype=np.float64) / self._scales
        error = np.asarray(target, dtype=np.float64) - self._theta_scaled @ scaled
        if settings.dead_zone > 0 and float(np.linalg.norm(error)) <= settings.dead_zone:
            self.n_skipped += 1
            return False
        lam = settings.forgetting
        p = self.covariance_
        px = p @ scaled
        gain = px / (lam + scaled @ px)
        self._theta_scaled += np.outer(error, gain)
        p = p - np.outer(gain, px)
        if lam < 1.0:
            p /= lam
        p = 0.5 * (p + p.T)  # keep it symmetric against round-off
        self.covariance_ = p
        if settings.max_trace is not None:
            self.bound_trace(settings.max_trace * trace_scale)
        self.n_updates += 1
        return True

    def bound_trace(self, bound: float) -> None:
        """Scale the covariance so that ``trace(P) <= bound`` (a no-op below it): the
        constant-trace normalisation, which caps the gain in every direction."""
        trace = float(np.trace(self.covariance_))
        if trace > bound:
            self.covariance_ = self.covariance_ * (bound / trace)

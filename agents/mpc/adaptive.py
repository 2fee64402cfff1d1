"""Adaptive Koopman-MPC: the model keeps learning from the transitions it sees.

The lift and the identified model stay; each env gets its own copy of ``[A B]`` whose
regressed rows (the features that are not exact shifts) recursive least squares
(:mod:`agents.koopman.online`) updates from every observed transition
``(z_{k-1}, u_{k-1}) -> z_k``. The condensed QP follows the model: it is rebuilt from
the current copy every ``recondense_every`` control steps (the controller hands the
new solver its last solution as the warm start, and keeps the fallback on a failed
solve). ``reset()`` and ``episode_start``
restore the identified model.

Why: a global linear model, stable everywhere, cannot represent a local instability
such as the paper's tip target (``results/tip_target_stability.md``); a model
re-fitted on the transitions around the current shape can, and a feedback controller
with a locally right model can hold an open-loop-unstable equilibrium.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from agents.koopman.edmd import KoopmanModel
from agents.koopman.online import RecursiveLeastSquares, RLSSettings
from agents.mpc.agent import FloatArray, KoopmanMPCAgent, _History
from agents.mpc.qp import CondensedMPC, MPCController
from agents.mpc.settings import MPCSettings
from agents.mpc.strain_agent import StrainKoopmanMPCAgent


@dataclass
class _OnlineModel:
    """One env's adapted ``[A B]`` and the estimator behind its regressed rows."""

    A: FloatArray
    B: FloatArray
    rls: RecursiveLeastSquares
    steps_since_condense: int = 0
    changed: bool = False


class AdaptiveMixin:
    """Online model updates for a :class:`KoopmanMPCAgent` (mixed in before it): the
    base agent's ``_transition``, ``_problem`` and ``_model_changed`` hooks answer from
    each env's adapted model."""

    model: KoopmanModel
    settings: MPCSettings
    max_torque_density: float
    _controllers: dict[int, MPCController]
    _retire: Callable[[MPCController], None]
    _condense: Callable[[FloatArray, FloatArray, tuple[int, ...]], CondensedMPC]

    def _init_adaptation(self) -> None:
        model = self.model
        shifts = model.observable.shifts
        self._regressed = np.array([i for i, s in enumerate(shifts) if s is None], dtype=int)
        nb = model.n_features
        # regressor scales: inputs (lifted u_{k-1} and u_k) in N*m/m, the rest O(1)
        scales = np.ones(nb + model.n_inputs)
        for i, shift in enumerate(shifts):
            if shift is not None and shift.kind == "input":
                scales[i] = self.max_torque_density
        scales[nb:] = self.max_torque_density
        self._regressor_scales = scales
        s = self.settings.adaptation
        self._rls_settings = RLSSettings(
            forgetting=s.forgetting,
            prior_variance=s.prior_variance,
            dead_zone=s.dead_zone,
            max_trace=s.max_trace,
            # only with the Kalman filter: the prior the noise-free tip hold needs stays
            bound_before_update=s.bound_prior_under_noise
            and getattr(self, "estimator", None) is not None,
        )
        self._online: dict[int, _OnlineModel] = {}

    def _online_model(self, env_index: int) -> _OnlineModel:
        online = self._online.get(env_index)
        if online is None:
            A, B = self.model.A_, self.model.B_
            assert A is not None and B is not None
            theta0 = np.concatenate([A[self._regressed], B[self._regressed]], axis=1)
            online = _OnlineModel(
                A=A.copy(),
                B=B.copy(),
                rls=RecursiveLeastSquares(theta0, self._regressor_scales, self._rls_settings),
            )
            self._online[env_index] = online
        return online

    def reset(self) -> None:
        """Forget every env's history and restore the identified model."""
        super().reset()  # type: ignore[misc]
        self._online.clear()
        for controller in self._controllers.values():
            self._retire(controller)
        self._controllers.clear()

    def _update_history(
        self, env_index: int, y: FloatArray, previous_action: FloatArray, start: bool
    ) -> _History:
        if start and env_index in self._online:
            # a new episode starts from the identified model
            self._online.pop(env_index)
            controller = self._controllers.pop(env_index, None)
            if controller is not None:
                self._retire(controller)
        history: _History = super()._update_history(  # type: ignore[misc]
            env_index, y, previous_action, start
        )
        return history

    def _update_disturbance(
        self,
        env_index: int,
        history: _History,
        z0: FloatArray,
        y: FloatArray,
        previous_action: FloatArray,
    ) -> FloatArray | None:
        """Learn from the transition ``(z_{k-1}, u_{k-1}) -> z_k``, then the offset-free
        estimate (on the adapted model). With the Kalman filter (``estimator``) the
        states are the filtered ones and the covariance bound shrinks with their noise
        (``LiftedStateEstimator.data_weight``), before the update as well as after it
        (``AdaptationSettings.bound_prior_under_noise``); with its innovation gate only
        a transition whose innovation the noise does not explain is learnt
        (``LiftedStateEstimator.unexplained``)."""
        online = self._online_model(env_index)
        online.steps_since_condense += 1
        estimator = getattr(self, "estimator", None)  # the Kalman filter's gate, if any
        learn = estimator is None or estimator.unexplained(env_index)
        if history.lifted is not None and learn:
            u_prev = previous_action * self.max_torque_density
            x = np.concatenate([history.lifted, u_prev])
            weight = 1.0 if estimator is None else estimator.data_weight(env_index)
            if online.rls.update(x, np.asarray(z0)[self._regressed], weight):
                theta = online.rls.theta_
                nb = online.A.shape[0]
                online.A[self._regressed] = theta[:, :nb]
                online.B[self._regressed] = theta[:, nb:]
                online.changed = True
        disturbance: FloatArray | None = super()._update_disturbance(  # type: ignore[misc]
            env_index, history, z0, y, previous_action
        )
        return disturbance

    def _transition(self, env_index: int) -> tuple[FloatArray, FloatArray]:
        online = self._online_model(env_index)
        return online.A, online.B

    def _model_changed(self, env_index: int) -> bool:
        """Re-condense every ``recondense_every`` control steps once the model has changed."""
        online = self._online_model(env_index)
        return (
            online.changed
            and online.steps_since_condense >= self.settings.adaptation.recondense_every
        )

    def _problem(self, env_index: int, tracked: tuple[int, ...]) -> CondensedMPC:
        """A QP of the env's own adapted model (never shared between envs)."""
        online = self._online_model(env_index)
        online.steps_since_condense = 0
        online.changed = False
        return self._condense(online.A, online.B, tracked)


class AdaptiveKoopmanMPCAgent(AdaptiveMixin, KoopmanMPCAgent):
    """:class:`KoopmanMPCAgent` (the paper's lift) with online model updates."""

    def __init__(self, model: KoopmanModel, settings: MPCSettings | None = None) -> None:
        super().__init__(model, settings)
        self._init_adaptation()


class AdaptiveStrainKoopmanMPCAgent(AdaptiveMixin, StrainKoopmanMPCAgent):
    """:class:`StrainKoopmanMPCAgent` with online model updates."""

    def __init__(self, model: KoopmanModel, settings: MPCSettings | None = None) -> None:
        super().__init__(model, settings)
        self._init_adaptation()

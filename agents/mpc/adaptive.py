"""Adaptive Koopman-MPC: the model keeps learning from the transitions it sees.

The lift and the identified model stay; each env gets its own copy of ``[A B]`` whose
regressed rows (the features that are not exact shifts) recursive least squares
(:mod:`agents.koopman.online`) updates from every observed transition
``(z_{k-1}, u_{k-1}) -> z_k``. The condensed QP follows the model: it is rebuilt from
the current copy every ``recondense_every`` control steps (the OSQP solver keeps its
warm start and the fallback on a failed solve). ``reset()`` and ``episode_start``
restore the identified model.

Why: a global linear model, stable everywhere, cannot represent a local instability
such as the paper's tip target (``results/tip_target_stability.md``); a model
re-fitted on the transitions around the current shape can, and a feedback controller
with a locally right model can hold an open-loop-unstable equilibrium.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from agents.koopman.edmd import KoopmanModel
from agents.koopman.online import RecursiveLeastSquares, RLSSettings
from agents.mpc.agent import TIP_OUTPUTS, FloatArray, KoopmanMPCAgent, _History
from agents.mpc.qp import CondensedMPC, MPCController, make_solver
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
    """Online model updates for a :class:`KoopmanMPCAgent` (mixed in before it)."""

    model: KoopmanModel
    settings: MPCSettings
    max_torque_density: float
    disturbance_gain: float
    _histories: dict[int, _History]
    _controllers: dict[int, MPCController]
    _retired_times: list[float]
    _retired_counts: list[int]

    def _retire(self, controller: MPCController) -> None:
        """Keep a dropped controller's solve statistics."""
        self._retired_times.extend(controller.solve_times_s)
        self._retired_counts[0] += controller.n_solves
        self._retired_counts[1] += controller.n_failures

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
        s = self.settings
        self._rls_settings = RLSSettings(
            forgetting=s.adaptation_forgetting,
            prior_variance=s.adaptation_prior_variance,
            dead_zone=s.adaptation_dead_zone,
            max_trace=s.adaptation_max_trace,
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
        # predict() calls _update_disturbance for this env next (it gets no index)
        self._current_env = env_index
        return history

    def _update_disturbance(
        self, history: _History, z0: FloatArray, y: FloatArray, previous_action: FloatArray
    ) -> FloatArray | None:
        """Learn from the transition ``(z_{k-1}, u_{k-1}) -> z_k``, then the offset-free
        estimate (on the adapted model)."""
        online = self._online_model(self._current_env)
        u_prev = previous_action * self.max_torque_density
        if history.lifted is not None:
            x = np.concatenate([history.lifted, u_prev])
            if online.rls.update(x, np.asarray(z0)[self._regressed]):
                theta = online.rls.theta_
                nb = online.A.shape[0]
                online.A[self._regressed] = theta[:, :nb]
                online.B[self._regressed] = theta[:, nb:]
                online.changed = True
        gain = self.disturbance_gain
        if gain == 0:
            history.lifted = np.asarray(z0, dtype=np.float64)
            return None
        C = self.model.C_
        assert C is not None
        if history.lifted is None or history.disturbance is None:
            history.disturbance = np.zeros(C.shape[0])
        else:
            predicted = C @ (online.A @ history.lifted + online.B @ u_prev)
            history.disturbance = history.disturbance + gain * (y - predicted - history.disturbance)
        history.lifted = np.asarray(z0, dtype=np.float64)
        return history.disturbance

    def _controller(self, env_index: int, tracked: tuple[int, ...]) -> MPCController:
        """The env's controller, re-condensed from its adapted model every
        ``recondense_every`` steps once the model has changed."""
        online = self._online_model(env_index)
        controller = self._controllers.get(env_index)
        online.steps_since_condense += 1
        same_task = controller is not None and controller.problem.tracked_outputs == tracked
        stale = online.changed and online.steps_since_condense >= self.settings.recondense_every
        if controller is not None and same_task and not stale:
            return controller
        settings = self.settings
        if tracked == TIP_OUTPUTS:
            settings = replace(settings, input_weight=settings.tip_input_weight)
        C = self.model.C_
        assert C is not None
        problem = CondensedMPC(online.A, online.B, C, tracked, settings, self.max_torque_density)
        online.steps_since_condense = 0
        online.changed = False
        solver = make_solver(problem, self.settings)
        if controller is not None and same_task:
            controller.rebuild(problem, solver)  # keeps the warm start and the stats
            return controller
        if controller is not None:  # the task changed for this env: keep its stats
            self._retire(controller)
        controller = MPCController(problem, solver)
        self._controllers[env_index] = controller
        return controller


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


def adaptive_agent(model: KoopmanModel, settings: MPCSettings, **_: Any) -> KoopmanMPCAgent:
    """The adaptive variant for a model file's lift."""
    if model.metadata.get("lift") == "strain":
        return AdaptiveStrainKoopmanMPCAgent(model, settings)
    return AdaptiveKoopmanMPCAgent(model, settings)

"""Settings of the Koopman MPC (one frozen dataclass, validated on construction)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any


@dataclass(frozen=True)
class MPCSettings:
    """Weights, horizon and solver options of :class:`~agents.mpc.agent.KoopmanMPCAgent`.

    The QP works in normalised action units v in [-1, 1] (torque density
    ``v * max_torque_density`` [N*m/m]); position errors are in metres. Cost::

        sum_{i=1..Nh} w_i * tracking_weight * ||y_i - r||^2               [m^2]
        + input_weight      * sum_i ||v_i||^2
        + input_rate_weight * sum_i ||v_i - v_{i-1}||^2   (v_{-1} = last commanded action)
        + null_input_weight * sum_i ||P_null v_i||^2

    with ``w_Nh = terminal_weight_factor`` and 1 otherwise. ``P_null`` projects onto
    input directions that do not move the tracked points at the end of the horizon
    (non-trivial for the tip task: 10 inputs, 3 tracked coordinates); without it those
    directions drift where the model is wrong.

    Attributes:
        horizon: prediction horizon Nh [control steps].
        tracking_weight: Q [1/m^2], scalar, same for every tracked coordinate.
        input_weight: R on normalised actions; keep tiny (large R leaves offsets).
        tip_input_weight: R used instead when only the tip is tracked: 3 tracked
            coordinates leave 7 input directions free, and a 26 cm tip target drifted
            7 cm away at 1e-6 as the free directions wandered where the position model
            is wrong; 1e-4 kept every reachable tip target within 4 mm (at the cost of
            that small offset).
        input_rate_weight: penalty on action changes, including the change from the
            last commanded action; stops bang-bang chatter once converged. Weights are
            per normalised action, so their effect scales with max_torque_density^2;
            0.1 was tuned at 1000 N*m/m on the 10-element arm (1e-4 and 1e-3 let the
            loop go unstable or chatter after about 0.4 s; 0.1 holds 0.1 mm).
        null_input_weight: penalty on the input components that do not affect the
            tracked points (see above).
        terminal_weight_factor: multiplies the tracking weight at step Nh.
        solver: ``"osqp"`` (used directly: set up once, warm started) or any
            ``qpsolvers`` solver name such as ``"proxqp"``, ``"quadprog"``, ``"daqp"``.
        max_torque_density: action scale [N*m/m]; ``None`` takes it from the model's
            metadata (recorded at fit time) and fails if that is missing too.
        eps_abs: OSQP absolute tolerance, on the cost normalised to unit mean Hessian
            diagonal. With the shifted warm start the iterations carry over between
            steps, so 1e-3 reaches the same closed-loop error as 1e-4 at a third of
            the time (about 5 instead of 20 iterations per step).
        eps_rel: OSQP relative tolerance.
        max_iter: OSQP iteration limit; hitting it counts as a solver failure.
        check_termination: OSQP checks convergence every this many iterations (its
            default 25 makes every warm-started solve cost at least 25 iterations,
            about 1.3 ms at this size; 5 gives about 0.5 ms).
        disturbance_gain: offset-free MPC, in [0, 1] (0: off). Each step the model's
            one-step output prediction error ``y_k - C (A z_{k-1} + B u_{k-1})``
            updates a constant disturbance estimate ``d += g (error - d)``, and the QP
            predicts with ``d`` added to every step's output (see :mod:`agents.mpc.qp`).
            Where the model's steady state is wrong, this moves the closed loop's
            equilibrium onto the measured target instead of the model's. ``None``: the
            agent's default, 0 for the paper's lift (the paper's MPC) and 0.3 for the
            strain lift (C/S/U final error 0.06/0.17/0.33 cm without it, 0.02/0.00/0.01
            cm with it).
        polish: OSQP solution polishing (more accurate, slower).
        warm_start: start each solve from the previous solution shifted one step.
        adaptation_forgetting: adaptive agents only (:mod:`agents.mpc.adaptive`): the
            recursive least squares' forgetting factor (memory about 1 / (1 - lambda)
            steps). Measured on the paper's tip target with the strain lift (50
            elements, 10 s), one setting at a time from forgetting 0.99, prior variance
            1, trace bound 100 and re-condensing every 10 steps: that start reached 1 cm
            at 5.3 s and lost it again (4.6 cm at 10 s); forgetting 0.95 / 0.999 reached
            1 cm at 3.9 s / 4.8 s and ended at 0.05 / 0.10 cm.
        adaptation_prior_variance: the covariance P_0 = variance * I of the prior (the
            identified model) on the scaled regressors. 1e-2 / 1e2 / 1e3 / 1e4 reached
            1 cm at 2.25 / 2.43 / 2.46 / 2.35 s; from 1e2 up the error then stayed below
            1 cm to 10 s (final 0.05-0.07 cm).
        adaptation_dead_zone: skip transitions whose one-step prediction error (norm
            over the regressed features) is below this; 0 learns from every step.
        adaptation_max_trace: bound on trace(P) after each update (constant-trace
            normalisation against covariance wind-up under low excitation; None:
            unbounded). With prior 1e2, unbounded reached 1 cm only at 6.2 s. 10 (the
            default) against 100, strain lift with the delay estimate, 3 s, C / S / U /
            held-out target 0 / tip [cm]: nominal 0.01 / 0.02 / 0.00 / 0.00 / 0.46
            against 0.06 / 0.05 / 0.09 / 0.00 / 0.54; with 1 mm position noise 0.60 /
            0.50 / 0.29 / 0.44 / 10 against 1.18 / 0.60 / 2.71 / 0.18 / 41. 1 was
            slower on the tip (3.0 cm at 3 s).
        observation_filter_gain: the agent's observation estimator, a first-order
            filter ``x_hat += g (x - x_hat)`` on the sensed observation (not the previous
            action) before the lift; 1 is no filter. None: the agent's default, 1 for
            every agent: the lag is a dynamics the model does not have, and where it
            helps under noise it hurts some target on the nominal arm (fixed strain
            agent, held-out target 160: 0.35 cm unfiltered, 0.72 at g = 0.5, 1.80 at
            0.7). Measured with
            ``python examples/noise_filter.py`` (C / U / held-out target 0, 3 s, final
            error [cm]): with 1 mm position noise the adaptive strain agent goes from
            1.18 / 2.71 / 0.18 unfiltered to 0.07 / 0.15 / 0.11 at g = 0.25; with 5 mm
            from 61 / 49 / 4.5 to 3.3 / 1.7 / 0.96. The fixed strain agent prefers 0.5
            (5 mm: 1.74 / 2.27 / 1.35 -> 1.00 / 0.76 / 1.05) and loses at 0.25 (3-7 cm):
            the lag is a dynamics its fixed model does not have.
        action_delay_steps: the actuation delay k [control steps] the agent compensates
            (:mod:`agents.mpc.latency`): its model pairs each transition with the
            command sent k steps earlier, and the QP plans from the Smith prediction
            k steps ahead. 0 (the default): commands act at once, the paper's MPC.
            While the delay is estimated (``max_action_delay_steps`` > 0, the strain
            agents' default) this is only the starting guess: pass
            ``max_action_delay_steps=0`` to fix a measured latency.
        max_action_delay_steps: estimate the delay per episode in ``0 .. max`` from
            the model's one-step prediction errors instead (0: use
            ``action_delay_steps``). None: the agent's default (0 for the paper's lift,
            the paper's MPC; 3 for the strain agents,
            :data:`~agents.mpc.strain_agent.MAX_ACTION_DELAY_STEPS`).
        recondense_every: rebuild the condensed QP from the adapted model every this
            many control steps (each rebuild is a Hessian and an OSQP set-up). With
            prior 1e2: every 1 / 5 / 10 steps reached 1 cm at 6.8 / 2.5 / 2.4 s.
    """

    horizon: int = 25
    tracking_weight: float = 1.0
    input_weight: float = 1e-6
    input_rate_weight: float = 0.1
    tip_input_weight: float = 1e-4
    null_input_weight: float = 1.0
    terminal_weight_factor: float = 1.0
    solver: str = "osqp"
    max_torque_density: float | None = None
    eps_abs: float = 1e-3
    eps_rel: float = 1e-3
    max_iter: int = 4000
    check_termination: int = 5
    disturbance_gain: float | None = None
    adaptation_forgetting: float = 0.99
    adaptation_prior_variance: float = 1.0e4
    adaptation_dead_zone: float = 0.0
    adaptation_max_trace: float | None = 10.0
    recondense_every: int = 10
    observation_filter_gain: float | None = None
    action_delay_steps: int = 0
    max_action_delay_steps: int | None = None
    polish: bool = False
    warm_start: bool = True

    def __post_init__(self) -> None:
        _check_int("horizon", self.horizon, low=1)
        _check_int("max_iter", self.max_iter, low=1)
        _check_int("check_termination", self.check_termination, low=1)
        _check_float("tracking_weight", self.tracking_weight, strictly_positive=True)
        for name in (
            "input_weight",
            "tip_input_weight",
            "input_rate_weight",
            "null_input_weight",
            "terminal_weight_factor",
        ):
            _check_float(name, getattr(self, name), strictly_positive=False)
        if self.input_weight == 0 and self.input_rate_weight == 0:
            raise ValueError(
                "input_weight and input_rate_weight are both 0: the QP Hessian may be singular"
            )
        if self.disturbance_gain is not None:
            _check_float("disturbance_gain", self.disturbance_gain, strictly_positive=False)
        if self.disturbance_gain is not None and self.disturbance_gain > 1:
            raise ValueError(f"disturbance_gain must be in [0, 1], got {self.disturbance_gain!r}")
        if not (0.0 < self.adaptation_forgetting <= 1.0):
            raise ValueError(
                f"adaptation_forgetting must be in (0, 1], got {self.adaptation_forgetting!r}"
            )
        _check_float("adaptation_prior_variance", self.adaptation_prior_variance, True)
        _check_float("adaptation_dead_zone", self.adaptation_dead_zone, False)
        if self.adaptation_max_trace is not None:
            _check_float("adaptation_max_trace", self.adaptation_max_trace, True)
        _check_int("recondense_every", self.recondense_every, low=1)
        _check_int("action_delay_steps", self.action_delay_steps, low=0)
        if self.max_action_delay_steps is not None:
            _check_int("max_action_delay_steps", self.max_action_delay_steps, low=0)
            if 0 < self.max_action_delay_steps < self.action_delay_steps:
                raise ValueError(
                    f"action_delay_steps {self.action_delay_steps} is outside the estimated "
                    f"range 0..{self.max_action_delay_steps} (max_action_delay_steps)"
                )
        if self.observation_filter_gain is not None and not (
            isinstance(self.observation_filter_gain, (int, float))
            and 0.0 < self.observation_filter_gain <= 1.0
        ):
            raise ValueError(
                f"observation_filter_gain must be in (0, 1], got {self.observation_filter_gain!r}"
            )
        for name in ("eps_abs", "eps_rel"):
            _check_float(name, getattr(self, name), strictly_positive=True)
        if self.max_torque_density is not None:
            _check_float("max_torque_density", self.max_torque_density, strictly_positive=True)
        if not isinstance(self.solver, str) or not self.solver:
            raise ValueError(f"solver must be a non-empty solver name, got {self.solver!r}")
        for name in ("polish", "warm_start"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")

    def with_overrides(self, **overrides: Any) -> MPCSettings:
        """Copy with some fields replaced; unknown names raise ``ValueError``."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ValueError(f"unknown MPCSettings fields {unknown}; known: {sorted(known)}")
        return replace(self, **overrides)


def _check_int(name: str, value: Any, low: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")


def _check_float(name: str, value: Any, strictly_positive: bool) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    if not math.isfinite(value) or value < 0 or (strictly_positive and value == 0):
        bound = "> 0" if strictly_positive else ">= 0"
        raise ValueError(f"{name} must be finite and {bound}, got {value!r}")

"""Settings of the Koopman MPC, one frozen dataclass per concern.

:class:`MPCSettings` groups them: the QP's cost and horizon (:class:`CostSettings`),
the QP solver and its own options (:class:`SolverSettings`), the adaptive agents'
recursive least squares (:class:`AdaptationSettings`), the estimates made from the
measurements before the QP (:class:`EstimatorSettings`) and the actuation delay
(:class:`DelaySettings`). Every class validates itself on construction. What each
default was chosen from (the measurements) is in ``docs/koopman-mpc.md``.

The flat keywords of the first ``MPCSettings`` (``MPCSettings(horizon=10,
eps_abs=1e-4, adaptation_forgetting=0.95)``, 22 fields in one class) still construct
it, and still read (``settings.horizon``): :data:`FLAT_FIELDS` says where each one
lives now.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

OSQP_OPTIONS: Mapping[str, Any] = {
    "eps_abs": 1e-3,
    "eps_rel": 1e-3,
    "max_iter": 4000,
    "check_termination": 5,
    "polishing": False,
}
"""The options the suite sets on OSQP (its own names), under ``SolverSettings.options``:
absolute and relative tolerance on the cost normalised to unit mean Hessian diagonal,
the iteration limit (hitting it is a solver failure), how often convergence is checked
[iterations] and no solution polishing."""


@dataclass(frozen=True)
class CostSettings:
    """The QP's horizon and weights (:mod:`agents.mpc.qp` writes the cost out).

    The QP works in normalised actions v in [-1, 1] (torque density
    ``v * max_torque_density`` [N*m/m]) and tracked outputs in their own units (m for
    positions, rad for strains). Cost::

        sum_{i=1..Nh} w_i * tracking_weight * ||y_i - r||^2
        + input_weight      * sum_i ||v_i||^2
        + input_rate_weight * sum_i ||v_i - v_{i-1}||^2   (v_{-1} = last commanded action)
        + null_input_weight * sum_i ||P_null v_i||^2

    with ``w_Nh = terminal_weight_factor`` and 1 otherwise; ``P_null`` projects onto the
    input directions that do not move the tracked outputs at the end of the horizon.

    Attributes:
        horizon: prediction horizon Nh [control steps], default 25 (0.25 s at 0.01 s).
        tracking_weight: Q [1 / unit^2 of the tracked outputs], default 1.
        input_weight: R on normalised actions [1], default 1e-6 (keep tiny: a large R
            leaves an offset).
        input_rate_weight: R_d on action changes, including the change from the last
            commanded action [1], default 0.1 (stops bang-bang chatter once converged;
            its effect scales with max_torque_density^2).
        tip_input_weight: R instead of ``input_weight`` when only the tip is tracked
            (3 tracked coordinates leave 7 input directions free) [1], default 1e-4.
        null_input_weight: R_n on the input components that do not move the tracked
            outputs [1], default 1.
        terminal_weight_factor: multiplies the tracking weight at step Nh [1], default 1.
    """

    horizon: int = 25
    tracking_weight: float = 1.0
    input_weight: float = 1e-6
    input_rate_weight: float = 0.1
    tip_input_weight: float = 1e-4
    null_input_weight: float = 1.0
    terminal_weight_factor: float = 1.0

    def __post_init__(self) -> None:
        _check_int("horizon", self.horizon, low=1)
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


@dataclass(frozen=True)
class SolverSettings:
    """The QP solver, by its registered name, with its own options.

    Attributes:
        name: a solver of :data:`agents.mpc.qp.QP_SOLVERS` (default ``"osqp"``: set up
            once, only the linear term updated per step; ``"proxsuite"``: proxsuite's
            dense ProxQP) or any installed ``qpsolvers`` backend name.
        warm_start: start each solve from the previous solution shifted one step
            (primal and, where the solver has them, dual values), default True.
        options: passed to the solver under its own names, the way python-control
            passes ``minimize_options`` (default {}: the solver's defaults, for OSQP
            :data:`OSQP_OPTIONS`); an option the solver does not know is an error.
    """

    name: str = "osqp"
    warm_start: bool = True
    options: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"solver must be a non-empty solver name, got {self.name!r}")
        if not isinstance(self.warm_start, bool):
            raise ValueError(f"warm_start must be a bool, got {self.warm_start!r}")
        if not isinstance(self.options, Mapping) or not all(
            isinstance(key, str) for key in self.options
        ):
            raise ValueError(f"solver options must map option names to values: {self.options!r}")
        options = dict(self.options)
        for key in ("eps_abs", "eps_rel"):
            if key in options:
                _check_float(key, options[key], strictly_positive=True)
        for key in ("max_iter", "check_termination"):
            if key in options:
                _check_int(key, options[key], low=1)
        if "polishing" in options and not isinstance(options["polishing"], bool):
            raise ValueError(f"polish must be a bool, got {options['polishing']!r}")
        object.__setattr__(self, "options", options)

    def resolved_options(self, defaults: Mapping[str, Any]) -> dict[str, Any]:
        """``defaults`` (a solver's own) overridden by :attr:`options`."""
        return {**defaults, **self.options}


@dataclass(frozen=True)
class AdaptationSettings:
    """The adaptive agents' online model (:mod:`agents.mpc.adaptive`): recursive least
    squares on the regressed rows of ``[A B]`` (:mod:`agents.koopman.online`).

    Attributes:
        forgetting: lambda in (0, 1] [1], default 0.99 (memory about 1 / (1 - lambda)
            = 100 control steps, 1 s).
        prior_variance: P_0 = prior_variance * I on the scaled regressors [1], default
            1e4 (the first transitions may override the identified model).
        dead_zone: one-step prediction-error norm below which a transition is skipped
            [units of the regressed features, m and rad], default 0 (learn every step).
        max_trace: bound on trace(P) after each update [1], default 10 (constant-trace
            normalisation against covariance wind-up; None: unbounded).
        recondense_every: rebuild the condensed QP from the adapted model every this
            many control steps, default 10 (each rebuild is a Hessian and a solver
            set-up; the warm start carries over).
        bound_prior_under_noise: with the Kalman filter (a noisy sensor told), bound
            ``trace(P)`` by the noise-weighted ``max_trace`` before each update as well
            as after it, so the prior ``P_0`` never meets a noisy transition: with
            ``P_0 = 1e4 I`` the first update fits one noisy transition almost exactly,
            the entry point of the noise into the model. Default True. Without noise
            ``P_0`` stays, which the tip hold needs (capped, 1 cm at 5.3 s, not 2.2 s).
    """

    forgetting: float = 0.99
    prior_variance: float = 1.0e4
    dead_zone: float = 0.0
    max_trace: float | None = 10.0
    recondense_every: int = 10
    bound_prior_under_noise: bool = True

    def __post_init__(self) -> None:
        if (
            isinstance(self.forgetting, bool)
            or not isinstance(self.forgetting, (int, float))
            or not 0.0 < self.forgetting <= 1.0
        ):
            raise ValueError(f"adaptation_forgetting must be in (0, 1], got {self.forgetting!r}")
        _check_float("adaptation_prior_variance", self.prior_variance, True)
        _check_float("adaptation_dead_zone", self.dead_zone, False)
        if self.max_trace is not None:
            _check_float("adaptation_max_trace", self.max_trace, True)
        _check_int("recondense_every", self.recondense_every, low=1)
        if not isinstance(self.bound_prior_under_noise, bool):
            raise ValueError(
                "adaptation_bound_prior_under_noise must be a bool, "
                f"got {self.bound_prior_under_noise!r}"
            )


STATE_ESTIMATORS = ("kalman", "measured")
"""Choices of ``EstimatorSettings.state_estimator``."""


@dataclass(frozen=True)
class EstimatorSettings:
    """What the agent estimates from the measurements before each QP
    (``docs/koopman-mpc.md``, "State estimation under sensor noise").

    Attributes:
        state_estimator: ``"kalman"`` (default): a Kalman filter on the lifted model
            (:mod:`agents.mpc.estimation`) whose filtered lifted state and output
            disturbance feed the QP, with Q from the model's identification residuals
            and R from the sensor model :attr:`observation_noise_std`; with that std 0
            (a noise-free sensor) the measurement is the state and it equals
            ``"measured"``. ``"measured"``: the lift of the (optionally exponentially
            filtered) measurement, and the disturbance filter below.
        observation_noise_std: the sensor model sigma [m] the agent is told, in the
            env's convention (``SoftArmShape-v0``'s ``observation_noise_std``: positions
            sigma, orientation entries sigma / L, the previous action exact), default 0.
        process_noise_scale: multiplies the recorded process-noise covariance Q [1],
            default 1 (the identification residuals as they are).
        observation_filter_gain: g in (0, 1] of ``x_hat += g (x - x_hat)`` on the
            sensed observation (not the previous action) before the lift [1]; 1 is no
            filter. Default None: the agent's own (1 for every agent). Only with
            ``"measured"`` or a noise-free sensor (with the Kalman filter it would
            filter twice).
        disturbance_gain: g in [0, 1] of the offset-free estimate d of the model's
            one-step output prediction error (the QP carries it through every
            predicted step), ``d += g (error - d)`` [1]; 0 is off (also with the
            Kalman filter). Default None: the agent's own (0 for the paper's lift, 0.3
            for the strain lift).
        kalman_disturbance_gain: with the Kalman filter, d is a filter state: a random
            walk of covariance ``g_K^2 / (1 - g_K) R`` (the one whose steady-state
            gain is g_K with the lifted state known), g_K in (0, 1) [1], default 0.05
            (measured in ``docs/koopman-mpc.md``; 0.3 left S 0.84 cm off with 5 mm
            noise, 0.05 0.18 cm).
        innovation_gate: with the Kalman filter, the adaptive agents learn a
            transition only when its normalised innovation squared exceeds the
            chi-square(n_y) quantile of this probability (the sensor noise and the
            model's residuals do not explain it), in (0, 1) [1]; None (default) learns
            every transition (0.99 helped the letters with 5 mm noise and hurt the
            held-out targets with 1 mm, ``docs/koopman-mpc.md``).
    """

    state_estimator: str = "kalman"
    observation_noise_std: float = 0.0
    process_noise_scale: float = 1.0
    kalman_disturbance_gain: float = 0.05
    innovation_gate: float | None = None
    observation_filter_gain: float | None = None
    disturbance_gain: float | None = None

    def __post_init__(self) -> None:
        if self.state_estimator not in STATE_ESTIMATORS:
            raise ValueError(
                f"state_estimator must be one of {STATE_ESTIMATORS}, got {self.state_estimator!r}"
            )
        _check_float("observation_noise_std", self.observation_noise_std, False)
        _check_float("process_noise_scale", self.process_noise_scale, True)
        _check_float("kalman_disturbance_gain", self.kalman_disturbance_gain, True)
        if self.kalman_disturbance_gain >= 1:
            raise ValueError(
                f"kalman_disturbance_gain must be in (0, 1), got {self.kalman_disturbance_gain!r}"
            )
        gate = self.innovation_gate
        if gate is not None and not (
            isinstance(gate, (int, float)) and not isinstance(gate, bool) and 0.0 < gate < 1.0
        ):
            raise ValueError(f"innovation_gate must be in (0, 1) or None, got {gate!r}")
        gain = self.disturbance_gain
        if gain is not None:
            _check_float("disturbance_gain", gain, strictly_positive=False)
            if gain > 1:
                raise ValueError(f"disturbance_gain must be in [0, 1], got {gain!r}")
        gain = self.observation_filter_gain
        if gain is not None and not (
            isinstance(gain, (int, float)) and not isinstance(gain, bool) and 0.0 < gain <= 1.0
        ):
            raise ValueError(f"observation_filter_gain must be in (0, 1], got {gain!r}")
        if not self.kalman:
            return
        if gain is not None and gain < 1:
            raise ValueError(
                f"observation_filter_gain {gain} and the Kalman filter (observation_noise_std "
                f"{self.observation_noise_std} m) would both filter the measurement: use "
                "state_estimator='measured' for the exponential filter"
            )

    @property
    def kalman(self) -> bool:
        """True when a Kalman filter runs: ``"kalman"`` with a noisy sensor model."""
        return self.state_estimator == "kalman" and self.observation_noise_std > 0


@dataclass(frozen=True)
class DelaySettings:
    """The actuation delay the agent compensates (:mod:`agents.mpc.latency`).

    Attributes:
        action_delay_steps: the delay k [control steps] assumed (or the starting guess
            while it is estimated), default 0: commands act at once.
        max_action_delay_steps: estimate k per episode in ``0 .. max`` [control steps]
            from the model's one-step prediction errors; 0 uses ``action_delay_steps``.
            Default None: the agent's own (0 for the paper's lift, 3 for the strain
            agents).
    """

    action_delay_steps: int = 0
    max_action_delay_steps: int | None = None

    def __post_init__(self) -> None:
        _check_int("action_delay_steps", self.action_delay_steps, low=0)
        if self.max_action_delay_steps is not None:
            _check_int("max_action_delay_steps", self.max_action_delay_steps, low=0)
            if 0 < self.max_action_delay_steps < self.action_delay_steps:
                raise ValueError(
                    f"action_delay_steps {self.action_delay_steps} is outside the estimated "
                    f"range 0..{self.max_action_delay_steps} (max_action_delay_steps)"
                )


SECTIONS: Mapping[str, type[Any]] = {
    "cost": CostSettings,
    "solver": SolverSettings,
    "adaptation": AdaptationSettings,
    "estimator": EstimatorSettings,
    "delay": DelaySettings,
}
"""The concerns of :class:`MPCSettings`, by field name."""

FLAT_FIELDS: Mapping[str, tuple[str, str]] = {
    **{f.name: ("cost", f.name) for f in fields(CostSettings)},
    "solver": ("solver", "name"),
    "warm_start": ("solver", "warm_start"),
    "eps_abs": ("options", "eps_abs"),
    "eps_rel": ("options", "eps_rel"),
    "max_iter": ("options", "max_iter"),
    "check_termination": ("options", "check_termination"),
    "polish": ("options", "polishing"),
    "adaptation_forgetting": ("adaptation", "forgetting"),
    "adaptation_prior_variance": ("adaptation", "prior_variance"),
    "adaptation_dead_zone": ("adaptation", "dead_zone"),
    "adaptation_max_trace": ("adaptation", "max_trace"),
    "recondense_every": ("adaptation", "recondense_every"),
    "adaptation_bound_prior_under_noise": ("adaptation", "bound_prior_under_noise"),
    "state_estimator": ("estimator", "state_estimator"),
    "observation_noise_std": ("estimator", "observation_noise_std"),
    "process_noise_scale": ("estimator", "process_noise_scale"),
    "kalman_disturbance_gain": ("estimator", "kalman_disturbance_gain"),
    "innovation_gate": ("estimator", "innovation_gate"),
    "observation_filter_gain": ("estimator", "observation_filter_gain"),
    "disturbance_gain": ("estimator", "disturbance_gain"),
    "action_delay_steps": ("delay", "action_delay_steps"),
    "max_action_delay_steps": ("delay", "max_action_delay_steps"),
}
"""Each flat name of the first ``MPCSettings`` -> (section, field). ``"options"`` means
an OSQP option in ``SolverSettings.options`` (``polish`` is OSQP's ``polishing``)."""

LATER_FLAT_FIELDS = (
    "state_estimator",
    "observation_noise_std",
    "process_noise_scale",
    "kalman_disturbance_gain",
    "innovation_gate",
)
"""Flat names added after results first recorded settings (the state estimator's):
:meth:`MPCSettings.to_flat` records them only where they differ from their defaults,
so a result of an agent that behaves as before (told no noise) stays current."""


@dataclass(frozen=True, init=False)
class MPCSettings:
    """Settings of :class:`~agents.mpc.agent.KoopmanMPCAgent`, by concern.

    Args:
        cost: horizon and weights (default :class:`CostSettings`()).
        solver: the QP solver (default :class:`SolverSettings`(): OSQP); a name
            (``"proxsuite"``) is short for ``SolverSettings(name=...)``.
        adaptation: the adaptive agents' recursive least squares.
        estimator: the state estimator (a Kalman filter on the lifted model when told
            the sensor's noise), the exponential observation filter and the offset-free
            disturbance estimate.
        delay: the actuation delay.
        max_torque_density: action scale [N*m/m]; None (default) takes it from the
            model's metadata (recorded at fit time) and fails if that is missing too.
        **flat: the flat names of :data:`FLAT_FIELDS` (``horizon=10``, ``eps_abs=1e-4``),
            applied on top of the sections.

    Raises:
        TypeError: an unknown keyword.
        ValueError: a value out of range (the message names the field).
    """

    cost: CostSettings
    solver: SolverSettings
    adaptation: AdaptationSettings
    estimator: EstimatorSettings
    delay: DelaySettings
    max_torque_density: float | None

    def __init__(
        self,
        cost: CostSettings | None = None,
        solver: SolverSettings | str | None = None,
        adaptation: AdaptationSettings | None = None,
        estimator: EstimatorSettings | None = None,
        delay: DelaySettings | None = None,
        max_torque_density: float | None = None,
        **flat: Any,
    ) -> None:
        unknown = sorted(set(flat) - set(FLAT_FIELDS))
        if unknown:
            raise TypeError(
                f"MPCSettings got unexpected keyword arguments {unknown}; sections: "
                f"{sorted(SECTIONS)}, flat names: {sorted(FLAT_FIELDS)}"
            )
        if isinstance(solver, str):
            solver = SolverSettings(name=solver)
        given: dict[str, Any] = {"cost": cost, "solver": solver, "adaptation": adaptation}
        given |= {"estimator": estimator, "delay": delay}
        sections = {}
        for name, klass in SECTIONS.items():
            value = given[name]
            if value is None:
                value = klass()
            elif not isinstance(value, klass):
                raise TypeError(f"MPCSettings {name} must be a {klass.__name__}, got {value!r}")
            sections[name] = value
        for name, value in _apply_flat(sections, flat).items():
            object.__setattr__(self, name, value)
        if max_torque_density is not None:
            _check_float("max_torque_density", max_torque_density, strictly_positive=True)
        object.__setattr__(self, "max_torque_density", max_torque_density)

    def __getattr__(self, name: str) -> Any:
        """The flat names of :data:`FLAT_FIELDS` read from their sections."""
        if name not in FLAT_FIELDS:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        return self.flat_value(name)

    def flat_value(self, name: str) -> Any:
        """The value of flat name ``name`` (:data:`FLAT_FIELDS`; OSQP's options resolved
        over :data:`OSQP_OPTIONS`, None for an option another solver is not given)."""
        section, key = FLAT_FIELDS[name]
        if section == "options":
            options = self.solver.options
            if self.solver.name == "osqp":
                options = self.solver.resolved_options(OSQP_OPTIONS)
            return options.get(key)
        return getattr(getattr(self, section), key)

    def with_overrides(self, **overrides: Any) -> MPCSettings:
        """Copy with some fields replaced: sections, ``max_torque_density`` or flat names
        (:data:`FLAT_FIELDS`); unknown names raise ``ValueError``. A solver name
        (``solver="proxsuite"``) selects that solver at its own default options."""
        known = {*SECTIONS, "max_torque_density", *FLAT_FIELDS}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ValueError(f"unknown MPCSettings fields {unknown}; known: {sorted(known)}")
        current: dict[str, Any] = {f.name: getattr(self, f.name) for f in fields(self)}
        nested = {k: v for k, v in overrides.items() if k in current}
        flat = {k: v for k, v in overrides.items() if k not in current}
        if isinstance(nested.get("solver"), str):  # another solver, with its own options
            nested["solver"] = replace(self.solver, name=nested["solver"], options={})
        return MPCSettings(**{**current, **nested}, **flat)

    def to_dict(self) -> dict[str, Any]:
        """The settings as JSON values, by section (:meth:`from_dict` reads it back)."""
        return asdict(self)

    def to_flat(self) -> dict[str, Any]:
        """The settings under the flat names of the first ``MPCSettings`` (what results
        recorded before the split), plus ``solver_options`` for options of another
        solver than OSQP or beyond :data:`OSQP_OPTIONS`; the names of
        :data:`LATER_FLAT_FIELDS` only where they are not at their defaults, and
        ``adaptation_bound_prior_under_noise`` only with the Kalman filter (the only
        case in which it changes an agent)."""
        flat: dict[str, Any] = {name: self.flat_value(name) for name in FLAT_FIELDS}
        defaults = EstimatorSettings()
        for name in LATER_FLAT_FIELDS:
            if flat[name] == getattr(defaults, name):
                flat.pop(name)
        if not self.estimator.kalman:
            flat.pop("adaptation_bound_prior_under_noise")
        flat["max_torque_density"] = self.max_torque_density
        if self.solver.name != "osqp":
            for name, (section, _) in FLAT_FIELDS.items():
                if section == "options":
                    flat.pop(name)
        extra = {
            k: v
            for k, v in self.solver.options.items()
            if self.solver.name != "osqp" or k not in OSQP_OPTIONS
        }
        if extra:
            flat["solver_options"] = extra
        return flat

    @classmethod
    def from_dict(cls, document: Mapping[str, Any]) -> MPCSettings:
        """Settings from :meth:`to_dict` (by section) or from :meth:`to_flat` (flat
        names, as results recorded them before the split)."""
        document = dict(document)
        kwargs: dict[str, Any] = {}
        for name, klass in SECTIONS.items():
            if isinstance(document.get(name), Mapping):
                kwargs[name] = klass(**document.pop(name))
        extra = document.pop("solver_options", None)
        settings = cls(**kwargs, **document)
        if extra:
            options = {**settings.solver.options, **extra}
            settings = replace(settings, solver=replace(settings.solver, options=options))
        return settings


def _apply_flat(sections: dict[str, Any], flat: Mapping[str, Any]) -> dict[str, Any]:
    """``sections`` with the flat names' values put where :data:`FLAT_FIELDS` says."""
    changes: dict[str, dict[str, Any]] = {name: {} for name in SECTIONS}
    options: dict[str, Any] = {}
    for name, value in flat.items():
        section, key = FLAT_FIELDS[name]
        if section == "options":
            options[key] = value
        else:
            changes[section][key] = value
    if options:
        current = dict(sections["solver"].options)
        changes["solver"]["options"] = {**current, **options}
    return {name: replace(sections[name], **changes[name]) for name in SECTIONS}


def _check_int(name: str, value: Any, low: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")


def _check_float(name: str, value: Any, strictly_positive: bool) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    if not math.isfinite(value) or value < 0 or (strictly_positive and value == 0):
        bound = "> 0" if strictly_positive else ">= 0"
        raise ValueError(f"{name} must be finite and {bound}, got {value!r}")

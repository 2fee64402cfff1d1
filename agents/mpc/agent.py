"""Koopman-MPC agent with SB3's ``predict`` contract."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.koopman.edmd import KoopmanModel
from agents.koopman.lifts import OutputLayout, lift_of
from agents.mpc.estimation import LiftedStateEstimator
from agents.mpc.latency import ActuationDelay, smith_prediction
from agents.mpc.qp import CondensedMPC, MPCController, make_solver
from agents.mpc.settings import MPCSettings
from soft_shape_envs.blas import single_blas_thread
from soft_shape_envs.config import RodConfig
from soft_shape_envs.layout import ACTION_DIM, OBSERVATION_LAYOUT
from soft_shape_envs.targets import SHAPE_TRACKED_POINTS, TIP_TRACKED_POINTS, check_tracked_points
from soft_shape_envs.tasks import get_task

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def tracked_outputs(
    tracked_points: Sequence[int], position_rows: Sequence[int] = tuple(range(18))
) -> tuple[int, ...]:
    """Rows of y that hold ``tracked_points``' xyz, for outputs whose 18 tracking-point
    coordinates (point-major) are ``position_rows``."""
    rows = tuple(position_rows)
    return tuple(rows[3 * point + axis] for point in tracked_points for axis in range(3))


TIP_OUTPUTS = tracked_outputs(TIP_TRACKED_POINTS)
"""Rows of y (18) tracked for the tip task: point 5, xyz."""
SHAPE_OUTPUTS = tracked_outputs(SHAPE_TRACKED_POINTS)
"""Rows of y tracked for shape tasks: points 1..5, xyz (the base never moves)."""


def task_tracked_points(task: str | Sequence[int] | Any) -> tuple[int, ...]:
    """The tracking-point indices of ``task``: a registered task's name, an object
    with ``tracked_points`` (a :class:`soft_shape_envs.tasks.Task`, an env), or the
    indices themselves (``ValueError`` for anything else)."""
    if isinstance(task, str):
        return get_task(task).tracked_points
    points = getattr(task, "tracked_points", task)
    try:
        indices = tuple(int(p) for p in points)
    except (TypeError, ValueError):
        raise ValueError(
            f"a task is a task name, an object with tracked_points or indices, got {task!r}"
        ) from None
    return check_tracked_points(indices)


@dataclass
class _History:
    """Per-env delay coordinates: outputs [m] and inputs [N*m/m], chronological."""

    outputs: FloatArray  # (d + 1, n_y)
    inputs: FloatArray  # (d_u, m)
    lifted: FloatArray | None = None  # z of the previous step
    disturbance: FloatArray | None = None  # filtered one-step prediction error (n_y,)


class KoopmanMPCAgent:
    """Receding-horizon control of the soft arm with a fitted Koopman model.

    Each call computes the model's outputs from the observation in the layout its
    model file records (:class:`~agents.koopman.lifts.OutputLayout`), lifts them with
    the model's observable (delay coordinates kept per env), solves the condensed QP
    of :mod:`agents.mpc.qp` in normalised action units and returns the first action.
    It tracks the ``positions`` block of the outputs, so it controls with a model of
    any lift that has one.

    Args:
        model: fitted :class:`~agents.koopman.edmd.KoopmanModel` (inputs in N*m/m).
        settings: MPC settings; ``max_torque_density`` defaults to the value recorded
            in the model at fit time and must match the env's action scale.

    Attributes:
        settings: the settings in use, with the fields left None resolved from
            :attr:`agent_defaults` (what a result records as this agent's settings).
        max_torque_density: action scale [N*m/m] used to convert actions to torques.
        disturbance_gain: the offset-free filter gain in use (see ``MPCSettings``).
        estimator: the Kalman filter on the lifted model
            (:class:`~agents.mpc.estimation.LiftedStateEstimator`) when the settings
            tell a noisy sensor (``observation_noise_std`` > 0, ``state_estimator``
            ``"kalman"``); None: the lift of the measurement is the state.
        tracked_points: the tracking-point indices (0 = base) that ``desired_goal``
            holds, as the env declares them (``env.unwrapped.tracked_points``); set it
            with :meth:`set_task` (``agents.evaluation`` does, before each episode).
            Default: points 1..5, every shape task's.
        outputs: the model's output layout (from its file).
    """

    required_outputs: tuple[str, ...] = ("positions",)
    """Output blocks the model must have (:class:`~agents.koopman.lifts.OutputLayout`):
    the tracked tracking-point positions, wherever the lift puts them."""
    agent_defaults: Mapping[str, Any] = {
        "disturbance_gain": 0.0,
        "observation_filter_gain": 1.0,
        "max_action_delay_steps": 0,
    }
    """Values of the ``MPCSettings`` fields left None, per agent class: here the paper's
    MPC (no disturbance estimate, no filter, commands act at once)."""

    def __init__(self, model: KoopmanModel, settings: MPCSettings | None = None) -> None:
        if not model.is_fitted:
            raise ValueError("model is not fitted: call fit() or KoopmanModel.load()")
        if model.n_inputs != ACTION_DIM:
            raise ValueError(f"model has {model.n_inputs} inputs; the arm has {ACTION_DIM}")
        self.outputs = OutputLayout.of_model(model)
        missing = [name for name in self.required_outputs if name not in self.outputs.names]
        if missing:
            raise ValueError(
                f"{type(self).__name__} needs a model with {list(self.required_outputs)} "
                f"outputs; this one has {self.outputs.blocks} ({model.n_outputs} outputs)"
            )
        self._position_rows = self.outputs.rows("positions")
        self._tip_rows = tracked_outputs(TIP_TRACKED_POINTS, self._position_rows)
        self.model = model
        settings = MPCSettings() if settings is None else settings
        defaults: dict[str, Any] = {}
        for klass in reversed(type(self).__mro__):  # a subclass overrides what it names
            defaults.update(vars(klass).get("agent_defaults", {}))
        resolved = {k: v for k, v in defaults.items() if settings.flat_value(k) is None}
        self.settings = settings.with_overrides(**resolved)
        scale = self.settings.max_torque_density
        if scale is None:
            scale = model.max_torque_density
        if scale is None:
            raise ValueError(
                "max_torque_density is unknown: pass MPCSettings(max_torque_density=...) "
                "equal to the env's max_torque_density [N*m/m]"
            )
        self.max_torque_density = float(scale)
        estimator = self.settings.estimator
        assert estimator.disturbance_gain is not None
        self.disturbance_gain = float(estimator.disturbance_gain)
        self._problems: dict[tuple[int, ...], CondensedMPC] = {}
        self._controllers: dict[int, MPCController] = {}
        self._histories: dict[int, _History] = {}
        self._filter_states: dict[int, FloatArray] = {}
        delay = self.settings.delay
        assert delay.max_action_delay_steps is not None
        self._delay = ActuationDelay(
            delay.action_delay_steps, delay.max_action_delay_steps, ACTION_DIM
        )
        self._retired_times: list[float] = []
        self._retired_counts = [0, 0]
        self.tracked_points: tuple[int, ...] = SHAPE_TRACKED_POINTS
        self.estimator = self._state_estimator()

    def _state_estimator(self) -> LiftedStateEstimator | None:
        """The Kalman filter of :mod:`agents.mpc.estimation` when the settings ask for
        it and tell a noisy sensor (None: the measurement is the state)."""
        estimator = self.settings.estimator
        if not estimator.kalman:
            return None
        rod = self.model.metadata.get("dataset", {}).get("rod_config", {})
        return LiftedStateEstimator(
            self.model,
            self._outputs,
            self._start_lift,
            estimator.observation_noise_std,
            float(rod.get("length_m", RodConfig().length_m)),
            estimator.kalman_disturbance_gain if self.disturbance_gain > 0 else 0.0,
            estimator.process_noise_scale,
            estimator.innovation_gate,
        )

    def _start_lift(self, y: FloatArray) -> FloatArray:
        """The lifted state of an episode's start at outputs ``y`` (every delay at y,
        the inputs zero): the lift's sensitivity to y there is the filter's start."""
        obs = self.model.observable
        history = np.tile(y, (obs.output_delays + 1, 1))
        return self.model.lift_initial(history, np.zeros((obs.input_delays, obs.n_inputs)))

    def set_task(self, task: str | Sequence[int] | Any) -> None:
        """Track the points of ``task`` from the next ``predict`` on: a registered
        task's name (``"tip"``), an object with ``tracked_points`` (the env's
        ``unwrapped``, a ``Task``) or the indices themselves (``(5,)``)."""
        self.tracked_points = task_tracked_points(task)

    @classmethod
    def load(
        cls, model_path: Path | str, adaptive: bool = False, **settings_overrides: Any
    ) -> KoopmanMPCAgent:
        """Load a model file and build the agent; keyword arguments override MPCSettings.

        On the base class the model file selects the variant through its lift
        (:func:`agents.koopman.lifts.lift_of`): a strain-lift model (``softarm fit
        --lift strain``) gives a :class:`~agents.mpc.strain_agent.StrainKoopmanMPCAgent`.
        ``adaptive=True`` gives the lift's adaptive variant (:mod:`agents.mpc.adaptive`;
        its settings are the ``adaptation_*`` fields and ``recondense_every``). On a
        subclass, that subclass is built.
        """
        model = KoopmanModel.load(model_path)
        settings = MPCSettings().with_overrides(**settings_overrides)
        agent_class: type[KoopmanMPCAgent] = cls
        if cls is KoopmanMPCAgent:
            agent_class = lift_of(model).load_agent_class(adaptive)
        elif adaptive:
            raise ValueError(
                f"adaptive=True picks the lift's adaptive class; call KoopmanMPCAgent.load, "
                f"not {cls.__name__}.load"
            )
        if not (isinstance(agent_class, type) and issubclass(agent_class, KoopmanMPCAgent)):
            raise TypeError(f"lift agent class {agent_class!r} is not a KoopmanMPCAgent")
        return agent_class(model, settings)

    # ------------------------------------------------------------------ control

    def reset(self) -> None:
        """Forget every env's history (controllers and their warm starts are kept)."""
        self._histories.clear()
        self._filter_states.clear()
        self._delay.reset()
        if self.estimator is not None:
            self.estimator.reset()

    def _filtered(self, flat: FloatArray, starts: NDArray[np.bool_]) -> FloatArray:
        """The observation estimator (``MPCSettings.observation_filter_gain`` g < 1):
        ``x_hat <- x_hat + g (x - x_hat)`` per env on everything but the previous action
        (the agent's own command), restarted at the observation on episode start."""
        gain = self.settings.estimator.observation_filter_gain
        assert gain is not None  # resolved from agent_defaults
        if gain == 1.0:
            return flat
        out = flat.copy()
        sensed = OBSERVATION_LAYOUT.slices["previous_action"].start
        for i in range(flat.shape[0]):
            state = self._filter_states.get(i)
            if starts[i] or state is None:
                state = flat[i, :sensed].copy()
            else:
                state = state + gain * (flat[i, :sensed] - state)
            self._filter_states[i] = state
            out[i, :sensed] = state
        return out

    def predict(
        self,
        observation: Mapping[str, Any],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """SB3 predictor contract; the policy is deterministic either way.

        Args:
            observation: the env's Dict, single (``observation`` ``(118,)``) or batched
                (``(n_envs, 118)``, ``desired_goal`` ``(n_envs, 3 * n_tracked)`` for the
                :attr:`tracked_points`).
            state: passed through unchanged (no recurrent state).
            episode_start: ``(n_envs,)`` bool; True resets that env's delay history
                (y_{k-1} = y_k, u_{k-1} = previous action). The first call per env
                resets too.
            deterministic: ignored.

        Returns:
            ``(action, state)``: float32 actions ``(10,)`` or ``(n_envs, 10)`` in [-1, 1].
        """
        if not isinstance(observation, Mapping) or "observation" not in observation:
            raise TypeError(
                "observation must be the env's Dict observation with keys 'observation', "
                "'achieved_goal', 'desired_goal'"
            )
        flat = np.asarray(observation["observation"], dtype=np.float64)
        goal = np.asarray(observation["desired_goal"], dtype=np.float64)
        single = flat.ndim == 1
        flat = np.atleast_2d(flat)
        goal = np.atleast_2d(goal)
        n_envs = flat.shape[0]
        if flat.shape[1] != OBSERVATION_LAYOUT.size or goal.shape[0] != n_envs:
            raise ValueError(
                f"observation must be ({OBSERVATION_LAYOUT.size},) or (n_envs, "
                f"{OBSERVATION_LAYOUT.size}) with one desired_goal per env; got "
                f"{flat.shape} and desired_goal {goal.shape}"
            )
        if goal.shape[1] != 3 * len(self.tracked_points):
            raise ValueError(
                f"desired_goal has {goal.shape[1]} values, but this agent tracks points "
                f"{self.tracked_points} ({3 * len(self.tracked_points)} values): tell it the "
                "env's task with agent.set_task(env.unwrapped.tracked_points) (or a task "
                "name); agents.evaluation does it for you"
            )
        starts = np.zeros(n_envs, dtype=bool)
        if episode_start is not None:
            starts = np.broadcast_to(np.asarray(episode_start, dtype=bool).ravel(), (n_envs,))

        with single_blas_thread():  # small products: threads only wait (soft_shape_envs.blas)
            actions = self._act(flat, goal, starts)
        return (actions[0] if single else actions), state

    def _act(self, flat: FloatArray, goal: FloatArray, starts: BoolArray) -> NDArray[np.float32]:
        """``(n_envs, 10)`` float32 actions for validated batched observations."""
        n_envs = flat.shape[0]
        flat = self._filtered(flat, starts)
        outputs = self._outputs(flat)
        previous = OBSERVATION_LAYOUT.previous_action(flat)
        actions = np.empty((n_envs, ACTION_DIM), dtype=np.float32)
        for i in range(n_envs):
            applied = self._applied_input(i, outputs[i], previous[i], bool(starts[i]))
            history = self._update_history(i, outputs[i], applied, bool(starts[i]))
            extras = self._extras(flat[i])
            z0 = self.model.lift_initial(history.outputs, history.inputs, extras)
            if self.estimator is not None:  # the filtered state, and d, from here on
                A, B = self._transition(i)
                z0, history.disturbance = self.estimator.step(
                    i,
                    flat[i],
                    outputs[i],
                    z0,
                    applied * self.max_torque_density,
                    A,
                    B,
                    bool(starts[i]) or history.lifted is None,
                )
            disturbance = self._update_disturbance(i, history, z0, outputs[i], applied)
            tracked, reference = self._tracking(goal[i])
            controller = self._controller(i, tracked)
            actions[i] = controller.step(
                self._plan_start(i, z0), reference, previous[i], disturbance
            )
        return actions

    def _applied_input(
        self, env_index: int, y: FloatArray, last_command: FloatArray, start: bool
    ) -> FloatArray:
        """The normalised input the arm executed during the last step: the last command,
        or with an actuation delay k (:mod:`agents.mpc.latency`) the one sent k steps
        before it, k assumed or estimated here from the newest transition."""
        if not self._delay.active:
            return last_command
        self._delay.record(env_index, last_command, start)
        history = self._histories.get(env_index)
        if self._delay.estimating and not start and history is not None:
            if history.lifted is not None:
                A, B = self._transition(env_index)
                C = self.model.C_
                assert C is not None
                free = C @ (A @ history.lifted)
                if history.disturbance is not None:
                    free = free + history.disturbance
                self._delay.score(env_index, y, free, C @ B, self.max_torque_density)
        return self._delay.applied(env_index)

    def _plan_start(self, env_index: int, z0: FloatArray) -> FloatArray:
        """The lifted state the QP plans from: ``z0``, or with an actuation delay its
        Smith prediction over the commands still in flight."""
        if not self._delay.active or self._delay.delay(env_index) == 0:
            return z0
        A, B = self._transition(env_index)
        in_flight = self._delay.in_flight(env_index) * self.max_torque_density
        return smith_prediction(A, B, z0, in_flight)

    def action_delay_steps(self, env_index: int = 0) -> int:
        """The actuation delay [control steps] env ``env_index`` is controlled with
        (assumed, or the current estimate; 0 for the plain agent)."""
        return self._delay.delay(env_index)

    def _outputs(self, flat: FloatArray) -> FloatArray:
        """Model outputs y_k from observations: (n_envs, 118) -> (n_envs, n_y), in the
        model file's output layout."""
        layout = OBSERVATION_LAYOUT
        arrays = {
            "positions": layout.positions(flat),
            "orientations": layout.orientations(flat),
            "velocities": flat[..., layout.slices["velocities"]].reshape(
                *flat.shape[:-1], layout.n_points, 3
            ),
        }
        return self.outputs.compute(arrays)

    def _tracking(self, goal: FloatArray) -> tuple[tuple[int, ...], FloatArray]:
        """Tracked rows of y and their reference for one env's ``desired_goal`` (which
        holds the :attr:`tracked_points`' xyz)."""
        return tracked_outputs(self.tracked_points, self._position_rows), goal

    def _update_history(
        self, env_index: int, y: FloatArray, previous_action: FloatArray, start: bool
    ) -> _History:
        obs = self.model.observable
        u_prev = previous_action * self.max_torque_density
        history = self._histories.get(env_index)
        if start or history is None:
            history = _History(
                outputs=np.tile(y, (obs.output_delays + 1, 1)),
                inputs=np.tile(u_prev, (obs.input_delays, 1)),
            )
        else:
            history.outputs = np.vstack([history.outputs[1:], y])
            if obs.input_delays:
                history.inputs = np.vstack([history.inputs[1:], u_prev])
        self._histories[env_index] = history
        return history

    def _transition(self, env_index: int) -> tuple[FloatArray, FloatArray]:
        """``(A, B)`` env ``env_index`` predicts with: the identified model here."""
        A, B = self.model.A_, self.model.B_
        assert A is not None and B is not None
        return A, B

    def _update_disturbance(
        self,
        env_index: int,
        history: _History,
        z0: FloatArray,
        y: FloatArray,
        previous_action: FloatArray,
    ) -> FloatArray | None:
        """Offset-free MPC: filter the model's one-step output prediction error.

        ``d <- d + g (y_k - C (A z_{k-1} + B u_{k-1}))`` with ``g`` the
        ``disturbance_gain``; ``d`` starts at 0 each episode. None when the gain is 0.
        With the Kalman filter (:attr:`estimator`) d is its state, already in
        ``history.disturbance``. Records ``z_k`` as the history's lifted state either way.
        """
        lifted, history.lifted = history.lifted, np.asarray(z0, dtype=np.float64)
        gain = self.disturbance_gain
        if self.estimator is not None:
            return history.disturbance
        if gain == 0:
            return None
        C = self.model.C_
        assert C is not None
        if lifted is None or history.disturbance is None:
            history.disturbance = np.zeros(C.shape[0])
        else:
            A, B = self._transition(env_index)
            u_prev = previous_action * self.max_torque_density
            predicted = C @ (A @ lifted + B @ u_prev)
            history.disturbance = history.disturbance + gain * (y - predicted - history.disturbance)
        return history.disturbance

    def _extras(self, flat: FloatArray) -> dict[str, FloatArray] | None:
        sources = self.model.observable.extra_sources
        if not sources:
            return None
        layout = OBSERVATION_LAYOUT
        available = {
            "orientations": lambda: layout.orientations(flat),
            "velocities": lambda: flat[layout.slices["velocities"]].reshape(layout.n_points, 3),
        }
        return {name: available[name]() for name in sources}

    def _condense(self, A: FloatArray, B: FloatArray, tracked: tuple[int, ...]) -> CondensedMPC:
        """The condensed QP of ``(A, B)`` for the tracked outputs (the tip task's input
        weight when only the tip is tracked)."""
        C = self.model.C_
        assert C is not None
        cost = self.settings.cost
        if tracked == self._tip_rows:
            cost = replace(cost, input_weight=cost.tip_input_weight)
        return CondensedMPC(A, B, C, tracked, cost, self.max_torque_density)

    def _problem(self, env_index: int, tracked: tuple[int, ...]) -> CondensedMPC:
        """The QP env ``env_index`` solves: one per tracked outputs, shared by the envs."""
        problem = self._problems.get(tracked)
        if problem is None:
            problem = self._condense(*self._transition(env_index), tracked)
            self._problems[tracked] = problem
        return problem

    def _model_changed(self, env_index: int) -> bool:
        """True when env ``env_index``'s QP must be rebuilt from its model: never here."""
        return False

    def _retire(self, controller: MPCController) -> None:
        """Keep a dropped controller's solve statistics."""
        self._retired_times.extend(controller.solve_times_s)
        self._retired_counts[0] += controller.n_solves
        self._retired_counts[1] += controller.n_failures

    def _controller(self, env_index: int, tracked: tuple[int, ...]) -> MPCController:
        controller = self._controllers.get(env_index)
        same_task = controller is not None and controller.problem.tracked_outputs == tracked
        if same_task and not self._model_changed(env_index):
            assert controller is not None
            return controller
        problem = self._problem(env_index, tracked)
        solver = make_solver(problem, self.settings.solver)
        if same_task:  # the model changed: the new QP keeps the warm start and the stats
            assert controller is not None
            controller.rebuild(problem, solver)
            return controller
        if controller is not None:  # the task changed for this env: keep its stats
            self._retire(controller)
        controller = MPCController(problem, solver, self.settings.solver.warm_start)
        self._controllers[env_index] = controller
        return controller

    # -------------------------------------------------------------------- stats

    @property
    def solve_times_s(self) -> list[float]:
        """Wall time of every QP step (linear term + solve) [s], all envs."""
        times = list(self._retired_times)
        for controller in self._controllers.values():
            times.extend(controller.solve_times_s)
        return times

    @property
    def stats(self) -> dict[str, float | int]:
        """Solve count, solver failures (fallback to the previous action), times [ms]."""
        times = np.asarray(self.solve_times_s)
        n_solves = self._retired_counts[0] + sum(c.n_solves for c in self._controllers.values())
        n_failures = self._retired_counts[1] + sum(c.n_failures for c in self._controllers.values())
        return {
            "n_solves": int(n_solves),
            "failures": int(n_failures),
            "solve_ms_median": float(np.median(times) * 1e3) if times.size else float("nan"),
            "solve_ms_p95": float(np.percentile(times, 95) * 1e3) if times.size else float("nan"),
        }

    def reset_stats(self) -> None:
        """Clear solve counts and times."""
        self._retired_times.clear()
        self._retired_counts = [0, 0]
        for controller in self._controllers.values():
            controller.n_solves = controller.n_failures = 0
            controller.solve_times_s.clear()


def load_agent(
    model_path: Path | str, adaptive: bool = False, **settings_overrides: Any
) -> KoopmanMPCAgent:
    """The Koopman-MPC agent of a model file, of the class its lift registers
    (its adaptive variant with ``adaptive=True``).

    Keyword arguments override :class:`~agents.mpc.settings.MPCSettings` fields (for
    example ``max_torque_density=1000.0``).
    """
    return KoopmanMPCAgent.load(model_path, adaptive=adaptive, **settings_overrides)

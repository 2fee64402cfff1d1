"""``SoftArmShape-v0``: shape control of a PyElastica soft arm (one env class, one file)."""

from __future__ import annotations

from typing import Any, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec
from numpy.typing import NDArray

from soft_shape_envs.actuation import SplineTorqueMap
from soft_shape_envs.config import RodConfig
from soft_shape_envs.layout import ACTION_DIM, OBSERVATION_LAYOUT
from soft_shape_envs.perturbations import ActionDelay, add_noise, noise_generator
from soft_shape_envs.physics import ArmSimulator
from soft_shape_envs.settings import DEFAULT_MAX_TORQUE_DENSITY as DEFAULT_MAX_TORQUE_DENSITY
from soft_shape_envs.settings import EnvSettings, json_ready
from soft_shape_envs.targets import Target
from soft_shape_envs.tasks import Task

RenderMode = Literal["rgb_array", "human"]


class SoftArmShapeEnv(gym.Env[dict[str, NDArray[np.float32]], NDArray[np.float32]]):
    """Control the shape of a soft arm: a clamped Cosserat rod simulated by PyElastica.

    ## Description

    The arm of Singh, Sun & Zhao, "Controlling the Shape of Soft Robots Using the
    Koopman Operator" (ACC 2023), Table I: one Cosserat rod of length 1 m and radius
    0.05 m (density 1000 kg/m^3, E = 1e7 Pa, Poisson ratio 0.5), base clamped at the
    origin, pointing up (+z), integrated by PositionVerlet at dt = 1e-4 s with
    PyElastica's ``AnalyticalLinearDamper(damping_constant=10)``. Each ``step`` holds the
    action for one control period Ts = 0.01 s (100 substeps). Six tracking points sit
    equally spaced on the arm, base included. The goal is to bring the tracking points
    the task scores to a target: the tip (task ``"tip"``) or points 1..5 (the letters,
    ``"random"``, an array), or any set a registered task names.

    ## Task

    ``target=`` names a task of the registry (:data:`soft_shape_envs.tasks.TASKS`:
    the built-in ones and any added with ``soft_shape_envs.register_task``, for
    example by a plugin) or is a (5, 3) array. Each task also has its own id,
    ``soft_shape_envs.task_env_id(name)`` (``SoftArmShapeC-v0`` is ``target="C"``).
    The env declares the task it runs, so that no agent infers it from the size of
    a goal vector:

    - ``env.unwrapped.task``: the :class:`~soft_shape_envs.tasks.Task` object (its
      ``name``, ``description`` and ``tracked_points``); a ``target=`` array is a
      ``PointsTask`` named ``"custom"``;
    - ``env.unwrapped.tracked_points``: the tracking-point indices (0 = base) that
      ``achieved_goal`` / ``desired_goal`` hold, in order, xyz each;
    - ``env.spec.kwargs["target"]``: the task name (or the array as nested lists).

    (Not in ``info``: a per-step string would burden every info consumer, such as
    the vector env's info arrays and dataset recorders, for a constant.)

    The evaluator (``agents.evaluation``) hands ``tracked_points`` to an agent with a
    ``set_task`` method (Koopman-MPC) before each episode.

    ## Action Space

    ``Box(-1, 1, (10,), float32)``: the control points of two torque-density splines,
    multiplied by ``max_torque_density`` [N*m/m]. Each spline is a natural cubic spline
    through 7 equally spaced knots on the arm: zero at the base, the 5 control points,
    zero at the tip. The torque acts about the local (material) frame axes; no twist.

    | Num | Action                                            | Unit          |
    |-----|---------------------------------------------------|---------------|
    | 0-4 | torque density about the local normal d1, knots 1-5 (base to tip) | max_torque_density |
    | 5-9 | torque density about the local binormal d2, knots 1-5 | max_torque_density |

    Finite actions outside [-1, 1] are clipped; NaN, inf or a wrong shape raise
    ``ValueError``. Torque about d1 bends the arm in the y-z plane, about d2 in x-z.

    ## Observation Space

    A ``Dict`` following Gymnasium-Robotics' GoalEnv convention (all float32):

    | Key             | Shape              | Content |
    |-----------------|--------------------|---------|
    | `observation`   | (118,)             | the tracking points' poses (Eq. 1 of the paper), rates and the previous action; layout below |
    | `achieved_goal` | (3 * n_tracked,)   | the task's tracked points now [m], xyz flattened: (15,) for points 1..5, (3,) for the tip task |
    | `desired_goal`  | same as achieved   | the target [m] |

    Layout of `observation` (``soft_shape_envs.layout.OBSERVATION_LAYOUT`` gives slices):

    | Slice   | Block                | Shape      | Unit / frame |
    |---------|----------------------|------------|--------------|
    | 0-17    | positions p_i        | (6, 3)     | m, lab |
    | 18-71   | orientations R_i     | (6, 3, 3)  | columns d1, d2, d3 in the lab frame |
    | 72-89   | velocities           | (6, 3)     | m/s, lab |
    | 90-107  | angular velocities   | (6, 3)     | rad/s, material frame |
    | 108-117 | previous action      | (10,)      | [-1, 1] |

    ## Rewards

    ``reward = reward_tracking + reward_ctrl`` with

    - ``reward_tracking = -sum_i ||p_i - p_i_ref||^2`` over the tracked points [m^2]
      (the paper's Eq. 2a),
    - ``reward_ctrl = -ctrl_cost_weight * ||a||^2`` (a = the clipped action).

    Both terms are in ``info``. ``compute_reward(achieved_goal, desired_goal, info)``
    recomputes the reward for a batch (it takes ``reward_ctrl`` from ``info``).
    ``info`` also holds ``tracking_error_m`` (mean Euclidean error over the tracked
    points), ``is_success`` (``tracking_error_m < success_threshold_m``), ``diverged``
    and ``time_s``.

    ## Starting State

    The straight rest shape (tip at [0, 0, 1]) at rest, zero previous action. ``reset``
    is deterministic except for tasks that draw a new target every reset (``"random"``,
    a ``SamplerTask``), whose target is drawn from the seed.

    ## Episode End

    Truncation after ``max_episode_steps`` steps (300, i.e. 3 s, set by the
    registration). Termination only on a numerical blow-up (NaN, inf, positions beyond
    2 L or speeds beyond 1e3 m/s): ``info["diverged"] = True``, the last finite
    observation is returned, never NaN.

    ## Arguments

    Every argument is a field of :class:`soft_shape_envs.settings.EnvSettings`
    (checked there: a bad value raises ``ValueError`` naming it); pass them as
    keywords, or one ``settings=EnvSettings(...)`` (keywords then replace its fields).
    An unknown keyword raises ``soft_shape_envs.settings.UnknownArgumentError``, a
    ``TypeError`` (and ``ValueError``) worded as Python's.

    | Parameter            | Type                    | Default           | Description |
    |----------------------|-------------------------|-------------------|-------------|
    | `target`             | str or (5, 3) array     | `"tip"`           | a registered task: `"tip"`, `"C"`, `"S"`, `"U"` (inverted U), `"random"`, or one from `register_task`; or (5, 3) positions [m] of tracking points 1..5 |
    | `tip_target`         | 3 floats                | `(0.1, 0.2, 0.3)` | the tip set point [m] of `target="tip"` (the paper's) |
    | `max_torque_density` | float                   | `1000.0`          | torque density [N*m/m] of a control point at action 1 |
    | `ctrl_cost_weight`   | float                   | `0.0001`          | weight of the action penalty [m^2 per unit action^2] |
    | `success_threshold_m`| float                   | `0.01`            | `is_success` threshold on `tracking_error_m` [m] |
    | `random_target_scale`| float                   | `0.3`             | `target="random"`: constant actions uniform in [-scale, scale]^10 (at most 1) |
    | `random_target_split`| str                     | `"any"`           | `target="random"`: `"any"` (a fresh action each reset), `"train"` (pool targets never held out) or `"heldout"` (one of the 20 held-out pool targets: number `seed % 20` on `reset(seed=...)`) |
    | `observation_noise_std` | float                | `0.0`             | Gaussian noise on `observation` [m on positions; scales of the other blocks in `soft_shape_envs.perturbations`]; `achieved_goal`, reward and info stay noise-free |
    | `action_delay_steps` | int                     | `0`               | the action reaches the arm this many control steps late (zero torque before) |
    | `rod_config`         | RodConfig               | `RodConfig()`     | the arm: Table I with 50 elements (None is accepted for the default) |
    | `settings`           | EnvSettings or None     | `None`            | all of the above in one object; keywords given beside it replace its fields |
    | `render_mode`        | str or None             | `None`            | `"rgb_array"` or `"human"` (Gymnasium's argument, not a setting) |
    | `**rod_overrides`    | RodConfig fields        |                   | e.g. `n_elements=20`, `gravity=True`, `damping_model="uniform"`, `youngs_modulus_pa=1.3e7`, `tip_mass_kg=0.05`, `physics_backend="pyelastica"` |

    Why 1000 N*m/m: the paper's tip target [0.1, 0.2, 0.3] lies 0.37 m from the base,
    so the arm must curl through about 250 degrees. Its closest steady state is 6.3 cm
    away at a 600 N*m/m bound and exact from 800 N*m/m; 1000 leaves margin. The letter
    references need at most 600 N*m/m (``data/letters.json``). Large torques are stable at
    dt = 1e-4 up to about 1500 N*m/m.

    Perturbations, for robustness studies: any `RodConfig` field is a physical
    mismatch (`youngs_modulus_pa`, `density_kg_per_m3`, `radius_m`,
    `damping_constant`, `gravity`) and `tip_mass_kg` a point payload (its inertia
    always, its weight under gravity); `observation_noise_std` and `action_delay_steps`
    act between the arm and the agent (``soft_shape_envs.perturbations``). The noise
    has a generator of its own, seeded by ``reset(seed=...)``; the delay's pending
    actions are cleared on reset.

    ## Version History

    * v0: initial release. Later, without changing the dynamics, reward or spaces of
      any existing task: the registered tasks, their ids, ``settings=`` and the
      task declaration above.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 100}

    def __init__(
        self,
        *,
        settings: EnvSettings | None = None,
        render_mode: RenderMode | None = None,
        **kwargs: Any,
    ) -> None:
        settings = EnvSettings.from_kwargs(settings, type(self).__name__, **kwargs)
        check_render_mode(render_mode, self.metadata["render_modes"])
        self.settings = settings
        """The validated arguments (:class:`~soft_shape_envs.settings.EnvSettings`)."""
        self.task: Task = settings.task
        """The task the env runs (see Task above)."""
        self.tracked_points: tuple[int, ...] = self.task.tracked_points
        """Tracking-point indices the goals hold, in order (0 is the base)."""
        self.rod_config: RodConfig = settings.rod_config
        self.max_torque_density = settings.max_torque_density
        self.render_mode = render_mode
        # a placeholder before the first reset, built from a fixed generator
        self.target: Target = self.task.target(settings, np.random.default_rng(0))

        # a block of one rod: the vector env's simulator, so there is one stepping path
        self._sim = ArmSimulator(self.rod_config, n_arms=1)
        self._torque_map = SplineTorqueMap(
            self.rod_config.n_elements, self.rod_config.length_m, self.max_torque_density
        )
        self._substeps = self.rod_config.substeps_per_control
        self._tracked = np.array(self.tracked_points)
        self.action_space = spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)
        self.observation_space = observation_space(self.task.goal_dim)  # type: ignore[assignment]
        self._previous_action = np.zeros(ACTION_DIM)
        self._last_obs: dict[str, NDArray[np.float32]] | None = None
        self._renderer: Any = None
        self._noise_scales = settings.noise_scales()
        self._noise_rng: np.random.Generator | None = None
        self._delay = ActionDelay(settings.action_delay_steps)

    @property
    def spec(self) -> EnvSpec | None:
        """The env's ``EnvSpec``, JSON-serialisable: ``gym.make`` hands it the keywords
        it was called with, and the setter stores them as :func:`spec_kwargs` does
        (arrays as nested lists), so ``EnvSpec.to_json`` and Minari's
        ``recover_environment`` rebuild this env."""
        return self._spec

    @spec.setter
    def spec(self, value: EnvSpec | None) -> None:
        self._spec = None if value is None else spec_with_json_kwargs(value)

    _spec: EnvSpec | None = None

    # -- gymnasium API ------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[np.float32]], dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None or self._noise_rng is None:
            self._noise_rng = noise_generator(self.np_random)
        if self.task.resample:
            self.target = self.task.target(self.settings, self.np_random, seed)
        self._sim.reset()
        self._delay.clear()
        self._previous_action = np.zeros(ACTION_DIM)
        observation = self._observation()
        self._last_obs = observation
        info = self._info(observation, reward_ctrl=0.0, diverged=False)
        if self.render_mode == "human":
            self.render()
        return self._sensed(observation), info

    def step(
        self, action: NDArray[np.floating]
    ) -> tuple[dict[str, NDArray[np.float32]], float, bool, bool, dict[str, Any]]:
        if self._last_obs is None:
            raise RuntimeError("call reset() before step()")
        clipped = self._check_action(action)
        applied = self._delay.push(clipped[None])[0]
        self._torque_map.element_torques(applied, self._sim.element_torques[0])
        self._sim.advance(self._substeps)
        self._previous_action = clipped
        reward_ctrl = -self.settings.ctrl_cost_weight * float(clipped @ clipped)
        diverged = bool(self._sim.is_diverged()[0])
        if diverged:
            observation = self._last_obs  # never hand NaN to the agent
        else:
            observation = self._observation()
            self._last_obs = observation
        info = self._info(observation, reward_ctrl, diverged)
        reward = float(
            self.compute_reward(observation["achieved_goal"], observation["desired_goal"], info)
        )
        if self.render_mode == "human":
            self.render()
        return self._sensed(observation), reward, diverged, False, info

    def compute_reward(
        self,
        achieved_goal: NDArray[np.floating],
        desired_goal: NDArray[np.floating],
        info: dict[str, Any] | list[dict[str, Any]] | NDArray[Any] | None,
    ) -> NDArray[np.float64] | float:
        """Reward for (a batch of) goals: equals ``step``'s reward for the same transition.

        Args:
            achieved_goal: (..., goal_dim) tracked points [m].
            desired_goal: (..., goal_dim) targets [m].
            info: the step's info, a sequence of infos (one per batch row), or None.
                Infos without ``reward_ctrl`` (SB3's ``HerReplayBuffer`` passes empty
                dicts at its defaults) and None contribute no control term.
        """
        return compute_reward(achieved_goal, desired_goal, info)

    def render(self) -> NDArray[np.uint8] | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode=...")
            return None
        from soft_shape_envs.render import ArmRenderer

        if self._renderer is None:
            self._renderer = ArmRenderer(
                self.rod_config.length_m, human=self.render_mode == "human"
            )
        frame: NDArray[np.uint8] = self._renderer.draw(
            centreline_m=self._sim.centreline(0),
            tracking_m=self._sim.tracking()[0][0],
            target_m=self.target.points_m,
            time_s=float(self._sim.time_s[0]),
        )
        return frame if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- helpers -----------------------------------------------------------------------

    def _check_action(self, action: NDArray[np.floating]) -> NDArray[np.float64]:
        array = np.asarray(action, dtype=np.float64)
        if array.shape != (ACTION_DIM,):
            raise ValueError(f"action must have shape ({ACTION_DIM},), got {array.shape}")
        if not np.isfinite(array).all():
            raise ValueError(f"action must be finite, got {array.tolist()}")
        return np.clip(array, -1.0, 1.0)

    def _sensed(
        self, observation: dict[str, NDArray[np.float32]]
    ) -> dict[str, NDArray[np.float32]]:
        """A copy of ``observation`` as the agent senses it (with the noise, if any)."""
        sensed = _copy_obs(observation)
        if self.settings.observation_noise_std > 0:
            assert self._noise_rng is not None  # set by reset
            sensed["observation"] = add_noise(
                sensed["observation"], self._noise_scales, self._noise_rng
            )
        return sensed

    def _observation(self) -> dict[str, NDArray[np.float32]]:
        positions, orientations, velocities, omegas = (a[0] for a in self._sim.tracking())
        flat = OBSERVATION_LAYOUT.pack(
            positions, orientations, velocities, omegas, self._previous_action
        )
        return {
            "observation": flat,
            "achieved_goal": positions[self._tracked].reshape(-1).astype(np.float32),
            "desired_goal": self.target.goal,
        }

    def _info(
        self, observation: dict[str, NDArray[np.float32]], reward_ctrl: float, diverged: bool
    ) -> dict[str, Any]:
        achieved, desired = observation["achieved_goal"], observation["desired_goal"]
        reward_tracking, errors, tracking_error = goal_metrics(achieved, desired)
        return {
            "reward_tracking": float(reward_tracking),
            "reward_ctrl": reward_ctrl,
            "tracking_error_m": float(tracking_error),
            "point_errors_m": errors,
            "is_success": bool(tracking_error < self.settings.success_threshold_m),
            "diverged": diverged,
            "time_s": float(self._sim.time_s[0]),
        }


# -- task helpers shared with the vector env (soft_shape_envs.vector) ---------------------


def check_render_mode(render_mode: str | None, render_modes: list[str]) -> None:
    """``ValueError`` unless ``render_mode`` is None or one of ``render_modes``."""
    if render_mode is not None and render_mode not in render_modes:
        raise ValueError(f"render_mode must be one of {render_modes} or None, got {render_mode!r}")


def spec_kwargs(kwargs: dict[str, Any]) -> dict[str, Any]:
    """``kwargs`` as they can sit in a JSON ``EnvSpec``: a ``settings`` object or a
    ``rod_config`` is replaced by the keywords that rebuild it, numpy arrays and
    tuples by lists; a keyword given beside ``settings`` still wins."""
    out = dict(kwargs)
    settings = out.pop("settings", None)
    rod = out.pop("rod_config", None)
    flat: dict[str, Any] = {}
    if isinstance(settings, EnvSettings):
        flat.update(settings.to_kwargs())
    elif settings is not None:
        out["settings"] = settings
    if isinstance(rod, RodConfig):
        # a rod_config replaces the settings' rod: drop the settings' rod fields
        flat = {k: v for k, v in flat.items() if k not in rod.to_dict()}
        flat.update(EnvSettings(rod_config=rod).to_kwargs())
    elif rod is not None:
        out["rod_config"] = rod
    return {**flat, **{key: json_ready(value) for key, value in out.items()}}


def spec_with_json_kwargs(spec: EnvSpec) -> EnvSpec:
    """``spec`` with :func:`spec_kwargs` applied to its kwargs."""
    from dataclasses import replace

    return replace(spec, kwargs=spec_kwargs(dict(spec.kwargs)))


def observation_space(goal_dim: int) -> spaces.Dict:
    """The Dict observation space of one env with a ``goal_dim``-value goal."""
    return spaces.Dict(
        {
            "observation": spaces.Box(-np.inf, np.inf, (OBSERVATION_LAYOUT.size,), np.float32),
            "achieved_goal": spaces.Box(-np.inf, np.inf, (goal_dim,), np.float32),
            "desired_goal": spaces.Box(-np.inf, np.inf, (goal_dim,), np.float32),
        }
    )


def goal_metrics(
    achieved_goal: NDArray[np.floating], desired_goal: NDArray[np.floating]
) -> tuple[Any, NDArray[np.float64], Any]:
    """Tracking reward, per-point errors and mean error of (a batch of) goals.

    Args:
        achieved_goal: (..., 3 * n_points) tracked points [m].
        desired_goal: same shape, the targets [m].

    Returns:
        ``reward_tracking`` (...), ``point_errors_m`` (..., n_points) [m] and
        ``tracking_error_m`` (...) [m], the mean over the points.
    """
    achieved = np.asarray(achieved_goal)
    desired = np.asarray(desired_goal)
    lead = achieved.shape[:-1]
    errors = np.linalg.norm(
        achieved.reshape(*lead, -1, 3).astype(np.float64) - desired.reshape(*lead, -1, 3),
        axis=-1,
    )
    return _tracking_reward(achieved, desired), errors, errors.mean(axis=-1)


def compute_reward(
    achieved_goal: NDArray[np.floating],
    desired_goal: NDArray[np.floating],
    info: dict[str, Any] | list[dict[str, Any]] | NDArray[Any] | None,
) -> NDArray[np.float64] | float:
    """``SoftArmShapeEnv.compute_reward`` (also for the vector env's dict-of-arrays info).

    ``info`` may be one info dict, a sequence (or object array) of them, one per batch
    row, or None. The control term ``reward_ctrl`` is added where an info holds it and
    left out where it cannot be known: SB3's ``HerReplayBuffer`` (at its default
    ``copy_info_dict=False``) passes empty dicts, so relabelled rewards are the tracking
    term alone (the control term does not depend on the goal, so it cannot change which
    relabelled goal is better).
    """
    tracking = _tracking_reward(np.asarray(achieved_goal), np.asarray(desired_goal))
    if info is None:
        return tracking
    if isinstance(info, dict):
        ctrl: Any = info.get("reward_ctrl", 0.0)
    else:
        ctrl = np.array(
            [0.0 if item is None else item.get("reward_ctrl", 0.0) for item in info],
            dtype=np.float64,
        )
    return tracking + ctrl


def _tracking_reward(
    achieved_goal: NDArray[np.floating], desired_goal: NDArray[np.floating]
) -> NDArray[np.float64] | float:
    squared = (np.asarray(achieved_goal, np.float64) - np.asarray(desired_goal, np.float64)) ** 2
    total = -np.sum(squared, axis=-1)
    return float(total) if np.ndim(total) == 0 else total


def _copy_obs(observation: dict[str, NDArray[np.float32]]) -> dict[str, NDArray[np.float32]]:
    return {key: value.copy() for key, value in observation.items()}

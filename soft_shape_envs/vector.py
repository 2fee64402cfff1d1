"""``SoftArmShapeVectorEnv``: K arms of ``SoftArmShape-v0`` in one PyElastica memory block.

``gym.make_vec("SoftArmShape-v0", num_envs=K, vectorization_mode="vector_entry_point")``
builds it. Every sub-env behaves exactly like ``gym.make("SoftArmShape-v0")`` with the
same arguments and seed (same observations, rewards, terminations, truncations and
infos, bit for bit), but the K rods are integrated by one
:class:`~soft_shape_envs.physics.ArmSimulator`, which is several times faster
than stepping K single envs (``softarm bench vector``).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from soft_shape_envs.actuation import SplineTorqueMap
from soft_shape_envs.arm_shape_v0 import (
    check_render_mode,
    compute_reward,
    goal_metrics,
    observation_space,
    spec_with_json_kwargs,
)
from soft_shape_envs.config import RodConfig
from soft_shape_envs.layout import ACTION_DIM, OBSERVATION_LAYOUT
from soft_shape_envs.perturbations import ActionDelay, add_noise, noise_generator
from soft_shape_envs.physics import ArmSimulator
from soft_shape_envs.settings import EnvSettings
from soft_shape_envs.targets import Target
from soft_shape_envs.tasks import MAX_EPISODE_STEPS, Task

Obs = dict[str, NDArray[np.float32]]


class SoftArmShapeVectorEnv(VectorEnv[Obs, NDArray[np.float32], NDArray[Any]]):
    """``num_envs`` independent ``SoftArmShape-v0`` arms stepped as one batch.

    Each sub-env is the single env of ``soft_shape_envs.arm_shape_v0.SoftArmShapeEnv``
    (read its docstring for the task, spaces, reward and episode end); this class only
    batches them. Spaces are the single env's with a leading ``num_envs`` axis
    (``single_observation_space`` / ``single_action_space`` are the single env's).

    ## Autoreset

    ``metadata["autoreset_mode"]`` is ``AutoresetMode.SAME_STEP``: when a sub-env
    terminates (diverged) or truncates (``max_episode_steps``), the same ``step`` resets
    it and returns its first observation; the last observation and info of the ended
    episode are in ``info["final_obs"]`` (an object array, ``None`` for the other
    sub-envs) and ``info["final_info"]``, masked by ``info["_final_obs"]`` /
    ``info["_final_info"]``. Chosen because it is what SB3 expects (no wasted step) and
    what ``gymnasium.vector.SyncVectorEnv(..., autoreset_mode=SAME_STEP)`` does, so the
    two are interchangeable. A sub-env reset by autoreset keeps its random generator:
    a ``"random"`` target is drawn from it as ``SoftArmShapeEnv.reset()`` would.

    ## Infos

    Gymnasium vector infos: a dict of arrays with a leading ``num_envs`` axis and a
    boolean mask ``_key`` per key (here every sub-env has every key).

    ## Task

    One task for every sub-env, declared as the single env declares it:
    ``task``, ``tracked_points`` and ``spec.kwargs["target"]``; ``targets`` holds each
    sub-env's current target.

    ## Arguments

    The single env's arguments (the same ``EnvSettings``: names, defaults and checks)
    plus:

    | Parameter           | Type | Default | Description |
    |---------------------|------|---------|-------------|
    | `num_envs`          | int  | `1`     | number of arms K |
    | `max_episode_steps` | int  | `300`   | truncation per sub-env (the registration's) |
    | `physics_threads`   | int  | `None`  | threads of the fused physics (below) |

    ``physics_threads`` changes the speed, never the results (bitwise the same on any
    number of threads). None chooses 1 below 8 arms and inside a pool worker, else one
    thread per 4 arms up to every core (``soft_shape_envs.physics.default_physics_threads``
    states the rule); at most ``NUMBA_NUM_THREADS``.

    ``render_mode="rgb_array"`` renders every sub-env (a tuple of frames); ``"human"`` is
    not supported by the vector env.
    """

    metadata = {
        "render_modes": ["rgb_array"],
        "render_fps": 100,
        "autoreset_mode": AutoresetMode.SAME_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        *,
        settings: EnvSettings | None = None,
        render_mode: str | None = None,
        max_episode_steps: int = MAX_EPISODE_STEPS,
        physics_threads: int | None = None,
        **kwargs: Any,
    ) -> None:
        if not isinstance(num_envs, int) or isinstance(num_envs, bool) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if (
            not isinstance(max_episode_steps, int)
            or isinstance(max_episode_steps, bool)
            or max_episode_steps < 1
        ):
            raise ValueError(
                f"max_episode_steps must be a positive integer, got {max_episode_steps!r}"
            )
        settings = EnvSettings.from_kwargs(settings, type(self).__name__, **kwargs)
        check_render_mode(render_mode, self.metadata["render_modes"])
        self.settings = settings
        """The validated arguments, shared by every sub-env."""
        self.task: Task = settings.task
        """The task every sub-env runs."""
        self.tracked_points: tuple[int, ...] = self.task.tracked_points
        """Tracking-point indices the goals hold, in order (0 is the base)."""
        self.num_envs = num_envs
        self.max_episode_steps = max_episode_steps
        self.render_mode = render_mode
        self.rod_config: RodConfig = settings.rod_config
        self.max_torque_density = settings.max_torque_density
        # as SoftArmShapeEnv: a placeholder target before the first reset
        first = self.task.target(settings, np.random.default_rng(0))
        self.targets: list[Target] = [first] * num_envs
        """The current target of each sub-env."""
        self._tracked = np.array(self.tracked_points)
        self._goals = np.stack([first.goal] * num_envs)

        self._sim = ArmSimulator(self.rod_config, num_envs, physics_threads)
        self._torque_map = SplineTorqueMap(
            self.rod_config.n_elements, self.rod_config.length_m, self.max_torque_density
        )
        self._substeps = self.rod_config.substeps_per_control
        self.single_action_space = spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.single_observation_space = observation_space(self.task.goal_dim)
        self.observation_space = batch_space(self.single_observation_space, num_envs)

        self._rngs: list[np.random.Generator | None] = [None] * num_envs
        self._noise_rngs: list[np.random.Generator | None] = [None] * num_envs
        self._noise_scales = settings.noise_scales()
        self._delay = ActionDelay(settings.action_delay_steps, num_envs)
        self._steps = np.zeros(num_envs, dtype=np.int64)
        self._previous_actions = np.zeros((num_envs, ACTION_DIM))
        self._last_obs: Obs | None = None
        """The last true observation (noise-free), the fallback of a diverged sub-env."""
        self._last_sensed: Obs | None = None
        """The last observation returned (with noise), kept by sub-envs a reset skips."""
        self._renderer: Any = None

    @property
    def spec(self) -> EnvSpec | None:
        """The ``EnvSpec`` ``gym.make_vec`` gives, with JSON-ready kwargs (as the
        single env's)."""
        return self._spec

    @spec.setter
    def spec(self, value: EnvSpec | None) -> None:
        self._spec = None if value is None else spec_with_json_kwargs(value)

    _spec: EnvSpec | None = None

    # -- gymnasium API ------------------------------------------------------------------

    def reset(
        self,
        *,
        seed: int | list[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[Obs, dict[str, Any]]:
        """Reset the sub-envs (all, or those of ``options["reset_mask"]``).

        Args:
            seed: ``None`` (keep each sub-env's generator; a fresh random one the first
                time), an int ``s`` (sub-env ``i`` gets ``s + i``, as ``SyncVectorEnv``)
                or one seed (or ``None``) per sub-env.
            options: ``{"reset_mask": (num_envs,) bool}`` resets only those sub-envs.
        """
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, int | np.integer):
            seeds = [int(seed) + i for i in range(n)]
            super().reset(seed=int(seed))
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(
                    f"seed must be None, an int or {n} seeds (num_envs), got {len(seeds)}"
                )
        mask = np.ones(n, dtype=np.bool_)
        if options is not None and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"])
            if mask.shape != (n,) or mask.dtype != np.bool_ or not mask.any():
                raise ValueError(
                    f"options['reset_mask'] must be a ({n},) bool array with a True value"
                )
        indices = np.flatnonzero(mask)
        self._reset_sub_envs(indices, [seeds[i] for i in indices])
        observation = self._observation()
        if self._last_obs is None:
            self._last_obs = observation
        else:
            for value, new in zip(self._last_obs.values(), observation.values(), strict=True):
                value[indices] = new[indices]
        info = self._infos(observation, np.zeros(n), np.zeros(n, dtype=np.bool_))
        # sub-envs outside the mask keep what they last sensed, as in SyncVectorEnv
        fresh = self._sensed(observation, indices)
        if self._last_sensed is None:
            self._last_sensed = fresh
        else:
            for key, value in self._last_sensed.items():
                value[indices] = fresh[key][indices]
        return _copy_obs(self._last_sensed), _masked(info, mask)

    def step(
        self, actions: NDArray[np.floating]
    ) -> tuple[Obs, NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        if self._last_obs is None:
            raise RuntimeError("call reset() before step()")
        clipped = self._check_actions(actions)
        torques = self._sim.element_torques
        applied = self._delay.push(clipped)
        for k in range(self.num_envs):
            self._torque_map.element_torques(applied[k], torques[k])
        self._sim.advance(self._substeps)
        self._previous_actions = clipped
        self._steps += 1
        weight = self.settings.ctrl_cost_weight
        # row by row, as the single env computes it (a batched dot may round differently)
        reward_ctrl = np.array([-weight * float(row @ row) for row in clipped])
        diverged = self._sim.is_diverged()
        observation = self._observation()
        last = self._last_obs
        for key, value in observation.items():
            value[diverged] = last[key][diverged]  # never hand NaN to the agent
            last[key][...] = value
        info = self._infos(observation, reward_ctrl, diverged)
        rewards = np.asarray(
            compute_reward(observation["achieved_goal"], observation["desired_goal"], info),
            dtype=np.float64,
        )
        terminated = diverged.copy()
        truncated = self._steps >= self.max_episode_steps
        done = terminated | truncated
        sensed = self._sensed(observation, np.arange(self.num_envs))
        if done.any():
            indices = np.flatnonzero(done)
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in indices:
                final_obs[i] = {key: value[i].copy() for key, value in sensed.items()}
            final_info = _masked(info, done)
            self._reset_sub_envs(indices, [None] * len(indices))
            fresh = self._observation()
            reset_info = self._infos(
                fresh, np.zeros(self.num_envs), np.zeros(self.num_envs, dtype=np.bool_)
            )
            fresh_sensed = self._sensed(fresh, indices)
            for key, value in observation.items():
                value[done] = fresh[key][done]
                last[key][done] = fresh[key][done]
                sensed[key][done] = fresh_sensed[key][done]
            for key, value in info.items():
                value[done] = reset_info[key][done]
            info = _masked(info, np.ones(self.num_envs, dtype=np.bool_))
            info["final_obs"], info["_final_obs"] = final_obs, done.copy()
            info["final_info"], info["_final_info"] = final_info, done.copy()
        else:
            info = _masked(info, np.ones(self.num_envs, dtype=np.bool_))
        self._last_sensed = sensed
        return _copy_obs(sensed), rewards, terminated, truncated, info

    def compute_reward(
        self,
        achieved_goal: NDArray[np.floating],
        desired_goal: NDArray[np.floating],
        info: dict[str, Any] | list[dict[str, Any]] | NDArray[Any] | None,
    ) -> NDArray[np.float64] | float:
        """Batched reward: ``SoftArmShapeEnv.compute_reward``; ``info`` may be this env's
        vector info (``info["reward_ctrl"]`` an array), a list of single infos or None."""
        return compute_reward(achieved_goal, desired_goal, info)

    def render(self) -> tuple[NDArray[np.uint8], ...] | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode=...")
            return None
        from soft_shape_envs.render import ArmRenderer

        if self._renderer is None:
            self._renderer = ArmRenderer(self.rod_config.length_m)
        positions = self._sim.tracking()[0]
        times = self._sim.time_s
        return tuple(
            self._renderer.draw(
                centreline_m=self._sim.centreline(k),
                tracking_m=positions[k],
                target_m=self.targets[k].points_m,
                time_s=float(times[k]),
            )
            for k in range(self.num_envs)
        )

    def close_extras(self, **kwargs: Any) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- helpers -----------------------------------------------------------------------

    def _reset_sub_envs(self, indices: NDArray[np.intp], seeds: list[int | None]) -> None:
        for i, seed in zip(indices, seeds, strict=True):
            # SoftArmShapeEnv.reset: gymnasium seeds np_random only when given a seed,
            # else keeps it (created unseeded on first use)
            if seed is not None or self._rngs[i] is None:
                self._rngs[i], _ = seeding.np_random(seed)
                self._noise_rngs[i] = noise_generator(self._rngs[i])
            if self.task.resample:
                rng = self._rngs[i]
                assert rng is not None
                self.targets[i] = self.task.target(self.settings, rng, seed)
                self._goals[i] = self.targets[i].goal
        self._sim.reset(indices)
        self._delay.clear(indices)
        self._previous_actions[indices] = 0.0
        self._steps[indices] = 0

    def _check_actions(self, actions: NDArray[np.floating]) -> NDArray[np.float64]:
        array = np.asarray(actions, dtype=np.float64)
        if array.shape != (self.num_envs, ACTION_DIM):
            raise ValueError(
                f"actions must have shape ({self.num_envs}, {ACTION_DIM}), got {array.shape}"
            )
        if not np.isfinite(array).all():
            rows = np.flatnonzero(~np.isfinite(array).all(axis=1)).tolist()
            raise ValueError(f"actions must be finite; sub-envs {rows} are not")
        return np.clip(array, -1.0, 1.0)

    def _sensed(self, observation: Obs, rows: NDArray[np.intp]) -> Obs:
        """A copy of ``observation`` as the agents sense it: noise on ``rows``, each
        sub-env's from its own generator, as ``SoftArmShapeEnv`` draws it."""
        sensed = _copy_obs(observation)
        if self.settings.observation_noise_std > 0:
            for i in rows:
                rng = self._noise_rngs[i]
                assert rng is not None  # set by reset
                sensed["observation"][i] = add_noise(
                    sensed["observation"][i], self._noise_scales, rng
                )
        return sensed

    def _observation(self) -> Obs:
        positions, orientations, velocities, omegas = self._sim.tracking()
        flat = OBSERVATION_LAYOUT.pack_batch(
            positions, orientations, velocities, omegas, self._previous_actions
        )
        achieved = positions[:, self._tracked].reshape(self.num_envs, -1).astype(np.float32)
        return {
            "observation": flat,
            "achieved_goal": achieved,
            "desired_goal": self._goals.copy(),
        }

    def _infos(
        self, observation: Obs, reward_ctrl: NDArray[np.float64], diverged: NDArray[np.bool_]
    ) -> dict[str, Any]:
        reward_tracking, errors, tracking_error = goal_metrics(
            observation["achieved_goal"], observation["desired_goal"]
        )
        return {
            "reward_tracking": np.asarray(reward_tracking, dtype=np.float64),
            "reward_ctrl": np.asarray(reward_ctrl, dtype=np.float64),
            "tracking_error_m": np.asarray(tracking_error, dtype=np.float64),
            "point_errors_m": errors,
            "is_success": np.asarray(tracking_error < self.settings.success_threshold_m),
            "diverged": np.asarray(diverged, dtype=np.bool_),
            "time_s": self._sim.time_s,
        }


def _masked(info: dict[str, Any], mask: NDArray[np.bool_]) -> dict[str, Any]:
    """Vector info of the sub-envs in ``mask``: other rows zeroed, ``_key`` masks added
    (the layout ``VectorEnv._add_info`` produces)."""
    out: dict[str, Any] = {}
    for key, value in info.items():
        array = np.zeros_like(value)
        array[mask] = value[mask]
        out[key], out[f"_{key}"] = array, mask.copy()
    return out


def _copy_obs(observation: Obs) -> Obs:
    return {key: value.copy() for key, value in observation.items()}

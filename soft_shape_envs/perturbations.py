"""Sensing and actuation perturbations of ``SoftArmShape-v0``: observation noise and
action delay, shared by the single and the vector env so that they stay equal.

Physical mismatch (stiffness, density, damping, gravity, a tip payload) lives in
:class:`~soft_shape_envs.config.RodConfig`; these two act between the arm and the agent:

- ``observation_noise_std`` sigma [m]: zero-mean Gaussian noise on the ``observation``
  vector only (``achieved_goal``, the reward and ``info`` are the benchmark's
  measurement and stay noise-free). Per block: positions sigma [m]; orientation matrix
  entries sigma / L (a sigma-sized displacement at the arm's length L); velocities
  sigma / (0.1 s) [m/s] and angular velocities sigma / (L * 0.1 s) [rad/s] (a position
  sensor differentiated over 10 control periods); the previous action none (the
  agent's own command). Drawn from a generator of its own, derived from the env's
  seed without consuming ``np_random``, so a noisy env draws the same random targets
  as a noise-free one with the same seed.
- ``action_delay_steps`` k: the action passed to ``step`` reaches the arm k control
  steps later; the arm gets zero torque for the first k steps of an episode.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from soft_shape_envs.layout import ACTION_DIM, OBSERVATION_LAYOUT

RATE_SENSOR_WINDOW_S = 0.1
# spawn-key word of the noise stream (ASCII "noise"): a child of the env's seed
_NOISE_STREAM = 0x6E6F697365


def check_observation_noise_std(value: float) -> float:
    """``value`` as a float if it is a non-negative finite noise level [m], else ``ValueError``."""
    if not (
        isinstance(value, (int, float))
        and not isinstance(value, bool)
        and np.isfinite(value)
        and value >= 0
    ):
        raise ValueError(
            f"observation_noise_std must be a non-negative finite number [m], got {value!r}"
        )
    return float(value)


def check_action_delay_steps(value: int) -> int:
    """``value`` as an int if it is a non-negative step count, else ``ValueError``."""
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 0:
        raise ValueError(f"action_delay_steps must be a non-negative integer, got {value!r}")
    return int(value)


def noise_scales(std_m: float, length_m: float) -> NDArray[np.float64]:
    """(observation size,) standard deviation of the noise on each observation entry."""
    scales = np.zeros(OBSERVATION_LAYOUT.size)
    slices = OBSERVATION_LAYOUT.slices
    scales[slices["positions"]] = std_m
    scales[slices["orientations"]] = std_m / length_m
    scales[slices["velocities"]] = std_m / RATE_SENSOR_WINDOW_S
    scales[slices["angular_velocities"]] = std_m / (length_m * RATE_SENSOR_WINDOW_S)
    return scales


def add_noise(
    observation: NDArray[np.float32], scales: NDArray[np.float64], rng: np.random.Generator
) -> NDArray[np.float32]:
    """One env's ``observation`` vector as sensed: Gaussian noise of ``scales`` added."""
    noise = rng.standard_normal(scales.shape) * scales
    return (observation + noise).astype(np.float32)


def noise_generator(np_random: np.random.Generator) -> np.random.Generator:
    """The observation-noise generator of an env whose ``np_random`` was just seeded:
    a child of the same seed, independent of ``np_random``'s stream."""
    seed_seq = np_random.bit_generator.seed_seq
    assert isinstance(seed_seq, np.random.SeedSequence)
    child = np.random.SeedSequence(seed_seq.entropy, spawn_key=(*seed_seq.spawn_key, _NOISE_STREAM))
    return np.random.default_rng(child)


class ActionDelay:
    """FIFO of the last k commanded actions of ``n_envs`` envs.

    Args:
        steps: the delay k in control steps (0: no delay).
        n_envs: number of envs (1 for the single env).
    """

    def __init__(self, steps: int, n_envs: int = 1) -> None:
        self.steps = steps
        self._queue = np.zeros((n_envs, steps, ACTION_DIM))
        self._head = 0

    def push(self, commanded: NDArray[np.float64]) -> NDArray[np.float64]:
        """Store the commanded (n_envs, 10) actions; return the ones applied now."""
        if self.steps == 0:
            return commanded
        applied = self._queue[:, self._head].copy()
        self._queue[:, self._head] = commanded
        self._head = (self._head + 1) % self.steps
        return applied

    def clear(self, indices: NDArray[np.intp] | None = None) -> None:
        """Forget the pending actions of ``indices`` (default all): zero until refilled."""
        if indices is None:
            self._queue[...] = 0.0
        else:
            self._queue[indices] = 0.0

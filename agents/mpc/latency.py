"""Actuation delay on the agent's side: which of its commands the arm is executing.

An arm whose actuation lags k control steps executes the command sent k steps ago, so
a model that pairs the observed transition with the newest command learns and
predicts with the wrong input, and an MPC that applies its plan from the current
state plans as if the next k commands were still free. Both are fixed by knowing k:

- the model's input ``u_{t-1}`` is the command ``c_{t-1-k}`` (zero before the
  episode's first command, as the env's queue starts empty);
- the QP starts from the Smith prediction ``z_{t+k}``: the lifted state rolled k steps
  forward with the commands already in flight (``c_{t-k} .. c_{t-1}``), so its first
  decision is the command that reaches the arm at ``t + k``.

``k`` is either assumed (``MPCSettings.action_delay_steps``, a latency measured once on
the hardware) or estimated per episode (``MPCSettings.max_action_delay_steps`` > 0):
each hypothesis ``j`` in ``0 .. max`` accumulates the squared one-step output
prediction error ``||y_t - d - C (A z_{t-1} + B c_{t-1-j})||^2`` from the episode's
start and the smallest sum wins. The hypotheses differ only in which command drives
the step, so the transient after a command change, where the commands differ most,
decides; a settled loop no longer moves the sums apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass
class _Commands:
    """One env's recent commands (normalised, newest last) and hypothesis scores."""

    past: FloatArray  # (n_keep, m): past[-1] is c_{t-1}
    scores: FloatArray  # (max_steps + 1,) summed squared one-step errors [m^2]
    delay: int


class ActuationDelay:
    """Per-env command history, the delay in use, and the Smith prediction.

    Args:
        assumed_steps: the delay k used when it is not estimated (and the starting
            guess when it is) [control steps].
        max_steps: estimate k in ``0 .. max_steps`` per episode; 0 uses
            ``assumed_steps`` throughout.
        n_inputs: the action dimension m.
    """

    def __init__(self, assumed_steps: int, max_steps: int, n_inputs: int) -> None:
        self.assumed_steps = assumed_steps
        self.max_steps = max_steps
        self._n_keep = max(assumed_steps, max_steps) + 1
        self._n_inputs = n_inputs
        self._envs: dict[int, _Commands] = {}

    @property
    def active(self) -> bool:
        """False when the agent neither assumes nor estimates a delay (the plain agent)."""
        return self.assumed_steps > 0 or self.max_steps > 0

    @property
    def estimating(self) -> bool:
        return self.max_steps > 0

    def reset(self) -> None:
        self._envs.clear()

    def delay(self, env_index: int) -> int:
        """The delay [control steps] env ``env_index`` is controlled with now."""
        commands = self._envs.get(env_index)
        return self.assumed_steps if commands is None else commands.delay

    def record(self, env_index: int, last_command: FloatArray, start: bool) -> None:
        """Store the command sent at the previous step (the observation's previous
        action); on ``start`` the history restarts with zeros (an empty actuator queue)."""
        commands = self._envs.get(env_index)
        if start or commands is None:
            commands = _Commands(
                past=np.zeros((self._n_keep, self._n_inputs)),
                scores=np.zeros(self.max_steps + 1),
                delay=self.assumed_steps,
            )
            self._envs[env_index] = commands
        commands.past = np.roll(commands.past, -1, axis=0)
        commands.past[-1] = last_command

    def applied(self, env_index: int) -> FloatArray:
        """``(m,)`` the command the arm executed during the last step, ``c_{t-1-k}``."""
        commands = self._envs[env_index]
        return commands.past[-1 - commands.delay].copy()

    def in_flight(self, env_index: int) -> FloatArray:
        """``(k, m)`` commands sent but not yet executed, oldest first."""
        commands = self._envs[env_index]
        k = commands.delay
        return commands.past[len(commands.past) - k :].copy()

    def score(
        self,
        env_index: int,
        y: FloatArray,
        free_response: FloatArray,
        input_map: FloatArray,
        scale: float,
    ) -> None:
        """Add one step's evidence to each hypothesis and pick the best.

        Args:
            y: ``(n_y,)`` the observed outputs.
            free_response: ``(n_y,)`` ``d + C A z_{t-1}``, the prediction without input.
            input_map: ``(n_y, m)`` ``C B``, on inputs in N*m/m.
            scale: action scale [N*m/m] of the normalised commands.
        """
        if not self.estimating:
            return
        commands = self._envs[env_index]
        candidates = commands.past[::-1][: self.max_steps + 1] * scale  # c_{t-1-j}, j = 0..
        errors = y - free_response - candidates @ input_map.T
        commands.scores += np.einsum("ij,ij->i", errors, errors)
        commands.delay = int(np.argmin(commands.scores))


def smith_prediction(
    A: FloatArray, B: FloatArray, z0: FloatArray, in_flight_torques: FloatArray
) -> FloatArray:
    """``z_{t+k}`` from ``z_t`` and the k in-flight inputs ``(k, m)`` [N*m/m], oldest first."""
    z = np.asarray(z0, dtype=np.float64)
    for u in in_flight_torques:
        z = A @ z + B @ u
    return z

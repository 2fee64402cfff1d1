"""Feedforward from the physical limit: play an optimised trajectory, then the MPC.

The paper's tip target [0.1, 0.2, 0.3] m needs the arm curled through about 250 deg.
A Koopman-MPC identified from random piecewise-constant data gets there in 2-7 s
depending on the identification data (``results/tip_hold_seeds.md``), because far
from its data its model is wrong about how fast the arm moves. ``softarm limit``
(:mod:`agents.experiments.limit`) finds an admissible spline of the 10 controls that
brings the tip there in about 1 s through the real physics. :class:`FeedforwardAgent`
plays that spline open loop for the first ``handover_s`` of an episode whose goal is
the trajectory's, and hands over to the wrapped MPC agent, which then holds the
equilibrium (an open-loop unstable one: the constant action alone leaves it after a
few seconds).

During the feedforward the wrapped agent still sees every observation: its delay
coordinates, disturbance estimate and (adaptive agents) recursive least squares learn
from the transitions the feedforward drives, and the QP is warm-started by its own
last solution, so the hand-over starts from a model fitted around the target.
On any other goal the wrapper is the wrapped agent.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from soft_shape_envs.layout import ACTION_DIM

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Feedforward:
    """A time-spline of the 10 controls for one goal (``softarm limit``'s best).

    Attributes:
        knot_times_s: (n_knots,) knot times [s], increasing from 0.
        knots: (n_knots, 10) normalised actions at the knots, in [-1, 1].
        goal_m: (3 * n_tracked,) the goal the spline was optimised for [m].
        period_s: control period [s] the spline is sampled at.
        handover_s: from this time of the episode on [s] the MPC acts.
    """

    knot_times_s: tuple[float, ...]
    knots: FloatArray
    goal_m: FloatArray
    period_s: float
    handover_s: float

    def __post_init__(self) -> None:
        times = np.asarray(self.knot_times_s, dtype=np.float64)
        if times.ndim != 1 or times.size < 1 or times[0] != 0 or np.any(np.diff(times) <= 0):
            raise ValueError(f"knot_times_s must increase from 0.0, got {self.knot_times_s!r}")
        if np.shape(self.knots) != (times.size, ACTION_DIM):
            raise ValueError(
                f"knots must be ({times.size}, {ACTION_DIM}), got {np.shape(self.knots)}"
            )
        if not self.period_s > 0 or not self.handover_s >= 0:
            raise ValueError(
                f"period_s must be positive and handover_s >= 0, got {self.period_s!r}, "
                f"{self.handover_s!r}"
            )

    @classmethod
    def from_limit(cls, path: Path | str, handover_s: float | None = None) -> Feedforward:
        """The best trajectory of a ``limit.json`` (``softarm limit``); ``handover_s``
        defaults to its arrival time plus 0.5 s."""
        document = json.loads(Path(path).read_text())
        if "goal_m" not in document or "best_knots" not in document:
            raise ValueError(f"{path} is not a softarm limit result with goal_m and best_knots")
        if handover_s is None:
            arrival = document.get("best_time_s")
            if arrival is None:
                raise ValueError(f"{path}: no trajectory arrived; pass handover_s")
            handover_s = float(arrival) + 0.5
        return cls(
            knot_times_s=tuple(document["settings"]["knot_times_s"]),
            knots=np.asarray(document["best_knots"], dtype=np.float64),
            goal_m=np.asarray(document["goal_m"], dtype=np.float64),
            period_s=float(document["period_s"]),
            handover_s=float(handover_s),
        )

    def action(self, step: int) -> FloatArray:
        """The normalised action (10,) at control step ``step`` (time ``step * period_s``)."""
        t = step * self.period_s
        values = np.clip(self.knots, -1.0, 1.0)
        return np.array([np.interp(t, self.knot_times_s, values[:, j]) for j in range(ACTION_DIM)])

    def active(self, step: int, goal: FloatArray) -> bool:
        """Whether step ``step`` of an episode with ``goal`` (m) plays the spline."""
        same_goal = np.shape(goal) == np.shape(self.goal_m) and np.allclose(
            goal, self.goal_m, atol=1e-6
        )
        return same_goal and step * self.period_s < self.handover_s - 1e-9


TIP_FEEDFORWARD = "data/tip_feedforward.json"
"""The packaged ``softarm limit`` trajectory to the paper's tip target (a copy of
``results/limit/tip_hold/limit.json``, the fastest reach-and-hold found on the default
arm), relative to the ``agents.mpc`` package."""


def tip_feedforward(handover_s: float | None = None) -> Feedforward:
    """The packaged trajectory to the paper's tip target (:data:`TIP_FEEDFORWARD`)."""
    from importlib import resources

    with resources.as_file(resources.files("agents.mpc").joinpath(TIP_FEEDFORWARD)) as path:
        return Feedforward.from_limit(path, handover_s)


class FeedforwardAgent:
    """An agent with SB3's ``predict`` contract that plays :class:`Feedforward` first.

    Args:
        agent: the wrapped agent (a Koopman-MPC agent); it is called on every step, so
            it keeps its state (delay coordinates, estimates, adapted model) current.
        feedforward: the trajectory and its hand-over time.

    Other attributes and methods (``set_task``, ``stats``, ``reset_stats``,
    ``tracked_points``, ...) are the wrapped agent's.
    """

    def __init__(self, agent: Any, feedforward: Feedforward) -> None:
        self.agent = agent
        self.feedforward = feedforward
        self._steps: dict[int, int] = {}

    def __getattr__(self, name: str) -> Any:
        return getattr(self.agent, name)

    def reset(self) -> None:
        """Forget every env's episode clock and reset the wrapped agent."""
        self._steps.clear()
        self.agent.reset()

    def predict(
        self,
        observation: Mapping[str, Any],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """The wrapped agent's ``predict``, its actions replaced by the spline's for the
        envs whose goal is the spline's, before the hand-over (arguments and return as
        :meth:`agents.mpc.agent.KoopmanMPCAgent.predict`)."""
        actions, state = self.agent.predict(observation, state, episode_start, deterministic)
        batch = np.atleast_2d(np.array(actions, dtype=np.float32, copy=True))
        goals = np.atleast_2d(np.asarray(observation["desired_goal"], dtype=np.float64))
        starts = np.zeros(len(batch), dtype=bool)
        if episode_start is not None:
            starts = np.broadcast_to(np.asarray(episode_start, dtype=bool).ravel(), starts.shape)
        for i in range(len(batch)):
            step = 0 if starts[i] or i not in self._steps else self._steps[i] + 1
            self._steps[i] = step
            if self.feedforward.active(step, goals[i]):
                batch[i] = self.feedforward.action(step)
        return (batch[0] if np.ndim(actions) == 1 else batch), state

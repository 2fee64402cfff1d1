"""Feedforward from the physical limit: play an optimised trajectory, then the MPC.

The paper's tip target [0.1, 0.2, 0.3] m needs the arm curled through about 250 deg.
A Koopman-MPC identified from random piecewise-constant data gets there in 2-7 s
depending on the identification data (``results/tip_hold_seeds.md``): far from its
data each model is wrong in its own way about how the arm moves. A trajectory found
through the real physics does not depend on the identification data:
``softarm limit`` (:mod:`agents.experiments.limit`) optimises one, and an MPC's
closed-loop actions on the default arm are one. :class:`FeedforwardAgent` plays such a
trajectory open loop for the first ``handover_s`` of an episode whose goal is the
trajectory's, and hands over to the wrapped MPC agent, which then holds the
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
        defaults to the file's ``handover_s`` if it has one (:meth:`document`), else to
        its arrival time plus 0.5 s."""
        document = json.loads(Path(path).read_text())
        if "goal_m" not in document or "best_knots" not in document:
            raise ValueError(f"{path} is not a softarm limit result with goal_m and best_knots")
        if document.get("settings", {}).get("offsets"):
            raise ValueError(
                f"{path} holds offsets from an agent's closed-loop trajectory (softarm limit "
                "--offsets), not a spline that stands alone as a feedforward"
            )
        if handover_s is None:
            handover_s = document.get("handover_s")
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

    def document(self, arrival_s: float | None, **provenance: Any) -> dict[str, Any]:
        """This trajectory as a ``limit.json``-like document that :meth:`from_limit`
        reads back (with ``handover_s``); ``arrival_s`` is its recorded arrival [s]."""
        return {
            "settings": {"knot_times_s": list(self.knot_times_s)},
            "best_knots": np.asarray(self.knots).tolist(),
            "goal_m": np.asarray(self.goal_m).tolist(),
            "period_s": self.period_s,
            "best_time_s": arrival_s,
            "handover_s": self.handover_s,
            **provenance,
        }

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
"""The packaged trajectory to the paper's tip target, relative to the ``agents.mpc``
package: written by ``examples/tip_feedforward.py`` (which records it and says how)."""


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


FAST_INPUT_RATE_WEIGHT = 1.0
"""``input_rate_weight`` of the MPC behind the tip feedforward (10x the default): at the
hand-over the arm is near an open-loop unstable equilibrium, and a model identified
from other data disagrees with the physics about the input that holds it. With the
default 0.1 the MPC pushed the tip out to 1.3 / 3.1 cm (identification seeds 5 / 6)
before it settled; with 1.0 it stayed within 1 cm (``docs/koopman-mpc.md``, tip reach)."""


def fast_tip_agent(
    model_path: Path | str,
    max_torque_density: float,
    solver: str | None = None,
    observation_noise_std: float = 0.0,
) -> FeedforwardAgent:
    """``koopman-mpc-strain-fast``: the adaptive strain agent of ``model_path`` (input
    rate weight :data:`FAST_INPUT_RATE_WEIGHT`, told the sensor model
    ``observation_noise_std`` [m] for its Kalman filter) after :func:`tip_feedforward`."""
    from agents.koopman.lifts import lift_of
    from agents.mpc.agent import load_agent

    options: dict[str, Any] = {} if solver is None else {"solver": solver}
    agent = load_agent(
        model_path,
        adaptive=True,
        max_torque_density=max_torque_density,
        input_rate_weight=FAST_INPUT_RATE_WEIGHT,
        observation_noise_std=float(observation_noise_std),
        **options,
    )
    if lift_of(agent.model).name != "strain":
        raise ValueError(f"{model_path}: koopman-mpc-strain-fast needs a strain-lift model")
    return FeedforwardAgent(agent, tip_feedforward())

"""Koopman-MPC in strain space: tracks segment strains instead of positions.

The QP stays the same condensed QP; only what it tracks changes. A target shape
(tracking points 1..5, or the tip alone) becomes a target strain profile once per
target: the bounded constant action whose closed-form steady state best matches the
target (a 10-parameter least-squares fit, 0.1-1 s at 50 elements, cached per target),
then that steady state's segment strains. The reference is therefore reachable by
construction within the action bound, and the nonlinear kinematics never enter the
per-step QP. The statics are the arm's closed-form equilibrium
(``soft_shape_envs.statics``, pure numpy: no simulator is imported).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.koopman.edmd import KoopmanModel
from agents.koopman.strain import (
    segment_strains,
)
from agents.mpc.agent import FloatArray, KoopmanMPCAgent
from agents.mpc.settings import MPCSettings
from soft_shape_envs.config import RodConfig
from soft_shape_envs.layout import ACTION_DIM
from soft_shape_envs.statics import fit_constant_action, random_starts, steady_tracking_frames
from soft_shape_envs.targets import SHAPE_TRACKED_POINTS, TIP_TRACKED_POINTS

TIP_STRAIN_RIDGE = 1e-2
"""Weight of the segment strains [rad] in the tip-target fit: 10 actions for 3
coordinates, so prefer the least-bent shape that reaches the tip. (A penalty on the
action norm instead picked a 316 deg curl for the paper's tip target; this one finds
217 deg.)"""


STRAIN_DISTURBANCE_GAIN = 0.3
"""Offset-free filter gain of the strain agent (``MPCSettings.disturbance_gain``): the
model's steady state at 600-1000 N*m/m is off by a few mm; with the estimate C/S/U end
at 0.02/0.00/0.01 cm instead of 0.06/0.17/0.33 cm."""


MAX_ACTION_DELAY_STEPS = 3
"""The strain agents estimate an actuation delay of up to 3 control steps per episode
(``MPCSettings.max_action_delay_steps``; :mod:`agents.mpc.latency`). Unaware, a 1-step
delay left C 7 cm off; estimated, C ends at 0.02 cm under delays of 1 and 3 steps, and
on an undelayed arm the estimate stays 0 and changes nothing."""


def fit_target_action(
    config: RodConfig,
    goal_m: FloatArray,
    max_torque_density: float,
    n_starts: int = 4,
    seed: int = 0,
    tracked_points: tuple[int, ...] | None = None,
) -> tuple[FloatArray, float]:
    """Bounded constant action whose steady state best matches ``goal_m``.

    Args:
        config: the rod (as identified).
        goal_m: (3 * len(tracked_points),) the tracked points' positions [m].
        max_torque_density: action scale [N*m/m].
        tracked_points: the tracking-point indices ``goal_m`` holds (the task's);
            None keeps the two built-in layouts for direct callers: 15 values are
            points 1..5, 3 values the tip. The agent always passes its task's.

    Returns:
        The action (10,) in [-1, 1] and the mean Euclidean residual over the goal
        points [m].
    """
    goal = np.asarray(goal_m, dtype=np.float64).reshape(-1, 3)
    if tracked_points is None:
        tracked_points = SHAPE_TRACKED_POINTS if goal.shape[0] == 5 else TIP_TRACKED_POINTS
    if goal.shape[0] != len(tracked_points):
        raise ValueError(
            f"goal_m has {goal.shape[0]} points, tracked_points {tracked_points} names "
            f"{len(tracked_points)}"
        )
    points = list(tracked_points)
    # fewer goal values than actions: prefer the least-bent of the matching shapes
    ridge = 0.0 if goal.size >= ACTION_DIM else TIP_STRAIN_RIDGE

    def residual(action: FloatArray) -> FloatArray:
        positions, orientations = steady_tracking_frames(config, action, max_torque_density)
        miss = (positions[points] - goal).ravel()
        if not ridge:
            return miss
        return np.concatenate([miss, ridge * segment_strains(orientations)])

    action = fit_constant_action(residual, random_starts(n_starts, 10, seed, include_zero=True))
    positions, _ = steady_tracking_frames(config, action, max_torque_density)
    error = float(np.linalg.norm(positions[points] - goal, axis=1).mean())
    return action, error


class StrainKoopmanMPCAgent(KoopmanMPCAgent):
    """Koopman-MPC on a strain-lift model (``softarm fit --lift strain``).

    Same predict contract as :class:`KoopmanMPCAgent`; the model's outputs are
    ``[positions (18), strains (15)]`` and the QP tracks the 15 strains, offset-free
    (:data:`STRAIN_DISTURBANCE_GAIN` unless the settings say otherwise).

    Attributes:
        target_fits: per target (bytes of ``desired_goal`` and of the tracked points):
            the fitted action and the residual of its steady state to the target [m].
    """

    required_outputs = ("positions", "strains")
    agent_defaults = {
        "disturbance_gain": STRAIN_DISTURBANCE_GAIN,
        "observation_filter_gain": 1.0,
        "max_action_delay_steps": MAX_ACTION_DELAY_STEPS,
    }

    def __init__(self, model: KoopmanModel, settings: MPCSettings | None = None) -> None:
        super().__init__(model, settings)
        rod = model.metadata.get("dataset", {}).get("rod_config")
        if rod is None:
            raise ValueError("strain model has no dataset.rod_config in its metadata")
        self.rod_config = RodConfig.from_dict(rod)
        self._strain_rows = self.outputs.rows("strains")
        self._references: dict[bytes, FloatArray] = {}
        self.target_fits: dict[bytes, dict[str, Any]] = {}

    def _tracking(self, goal: FloatArray) -> tuple[tuple[int, ...], FloatArray]:
        key = np.asarray(goal, dtype=np.float32).tobytes() + bytes(self.tracked_points)
        reference = self._references.get(key)
        if reference is None:
            action, residual = fit_target_action(
                self.rod_config,
                goal,
                self.max_torque_density,
                tracked_points=self.tracked_points,
            )
            positions, orientations = steady_tracking_frames(
                self.rod_config, action, self.max_torque_density
            )
            steady = self.outputs.compute({"positions": positions, "orientations": orientations})
            reference = steady[list(self._strain_rows)]
            self._references[key] = reference
            self.target_fits[key] = {"action": action, "residual_m": residual}
        return self._strain_rows, reference

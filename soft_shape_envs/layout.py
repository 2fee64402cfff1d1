"""Layout of the flat ``observation`` vector of ``SoftArmShape-v0``.

Pure numpy, no PyElastica: agents read observations through this module without
pulling in the simulator.

========================  =========  ==========================================
block                     size       content
========================  =========  ==========================================
``positions``             6 x 3      tracking-point positions p_i [m], lab frame
``orientations``          6 x 3 x 3  R_i in SO(3): columns are the material
                                     directors d1, d2, d3 in the lab frame
``velocities``            6 x 3      tracking-point velocities [m/s], lab frame
``angular_velocities``    6 x 3      element angular velocities [rad/s], in the
                                     local (material) frame
``previous_action``       10         the last applied action, in [-1, 1]
========================  =========  ==========================================

Tracking point 0 is the clamped base, point 5 the tip. Blocks are flattened in C
order and concatenated in the order above (118 values).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

N_TRACKING_POINTS = 6
N_CONTROL_POINTS = 5
ACTION_DIM = 2 * N_CONTROL_POINTS
TIP_INDEX = N_TRACKING_POINTS - 1


@dataclass(frozen=True)
class ObservationLayout:
    """Slices of each block in the flat observation vector."""

    n_points: int = N_TRACKING_POINTS
    action_dim: int = ACTION_DIM

    @property
    def sizes(self) -> dict[str, int]:
        """Size of each block, in order."""
        n = self.n_points
        return {
            "positions": 3 * n,
            "orientations": 9 * n,
            "velocities": 3 * n,
            "angular_velocities": 3 * n,
            "previous_action": self.action_dim,
        }

    @property
    def slices(self) -> dict[str, slice]:
        """Slice of each block in the flat observation."""
        out: dict[str, slice] = {}
        start = 0
        for name, size in self.sizes.items():
            out[name] = slice(start, start + size)
            start += size
        return out

    @property
    def size(self) -> int:
        """Length of the flat observation (118 for 6 points and 10 actions)."""
        return sum(self.sizes.values())

    def positions(self, observation: NDArray[np.floating]) -> NDArray[np.float64]:
        """Tracking-point positions: (..., n_points, 3) [m]."""
        obs = np.asarray(observation, dtype=np.float64)
        return obs[..., self.slices["positions"]].reshape(*obs.shape[:-1], self.n_points, 3)

    def orientations(self, observation: NDArray[np.floating]) -> NDArray[np.float64]:
        """Tracking-point rotation matrices: (..., n_points, 3, 3)."""
        obs = np.asarray(observation, dtype=np.float64)
        block = obs[..., self.slices["orientations"]]
        return block.reshape(*obs.shape[:-1], self.n_points, 3, 3)

    def previous_action(self, observation: NDArray[np.floating]) -> NDArray[np.float64]:
        """Last applied action: (..., action_dim), in [-1, 1]."""
        obs = np.asarray(observation, dtype=np.float64)
        return obs[..., self.slices["previous_action"]]

    def pack(
        self,
        positions: NDArray[np.floating],
        orientations: NDArray[np.floating],
        velocities: NDArray[np.floating],
        angular_velocities: NDArray[np.floating],
        previous_action: NDArray[np.floating],
    ) -> NDArray[np.float32]:
        """Concatenate the blocks into one float32 observation vector."""
        parts = (positions, orientations, velocities, angular_velocities, previous_action)
        return self.pack_batch(*(np.asarray(p)[None] for p in parts))[0]

    def pack_batch(
        self,
        positions: NDArray[np.floating],
        orientations: NDArray[np.floating],
        velocities: NDArray[np.floating],
        angular_velocities: NDArray[np.floating],
        previous_action: NDArray[np.floating],
    ) -> NDArray[np.float32]:
        """:meth:`pack` for a batch: each block has a leading (n_envs,) axis; returns
        (n_envs, size) float32 (the same values row by row)."""
        parts = (positions, orientations, velocities, angular_velocities, previous_action)
        n_envs = np.shape(positions)[0]
        flat = [np.reshape(p, (n_envs, -1)) for p in parts]
        return np.concatenate(flat, axis=1).astype(np.float32)


OBSERVATION_LAYOUT = ObservationLayout()

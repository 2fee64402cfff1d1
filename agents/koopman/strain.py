"""Strain-space observables: relative rotations between consecutive tracking frames.

For tracking frames R_0 .. R_5 (columns d1, d2, d3 in the lab frame) the segment
strain is the rotation vector of R_i^T R_{i+1}, i.e. the rotation from frame i to frame
i + 1 expressed in frame i [rad]: its first two components are the segment's bending
angles about d1 and d2 (curvature x segment length), the third its twist. With torques
only, the static curvature is the internal moment over EI and the moment is linear in
the torque, so these coordinates evolve almost linearly even at large deflection; the
nonlinearity (the rod's kinematics) moves to the map from strains to positions.

The strain lift uses the paper's delay lift on extended outputs
``y = [positions (18), strains (15)]``: ``z = [y_k, y_{k-1}, u_{k-1}, 1]`` (77 dims for
d = 1). Positions stay in the state, so the model still predicts them (Eq. 11 is
computed on them) and the paper's lift is the special case without strains.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
N_POSITION_OUTPUTS = 18
N_STRAIN_OUTPUTS = 15
N_STRAIN_MODEL_OUTPUTS = N_POSITION_OUTPUTS + N_STRAIN_OUTPUTS
STRAIN_ROWS = tuple(range(N_POSITION_OUTPUTS, N_STRAIN_MODEL_OUTPUTS))
POSITION_ROWS = tuple(range(N_POSITION_OUTPUTS))


def log_so3(rotations: FloatArray) -> FloatArray:
    """Rotation vectors of rotation matrices: (..., 3, 3) -> (..., 3) [rad], angle < pi."""
    rotations = np.asarray(rotations, dtype=np.float64)
    cos_angle = np.clip((np.trace(rotations, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos_angle)
    skew = np.stack(
        [
            rotations[..., 2, 1] - rotations[..., 1, 2],
            rotations[..., 0, 2] - rotations[..., 2, 0],
            rotations[..., 1, 0] - rotations[..., 0, 1],
        ],
        axis=-1,
    )
    sin_angle = np.sin(angle)
    # angle / (2 sin angle) -> 1/2 + angle^2 / 12 as angle -> 0
    small = angle < 1e-6
    factor = np.where(small, 0.5 + angle**2 / 12.0, angle / (2.0 * np.where(small, 1.0, sin_angle)))
    return skew * factor[..., None]


def segment_strains(orientations: FloatArray) -> FloatArray:
    """Strains of the 5 segments between 6 tracking frames: (..., 6, 3, 3) -> (..., 15).

    Row-major per segment: (bend about d1, bend about d2, twist) [rad].
    """
    frames = np.asarray(orientations, dtype=np.float64)
    relative = np.swapaxes(frames[..., :-1, :, :], -1, -2) @ frames[..., 1:, :, :]
    strains = log_so3(relative)
    return strains.reshape(*strains.shape[:-2], -1)


def strain_outputs(positions: FloatArray, orientations: FloatArray) -> FloatArray:
    """Extended outputs ``[positions (18), strains (15)]``: (..., 33)."""
    positions = np.asarray(positions, dtype=np.float64)
    flat = positions.reshape(*positions.shape[:-2], -1)
    return np.concatenate([flat, segment_strains(orientations)], axis=-1)

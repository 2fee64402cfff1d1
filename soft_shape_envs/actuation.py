"""Spline torque actuation: 5 control points per direction -> torques on every element.

The torque density along the arm in each bending direction (local d1 = normal,
local d2 = binormal) is a natural cubic spline through 7 knots equally spaced on
[0, L]: zero at the base, the 5 control points, zero at the tip. No twist torque.
The spline is linear in the control points, so it is one precomputed basis matrix.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline

from soft_shape_envs.layout import ACTION_DIM, N_CONTROL_POINTS


def spline_basis(n_elements: int, length_m: float) -> NDArray[np.float64]:
    """Basis mapping control-point values to the spline at element centres.

    Returns:
        (n_elements, 5): column j is the spline of unit value at control point j,
        zero at the other knots and at both ends.
    """
    knots = np.linspace(0.0, length_m, N_CONTROL_POINTS + 2)
    centres = (np.arange(n_elements) + 0.5) * (length_m / n_elements)
    values = np.zeros((N_CONTROL_POINTS + 2, N_CONTROL_POINTS))
    values[1:-1] = np.eye(N_CONTROL_POINTS)
    return np.asarray(CubicSpline(knots, values, bc_type="natural")(centres), dtype=np.float64)


class SplineTorqueMap:
    """Maps a normalised action in [-1, 1]^10 to element torques in the material frame.

    Args:
        n_elements: rod elements.
        length_m: rod length [m].
        max_torque_density: torque density [N*m/m] of a control point at action 1.
    """

    def __init__(self, n_elements: int, length_m: float, max_torque_density: float) -> None:
        self.max_torque_density = float(max_torque_density)
        element_length = length_m / n_elements
        # torque per element [N*m] = density at the centre [N*m/m] * element length [m]
        self._basis = spline_basis(n_elements, length_m) * (
            self.max_torque_density * element_length
        )

    def element_torques(self, action: NDArray[np.floating], out: NDArray[np.float64]) -> None:
        """Write element torques (3, n_elements) [N*m] for ``action`` (10,) into ``out``.

        Row 0 is the d1 (normal) torque, row 1 the d2 (binormal) torque, row 2 (twist) 0.
        """
        out[0] = self._basis @ action[:N_CONTROL_POINTS]
        out[1] = self._basis @ action[N_CONTROL_POINTS:ACTION_DIM]
        out[2] = 0.0

    def torque_densities(self, action: NDArray[np.floating]) -> NDArray[np.float64]:
        """Control-point torque densities [N*m/m] of an action: (..., 10)."""
        return np.asarray(action, dtype=np.float64) * self.max_torque_density

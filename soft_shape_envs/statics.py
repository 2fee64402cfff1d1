"""Closed-form static equilibrium of the torque-driven arm (no simulation needed).

With torques only (no gravity, no external forces) the internal force is zero, so the
balance of couples of PyElastica's discretisation reduces to: the material-frame moment
at the boundary between elements j and j + 1 is the sum of the element torques beyond
it, and the curvature there is that moment over the bending (twist) stiffness. The
frames and node positions then follow by integrating from the clamped base. Without
twist torque the twist stays zero, so the kappa x B kappa term vanishes and the result
is exact for the discrete rod; ``tests/soft_shape_envs/test_statics.py`` checks it
against PyElastica's long-time state.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from soft_shape_envs.actuation import SplineTorqueMap
from soft_shape_envs.config import RodConfig


def rotation_matrix(rotation_vector: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rodrigues' formula: exp([v]_x) for a rotation vector v (3,)."""
    theta = float(np.linalg.norm(rotation_vector))
    if theta < 1e-15:
        return np.eye(3)
    k = rotation_vector / theta
    skew = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(theta) * skew + (1.0 - math.cos(theta)) * (skew @ skew)


def equilibrium_from_element_torques(
    config: RodConfig, element_torques: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Static node positions and directors for element torques held constant.

    Args:
        config: the rod.
        element_torques: (3, n_elements) [N*m], material frame (d1, d2, twist).

    Returns:
        positions (3, n_elements + 1) [m] and directors (3, 3, n_elements) (rows d1, d2,
        d3), in PyElastica's layout.
    """
    n = config.n_elements
    ds = config.element_length_m
    area_moment = math.pi * config.radius_m**4 / 4.0
    stiffness = np.array(
        [
            config.youngs_modulus_pa * area_moment,
            config.youngs_modulus_pa * area_moment,
            config.shear_modulus_pa * 2.0 * area_moment,
        ]
    )
    # moment at boundary j|j+1 = sum of torques on elements j+1 .. n-1
    tail_sums = np.cumsum(element_torques[:, ::-1], axis=1)[:, ::-1]
    moments = tail_sums[:, 1:]  # (3, n-1)
    curvatures = moments / stiffness[:, None]
    directors = np.empty((3, 3, n))
    directors[:, :, 0] = np.eye(3)[[0, 1, 2]]  # rows d1 = x, d2 = y, d3 = z
    for j in range(n - 1):
        # Q_{j+1} Q_j^T = exp(-[kappa_j ds]_x) in PyElastica's convention
        directors[:, :, j + 1] = rotation_matrix(-curvatures[:, j] * ds) @ directors[:, :, j]
    tangents = directors[2]  # (3, n): d3 of each element
    positions = np.zeros((3, n + 1))
    positions[:, 1:] = np.cumsum(tangents * ds, axis=1)
    return positions, directors


def steady_tracking_points(
    config: RodConfig, action: NDArray[np.floating], max_torque_density: float
) -> NDArray[np.float64]:
    """Steady-state tracking-point positions (6, 3) [m] for a constant action."""
    torque_map = SplineTorqueMap(config.n_elements, config.length_m, max_torque_density)
    torques = np.zeros((3, config.n_elements))
    torque_map.element_torques(np.asarray(action, dtype=np.float64), torques)
    positions, _ = equilibrium_from_element_torques(config, torques)
    return positions[:, config.tracking_nodes()].T.copy()


def steady_tracking_frames(
    config: RodConfig, action: NDArray[np.floating], max_torque_density: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Steady tracking-point positions (6, 3) [m] and orientations (6, 3, 3) (columns
    d1, d2, d3, as in the observation) for a constant action."""
    torque_map = SplineTorqueMap(config.n_elements, config.length_m, max_torque_density)
    torques = np.zeros((3, config.n_elements))
    torque_map.element_torques(np.asarray(action, dtype=np.float64), torques)
    positions, directors = equilibrium_from_element_torques(config, torques)
    nodes = np.array(config.tracking_nodes())
    elements = np.maximum(nodes - 1, 0)
    orientations = np.transpose(directors[:, :, elements], (2, 1, 0))
    return positions[:, nodes].T.copy(), orientations.copy()


def random_starts(
    n_starts: int, size: int, seed: int, include_zero: bool = False
) -> list[NDArray[np.float64]]:
    """Start points for :func:`fit_constant_action`: uniform in [-1, 1]^size from
    ``np.random.default_rng(seed)`` (``n_starts`` in all; the first one is the zero
    action when ``include_zero``)."""
    rng = np.random.default_rng(seed)
    starts = [np.zeros(size)] if include_zero else []
    starts += [rng.uniform(-1.0, 1.0, size) for _ in range(n_starts - len(starts))]
    return starts


def fit_constant_action(
    residual: Callable[[NDArray[np.float64]], NDArray[np.float64]],
    starts: Sequence[NDArray[np.floating]],
    bound: float = 1.0,
) -> NDArray[np.float64]:
    """Multi-start bounded least squares over constant actions (the shooting method).

    The steady state is cheap (:func:`steady_tracking_frames`, milliseconds), so each
    start is a full ``scipy.optimize.least_squares`` solve within ``[-bound, bound]``.

    Args:
        residual: parameters -> residual vector, e.g. the steady state's miss [m].
        starts: initial parameters, one solve each.
        bound: box bound on every parameter (1: the action space).

    Returns:
        The parameters of the solve with the least cost (the first of equal ones).
    """
    from scipy.optimize import least_squares

    if not starts:
        raise ValueError("fit_constant_action needs at least one start")
    results = (least_squares(residual, start, bounds=(-bound, bound)) for start in starts)
    best = min(results, key=lambda result: result.cost)
    return np.asarray(best.x, dtype=np.float64)

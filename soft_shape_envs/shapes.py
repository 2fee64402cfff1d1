"""Letter references by a shooting method on the closed-form statics.

Each letter is a planar curve in the x-z plane, given by its tangent angle phi(s)
from +z (towards +x) along the arc length s in [0, L]; the rod is inextensible at
steady state, so the curve's points at the nodes' arc lengths are compared with the
nodes. The shooting method searches the constant action (the binormal spline's 5
control points within a bound; the normal spline stays zero, so the letter is planar)
whose steady state best matches the curve at every node, from several starts, and
keeps the residual as metadata.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from soft_shape_envs.actuation import SplineTorqueMap
from soft_shape_envs.config import RodConfig
from soft_shape_envs.statics import (
    equilibrium_from_element_torques,
    fit_constant_action,
    random_starts,
)

TangentAngle = Callable[[NDArray[np.float64]], NDArray[np.float64]]


@dataclass(frozen=True)
class LetterCurve:
    """A planar letter: tangent angle phi(s / L) [rad] from +z towards +x."""

    name: str
    description: str
    tangent_angle: TangentAngle


LETTER_CURVES: dict[str, LetterCurve] = {
    "C": LetterCurve(
        "C",
        "arc of constant curvature turning 3*pi/4 (135 deg): a C open to the side",
        lambda u: -0.75 * math.pi * u,
    ),
    "S": LetterCurve(
        "S",
        "two opposite arcs, each turning pi/2: an S standing on its lower end",
        lambda u: -0.5 * math.pi * (2.0 * np.minimum(u, 0.5) - 2.0 * np.maximum(u - 0.5, 0.0)),
    ),
    "U": LetterCurve(
        "U",
        "half circle turning pi (180 deg): an inverted U",
        lambda u: -math.pi * u,
    ),
}


def curve_points(curve: LetterCurve, config: RodConfig) -> NDArray[np.float64]:
    """The letter curve at the node arc lengths: (n_elements + 1, 3) [m]."""
    n = config.n_elements
    ds = config.element_length_m
    # integrate the tangent at element midpoints, as the rod's nodes are
    midpoints = (np.arange(n) + 0.5) / n
    phi = curve.tangent_angle(midpoints)
    steps = np.stack([np.sin(phi), np.zeros(n), np.cos(phi)], axis=1) * ds
    points = np.zeros((n + 1, 3))
    points[1:] = np.cumsum(steps, axis=0)
    return points


def fit_letter(
    curve: LetterCurve,
    config: RodConfig,
    bound_n_m_per_m: float,
    n_starts: int = 8,
    seed: int = 0,
) -> dict[str, Any]:
    """Shooting method: the bounded constant action whose steady state best fits ``curve``.

    Returns:
        JSON-ready record: torque densities [N*m/m] (10,), the steady tracking points
        (6, 3) [m], the curve's points at the tracking nodes, mean residual over the
        tracking points and over all nodes [m].
    """
    reference = curve_points(curve, config)
    torque_map = SplineTorqueMap(config.n_elements, config.length_m, bound_n_m_per_m)
    torques = np.zeros((3, config.n_elements))

    def node_positions(action: NDArray[np.float64]) -> NDArray[np.float64]:
        torque_map.element_torques(action, torques)
        positions, _ = equilibrium_from_element_torques(config, torques)
        return positions.T

    def planar_action(binormal: NDArray[np.float64]) -> NDArray[np.float64]:
        # the letters lie in the x-z plane: only the d2 (binormal) spline bends there
        return np.concatenate([np.zeros(5), binormal])

    def residual(binormal: NDArray[np.float64]) -> NDArray[np.float64]:
        return (node_positions(planar_action(binormal)) - reference)[1:].ravel()

    binormal = fit_constant_action(residual, random_starts(n_starts, 5, seed))
    action = planar_action(binormal)
    nodes = node_positions(action)
    tracking = config.tracking_nodes()
    node_errors = np.linalg.norm(nodes - reference, axis=1)
    return {
        "description": curve.description,
        "torque_densities_n_m_per_m": (action * bound_n_m_per_m).round(6).tolist(),
        "tracking_points_m": nodes[tracking].round(9).tolist(),
        "letter_curve_tracking_points_m": reference[tracking].round(9).tolist(),
        "mean_residual_tracking_points_m": float(node_errors[tracking[1:]].mean()),
        "mean_residual_nodes_m": float(node_errors[1:].mean()),
    }


def generate_letters(
    config: RodConfig, bound_n_m_per_m: float, n_starts: int = 8
) -> dict[str, Any]:
    """The ``data/letters.json`` document for every letter."""
    return {
        "format_version": 1,
        "generator": "soft_shape_envs.shapes.generate_letters (softarm shapes)",
        "rod_config": config.to_dict(),
        "bound_n_m_per_m": bound_n_m_per_m,
        "letters": {
            name: fit_letter(curve, config, bound_n_m_per_m, n_starts)
            for name, curve in LETTER_CURVES.items()
        },
    }


def dumps(document: dict[str, Any]) -> str:
    return json.dumps(document, indent=1, sort_keys=True) + "\n"

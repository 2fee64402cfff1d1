"""Headless matplotlib frames of the arm (centreline, tracking points, targets)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

FRAME_SIZE_PX = (480, 480)


class ArmRenderer:
    """Draws 3D frames of the arm; one matplotlib figure reused across frames.

    Args:
        length_m: rod length, sets the axis limits.
        human: show the figure in a window instead of only rasterising it.
    """

    def __init__(self, length_m: float, human: bool = False) -> None:
        import matplotlib

        if not human:
            matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        self._plt = plt
        self._human = human
        width, height = FRAME_SIZE_PX
        if human:
            plt.ion()
            self._figure = plt.figure(figsize=(width / 100, height / 100), dpi=100)
        else:
            from matplotlib.figure import Figure

            self._figure = Figure(figsize=(width / 100, height / 100), dpi=100)
            FigureCanvasAgg(self._figure)
        self._axes: Any = self._figure.add_subplot(projection="3d")
        self._length = length_m

    def draw(
        self,
        centreline_m: NDArray[np.floating],
        tracking_m: NDArray[np.floating],
        target_m: NDArray[np.floating],
        time_s: float,
    ) -> NDArray[np.uint8]:
        """One frame (H, W, 3) uint8: rod (n_nodes, 3), points (6, 3), targets (k, 3)."""
        ax = self._axes
        ax.cla()
        limit = self._length
        ax.set_xlim(-limit, limit)
        ax.set_ylim(-limit, limit)
        ax.set_zlim(-0.2 * limit, 1.1 * limit)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        ax.plot(*np.asarray(centreline_m).T, color="tab:green", linewidth=4, label="arm")
        ax.scatter(*np.asarray(tracking_m).T, color="gold", edgecolor="k", s=30, label="tracking")
        ax.scatter(*np.asarray(target_m).T, color="tab:red", marker="x", s=60, label="target")
        ax.set_title(f"t = {time_s:.2f} s")
        ax.legend(loc="upper left", fontsize=7)
        canvas = self._figure.canvas
        canvas.draw()
        frame = np.asarray(canvas.buffer_rgba())[..., :3].copy()  # type: ignore[attr-defined]
        if self._human:
            self._plt.pause(0.001)
        return frame

    def close(self) -> None:
        if self._human:
            self._plt.close(self._figure)


def plot_letters(document: dict[str, Any], path: Any) -> None:
    """Figure of the letter references: the steady shape, its tracking points, the curve."""
    from matplotlib.figure import Figure

    from soft_shape_envs.actuation import SplineTorqueMap
    from soft_shape_envs.config import RodConfig
    from soft_shape_envs.shapes import LETTER_CURVES, curve_points
    from soft_shape_envs.statics import equilibrium_from_element_torques

    config = RodConfig.from_dict(document["rod_config"])
    letters = document["letters"]
    figure = Figure(figsize=(4 * len(letters), 4.2), dpi=100)
    for k, (name, entry) in enumerate(letters.items()):
        ax = figure.add_subplot(1, len(letters), k + 1)
        torques = np.zeros((3, config.n_elements))
        SplineTorqueMap(config.n_elements, config.length_m, 1.0).element_torques(
            np.asarray(entry["torque_densities_n_m_per_m"]), torques
        )
        nodes, _ = equilibrium_from_element_torques(config, torques)
        curve = curve_points(LETTER_CURVES[name], config)
        points = np.asarray(entry["tracking_points_m"])
        ax.plot(curve[:, 0], curve[:, 2], "--", color="gray", label="letter curve")
        ax.plot(nodes[0], nodes[2], color="tab:green", linewidth=4, label="steady state")
        ax.scatter(
            points[:, 0],
            points[:, 2],
            color="gold",
            edgecolor="k",
            zorder=3,
            label="tracking points",
        )
        ax.set_aspect("equal")
        ax.set_title(f"{name}: residual {entry['mean_residual_tracking_points_m'] * 100:.1f} cm")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("z [m]")
        if k == 0:
            ax.legend(fontsize=7)
    from pathlib import Path

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    figure.tight_layout()
    figure.savefig(path)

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
        frame = np.asarray(canvas.buffer_rgba())[..., :3].copy()
        if self._human:
            self._plt.pause(0.001)
        return frame

    def close(self) -> None:
        if self._human:
            self._plt.close(self._figure)

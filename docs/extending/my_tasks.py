"""my_tasks.py: your own tasks, in your own module anywhere on the Python path."""

import numpy as np

from soft_shape_envs import CurveTask, PointsTask, register_task

register_task(
    PointsTask(
        name="lean",
        description="points 3 and 5 leaning towards +x",
        tracked_points=(3, 5),
        points_m=[[0.15, 0.0, 0.56], [0.35, 0.0, 0.90]],
    )
)
register_task(
    CurveTask(
        name="hook",
        description="a J: straight, then a quarter turn",
        tangent_angle=lambda u: -0.5 * np.pi * np.clip(2 * u - 1, 0, 1),
    )
)

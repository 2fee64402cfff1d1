"""Soft-arm shape-control environments on PyElastica physics.

``import soft_shape_envs`` registers ``SoftArmShape-v0`` and one id per task
(:func:`task_env_id`: ``SoftArmShapeC-v0`` is ``SoftArmShape-v0`` with ``target="C"``)
without importing PyElastica (the env module is loaded by ``gymnasium.make``), so
``agents`` can import the pure modules (``layout``, ``dataset``) without the simulator.

Extending: :func:`register_task` adds a task (any :class:`Task`: :class:`TipTask`,
:class:`PointsTask`, :class:`CurveTask`, :class:`SamplerTask`), from your own module;
make it a plugin (:mod:`soft_shape_envs.plugins`) so that ``softarm`` sees it too.
"""

from __future__ import annotations

from soft_shape_envs.plugins import PLUGIN_GROUP, load_plugins
from soft_shape_envs.settings import EnvSettings
from soft_shape_envs.tasks import (
    ENV_ID,
    MAX_EPISODE_STEPS,
    TASKS,
    CurveTask,
    LetterTask,
    PointsTask,
    RandomTargetTask,
    SamplerTask,
    Task,
    TaskContext,
    TipTask,
    get_task,
    register_task,
    task_env_id,
    task_names,
)

__version__ = "0.1.0"
__all__ = [
    "ENV_ID",
    "MAX_EPISODE_STEPS",
    "PLUGIN_GROUP",
    "TASKS",
    "CurveTask",
    "EnvSettings",
    "LetterTask",
    "PointsTask",
    "RandomTargetTask",
    "SamplerTask",
    "Task",
    "TaskContext",
    "TipTask",
    "__version__",
    "get_task",
    "load_plugins",
    "register_task",
    "task_env_id",
    "task_names",
]

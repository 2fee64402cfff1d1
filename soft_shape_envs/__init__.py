"""Soft-arm shape-control environments on PyElastica physics.

``import soft_shape_envs`` registers ``SoftArmShape-v0`` and one id per task
(``soft_shape_envs.tasks.task_env_id``: ``SoftArmShapeC-v0`` is
``SoftArmShape-v0`` with ``target="C"``) without importing PyElastica (the env module
is loaded by ``gymnasium.make``), so ``agents`` can import the pure modules
(``layout``, ``dataset``) without the simulator.
"""

from __future__ import annotations

from soft_shape_envs.plugins import PLUGIN_GROUP, load_plugins
from soft_shape_envs.tasks import ENV_ID, MAX_EPISODE_STEPS, task_env_id

__version__ = "0.1.0"
__all__ = [
    "ENV_ID",
    "MAX_EPISODE_STEPS",
    "PLUGIN_GROUP",
    "__version__",
    "load_plugins",
    "task_env_id",
]

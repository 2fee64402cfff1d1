"""Soft-arm shape-control environments on PyElastica physics.

``import soft_shape_envs`` registers ``SoftArmShape-v0`` without importing PyElastica
(the env module is loaded by ``gymnasium.make``), so ``agents`` can import the pure
modules (``layout``, ``dataset``) without the simulator.
"""

from __future__ import annotations

import gymnasium as gym

__version__ = "0.1.0"
__all__ = ["ENV_ID", "__version__"]

ENV_ID = "SoftArmShape-v0"
MAX_EPISODE_STEPS = 300

if ENV_ID not in gym.registry:
    gym.register(
        id=ENV_ID,
        entry_point="soft_shape_envs.arm_shape_v0:SoftArmShapeEnv",
        # gym.make_vec(ENV_ID, num_envs=K, vectorization_mode="vector_entry_point")
        vector_entry_point="soft_shape_envs.vector:SoftArmShapeVectorEnv",
        max_episode_steps=MAX_EPISODE_STEPS,
    )

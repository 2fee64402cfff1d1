from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import pytest

import soft_shape_envs  # noqa: F401  (registers the env)

SMALL_ROD = {"n_elements": 10}


@pytest.fixture
def make_env() -> Callable[..., gym.Env[Any, Any]]:
    """A small, fast env (10 elements); kwargs override."""
    created: list[gym.Env[Any, Any]] = []

    def factory(**kwargs: Any) -> gym.Env[Any, Any]:
        env = gym.make("SoftArmShape-v0", **{**SMALL_ROD, **kwargs})
        created.append(env)
        return env

    yield factory
    for env in created:
        env.close()

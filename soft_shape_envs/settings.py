"""``EnvSettings``: every argument of ``SoftArmShape-v0`` in one validated object.

Both :class:`~soft_shape_envs.arm_shape_v0.SoftArmShapeEnv` and
:class:`~soft_shape_envs.vector.SoftArmShapeVectorEnv` take it (``settings=``) or
the same names as keywords (``gym.make("SoftArmShape-v0", target="S", n_elements=20)``),
which :meth:`EnvSettings.from_kwargs` turns into one. No PyElastica here: building
and checking settings is cheap.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from soft_shape_envs.config import RodConfig
from soft_shape_envs.perturbations import (
    check_action_delay_steps,
    check_observation_noise_std,
    noise_scales,
)
from soft_shape_envs.targets import (
    PAPER_TIP_TARGET_M,
    RANDOM_TARGET_SPLITS,
    RandomTargetSplit,
    custom_target,
    tip_target,
)
from soft_shape_envs.tasks import PointsTask, Task, get_task, task_names

DEFAULT_MAX_TORQUE_DENSITY = 1000.0
"""[N*m/m]: the paper's tip target needs strong curling (see the env's Arguments)."""


class UnknownArgumentError(TypeError, ValueError):
    """An env keyword that is neither an env argument nor a ``RodConfig`` field.

    A ``TypeError`` worded as Python's own (``__init__() got an unexpected keyword
    argument 'frameskip'``), because clients probe optional arguments and drop them
    only on a ``TypeError`` (TorchRL's ``GymEnv`` passes ``frameskip``); also a
    ``ValueError``, the suite's error for a bad env argument.
    """


@dataclass(frozen=True)
class EnvSettings:
    """The arguments of ``SoftArmShape-v0``: the Arguments table of
    :class:`~soft_shape_envs.arm_shape_v0.SoftArmShapeEnv` documents each field (type,
    default, unit) and a test holds that table against these fields.

    Construction checks every field (``ValueError`` naming a bad one) and normalises
    it: ``target`` a task name of :data:`soft_shape_envs.tasks.TASKS` or (5, 3)
    positions stored as nested tuples; numbers as floats.
    """

    target: str | tuple[tuple[float, ...], ...] = "tip"
    tip_target: tuple[float, float, float] = PAPER_TIP_TARGET_M
    max_torque_density: float = DEFAULT_MAX_TORQUE_DENSITY
    ctrl_cost_weight: float = 1e-4
    success_threshold_m: float = 0.01
    random_target_scale: float = 0.3
    random_target_split: RandomTargetSplit = "any"
    observation_noise_std: float = 0.0
    action_delay_steps: int = 0
    rod_config: RodConfig = field(default_factory=RodConfig)

    def __post_init__(self) -> None:
        if isinstance(self.target, str):
            try:
                get_task(self.target)
            except ValueError:
                raise ValueError(
                    f"target must be a registered task ({', '.join(task_names())}) or a "
                    f"(5, 3) array, got {self.target!r}"
                ) from None
        else:
            points = custom_target(self.target).points_m
            self._set("target", tuple(tuple(row) for row in points.tolist()))
        self._set("tip_target", tuple(float(v) for v in tip_target(self.tip_target).points_m[0]))
        self._set("max_torque_density", _positive("max_torque_density", self.max_torque_density))
        self._set("ctrl_cost_weight", _non_negative("ctrl_cost_weight", self.ctrl_cost_weight))
        self._set("success_threshold_m", _positive("success_threshold_m", self.success_threshold_m))
        scale = _positive("random_target_scale", self.random_target_scale)
        if scale > 1.0:
            raise ValueError(f"random_target_scale must be <= 1, got {scale}")
        self._set("random_target_scale", scale)
        if self.random_target_split not in RANDOM_TARGET_SPLITS:
            raise ValueError(
                f"random_target_split must be one of {RANDOM_TARGET_SPLITS}, "
                f"got {self.random_target_split!r}"
            )
        self._set("observation_noise_std", check_observation_noise_std(self.observation_noise_std))
        self._set("action_delay_steps", check_action_delay_steps(self.action_delay_steps))
        if self.rod_config is None:
            self._set("rod_config", RodConfig())
        if not isinstance(self.rod_config, RodConfig):
            raise ValueError(f"rod_config must be a RodConfig, got {self.rod_config!r}")

    def _set(self, name: str, value: Any) -> None:
        object.__setattr__(self, name, value)

    @classmethod
    def from_kwargs(
        cls, settings: EnvSettings | None = None, owner: str = "SoftArmShapeEnv", **kwargs: Any
    ) -> EnvSettings:
        """``settings`` (default: all defaults) with ``kwargs`` replaced.

        Args:
            settings: the starting point.
            owner: the class named in the error for an unknown keyword.
            **kwargs: :class:`EnvSettings` fields (``rod_config=None`` means Table I)
                and :class:`~soft_shape_envs.config.RodConfig` fields, which replace
                those of ``rod_config`` (``n_elements=20``, ``gravity=True``).

        Raises:
            UnknownArgumentError: a keyword is neither (a ``TypeError`` and a
                ``ValueError``).
            ValueError: a value is bad; the message names it.
        """
        base = cls() if settings is None else settings
        if not isinstance(base, EnvSettings):
            raise ValueError(f"settings must be an EnvSettings, got {base!r}")
        own = {f.name for f in fields(cls)}
        rod_fields = {f.name for f in fields(RodConfig)}
        unknown = [name for name in kwargs if name not in own | rod_fields]
        if unknown:
            raise UnknownArgumentError(
                f"{owner}.__init__() got an unexpected keyword argument {unknown[0]!r} "
                f"(unknown: {unknown}; env arguments: {sorted(own)}; RodConfig fields: "
                f"{sorted(rod_fields)})"
            )
        changes = {name: kwargs[name] for name in own & set(kwargs)}
        rod = changes.pop("rod_config", base.rod_config)
        rod = RodConfig() if rod is None else rod  # None: Table I
        overrides = {name: kwargs[name] for name in rod_fields & set(kwargs)}
        if overrides:
            if not isinstance(rod, RodConfig):
                raise ValueError(f"rod_config must be a RodConfig, got {rod!r}")
            rod = replace(rod, **overrides)
        return replace(base, rod_config=rod, **changes)

    @property
    def task(self) -> Task:
        """The task ``target`` names, or a :class:`~soft_shape_envs.tasks.PointsTask`
        named ``"custom"`` for a (5, 3) array."""
        if isinstance(self.target, str):
            return get_task(self.target)
        return PointsTask(name="custom", description="a target= array", points_m=self.target)

    @property
    def target_points_m(self) -> NDArray[np.float64] | None:
        """The (5, 3) ``target`` array [m], or None for a task name."""
        return None if isinstance(self.target, str) else np.array(self.target)

    def noise_scales(self) -> NDArray[np.float64]:
        """(observation size,) noise standard deviation per observation entry."""
        return noise_scales(self.observation_noise_std, self.rod_config.length_m)

    def to_kwargs(self) -> dict[str, Any]:
        """The keywords that rebuild these settings, JSON-ready: the fields that differ
        from the defaults, arrays as nested lists and ``rod_config`` as its changed
        fields (``{"target": "S", "n_elements": 20}``)."""
        defaults, out = EnvSettings(), {}
        for item in fields(self):
            if item.name != "rod_config" and getattr(self, item.name) != getattr(
                defaults, item.name
            ):
                out[item.name] = json_ready(getattr(self, item.name))
        rod, table_one = self.rod_config.to_dict(), RodConfig().to_dict()
        out.update({name: value for name, value in rod.items() if value != table_one[name]})
        return out


def json_ready(value: Any) -> Any:
    """``value`` with numpy arrays and scalars, tuples and nested ones as JSON types."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (tuple, list)):
        return [json_ready(item) for item in value]
    if isinstance(value, Mapping):
        return {key: json_ready(item) for key, item in value.items()}
    return value


def _positive(name: str, value: Any) -> float:
    if not (_real(value) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return float(value)


def _non_negative(name: str, value: Any) -> float:
    if not (_real(value) and math.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be a non-negative finite number, got {value!r}")
    return float(value)


def _real(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)

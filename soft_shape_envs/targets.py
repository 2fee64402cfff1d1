"""Task targets: the tip set point, the letters C / S / U, custom and random shapes.

A target is the positions of the tracking points a task scores: the 5 non-base points
(5, 3) [m] for a shape, the tip (1, 3) [m] for the tip task, any subset of points 1..5
for a task of :mod:`soft_shape_envs.tasks`. The letters are *physics steady states*: a
shooting method (``soft_shape_envs.shapes``) found the constant action whose static
equilibrium best matches each letter curve; ``data/letters.json`` ships that action,
the curve it was fitted to and the fit residual. At construction the env recomputes
the steady state of the shipped action on its own rod (closed-form statics,
milliseconds), so a letter is reachable by construction on every rod configuration,
not only the default one.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from soft_shape_envs.config import RodConfig
from soft_shape_envs.layout import N_TRACKING_POINTS, TIP_INDEX

# soft_shape_envs.statics (scipy's splines) is imported where a steady state is computed,
# so that `import soft_shape_envs` and `softarm --help` stay light

PAPER_TIP_TARGET_M = (0.1, 0.2, 0.3)
LETTERS_FORMAT_VERSION = 1
TIP_TRACKED_POINTS = (TIP_INDEX,)
"""Tracking-point indices the tip task scores (0 is the fixed base)."""
SHAPE_TRACKED_POINTS = tuple(range(1, N_TRACKING_POINTS))
"""Tracking-point indices a shape task scores: every point but the fixed base."""


@dataclass(frozen=True)
class Target:
    """A task's goal.

    Attributes:
        name: the task's name (``"custom"`` for an array given as ``target=``).
        points_m: (len(tracked_points), 3) positions of the tracked points [m].
        tracked_points: tracking-point indices the target names, increasing, in 1..5
            (0 is the fixed base).
        action: the constant action whose steady state is the target, if known.
    """

    name: str
    points_m: NDArray[np.float64]
    tracked_points: tuple[int, ...] = SHAPE_TRACKED_POINTS
    action: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        check_tracked_points(self.tracked_points)
        shape = (len(self.tracked_points), 3)
        if self.points_m.shape != shape or not np.isfinite(self.points_m).all():
            raise ValueError(
                f"target {self.name!r}: points_m must be {shape} finite positions [m] of "
                f"tracking points {self.tracked_points}, got shape {self.points_m.shape}"
            )

    @property
    def tracked_indices(self) -> list[int]:
        """:attr:`tracked_points` as a list (index arrays)."""
        return list(self.tracked_points)

    @property
    def goal(self) -> NDArray[np.float32]:
        """The flat ``desired_goal`` vector."""
        return self.points_m.reshape(-1).astype(np.float32)


def check_tracked_points(points: tuple[int, ...]) -> tuple[int, ...]:
    """``points`` if it is a non-empty increasing tuple of indices in 1..5, else
    ``ValueError`` (the base, point 0, never moves: it cannot be a goal)."""
    valid = (
        isinstance(points, tuple)
        and len(points) > 0
        and all(isinstance(p, int) and 1 <= p <= TIP_INDEX for p in points)
        and list(points) == sorted(set(points))
    )
    if not valid:
        raise ValueError(
            f"tracked_points must be increasing tracking-point indices in 1..{TIP_INDEX} "
            f"(a tuple of ints), got {points!r}"
        )
    return points


def steady_target(
    name: str,
    config: RodConfig,
    action: NDArray[np.float64],
    max_torque_density: float,
    tracked_points: tuple[int, ...] = SHAPE_TRACKED_POINTS,
) -> Target:
    """The target that is the steady state of the constant ``action`` on ``config``."""
    from soft_shape_envs.statics import steady_tracking_points

    points = steady_tracking_points(config, action, max_torque_density)[list(tracked_points)]
    return Target(name=name, points_m=points, tracked_points=tracked_points, action=action)


@lru_cache(maxsize=1)
def letter_library() -> dict[str, Any]:
    """The shipped letter references (``soft_shape_envs/data/letters.json``)."""
    text = resources.files("soft_shape_envs").joinpath("data/letters.json").read_text()
    data: dict[str, Any] = json.loads(text)
    if data.get("format_version") != LETTERS_FORMAT_VERSION:
        raise ValueError(
            f"letters.json format_version {data.get('format_version')}, "
            f"expected {LETTERS_FORMAT_VERSION}"
        )
    return data


def letter_target(letter: str, config: RodConfig, max_torque_density: float) -> Target:
    """The steady state, on ``config``, of the action shipped for ``letter``."""
    entry = letter_library()["letters"][letter]
    torque_densities = np.asarray(entry["torque_densities_n_m_per_m"], dtype=np.float64)
    action = torque_densities / max_torque_density
    if np.abs(action).max() > 1.0 + 1e-9:
        raise ValueError(
            f"target {letter!r} needs control-point torques up to "
            f"{np.abs(torque_densities).max():.0f} N*m/m, above max_torque_density="
            f"{max_torque_density:g}"
        )
    return steady_target(letter, config, action, max_torque_density)


def random_target(
    config: RodConfig,
    max_torque_density: float,
    rng: np.random.Generator,
    action_scale: float,
) -> Target:
    """Steady state of a random constant action, uniform in [-scale, scale]^10."""
    action = rng.uniform(-action_scale, action_scale, size=10)
    return steady_target("random", config, action, max_torque_density)


RANDOM_TARGET_POOL_SEED = 20261216
"""Seed of the random-target pool: target ``i`` is the steady state of the constant
action drawn by ``np.random.default_rng((RANDOM_TARGET_POOL_SEED, i))``."""
HELDOUT_TARGET_STRIDE = 10
"""Pool ids that are multiples of this are held out: never drawn for training."""
N_HELDOUT_TARGETS = 20
"""The held-out evaluation targets: pool ids 0, 10, ..., 190."""
RandomTargetSplit = Literal["any", "train", "heldout"]
RANDOM_TARGET_SPLITS: tuple[str, ...] = ("any", "train", "heldout")


def pool_target(
    config: RodConfig, max_torque_density: float, action_scale: float, target_id: int
) -> Target:
    """Target ``target_id`` of the random-target pool (see :data:`RANDOM_TARGET_POOL_SEED`)."""
    rng = np.random.default_rng((RANDOM_TARGET_POOL_SEED, int(target_id)))
    return random_target(config, max_torque_density, rng, action_scale)


def heldout_target_ids() -> list[int]:
    """Pool ids of the :data:`N_HELDOUT_TARGETS` held-out evaluation targets."""
    return [HELDOUT_TARGET_STRIDE * k for k in range(N_HELDOUT_TARGETS)]


def split_target_id(split: RandomTargetSplit, rng: np.random.Generator) -> int:
    """A pool id of ``split`` drawn from ``rng``: ``"train"`` never a multiple of
    :data:`HELDOUT_TARGET_STRIDE`, ``"heldout"`` one of :func:`heldout_target_ids`."""
    if split == "heldout":
        return HELDOUT_TARGET_STRIDE * int(rng.integers(N_HELDOUT_TARGETS))
    if split == "train":
        block = int(rng.integers(2**40))
        return HELDOUT_TARGET_STRIDE * block + 1 + int(rng.integers(HELDOUT_TARGET_STRIDE - 1))
    raise ValueError(f"split must be 'train' or 'heldout' to draw a pool id, got {split!r}")


def tip_target(
    point_m: NDArray[np.floating] | tuple[float, float, float], name: str = "tip"
) -> Target:
    """The tip set point ``point_m`` (3,) [m] (``ValueError`` unless 3 finite numbers)."""
    point = np.asarray(point_m, dtype=np.float64)
    if point.shape != (3,) or not np.isfinite(point).all():
        raise ValueError(f"tip_target must be 3 finite coordinates [m], got {point_m!r}")
    return Target(name=name, points_m=point.reshape(1, 3), tracked_points=TIP_TRACKED_POINTS)


def custom_target(points_m: Any) -> Target:
    """A ``target=`` array: (5, 3) positions [m] of tracking points 1..5."""
    points = np.asarray(points_m, dtype=np.float64)
    if points.shape != (5, 3) or not np.isfinite(points).all():
        raise ValueError(
            "target array must be (5, 3) finite positions [m] of tracking points 1..5, "
            f"got shape {points.shape}"
        )
    return Target(name="custom", points_m=points)

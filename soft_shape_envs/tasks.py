"""The task registry: every named task, the points it tracks and how it builds its target.

A task is an object that builds its target from the env's settings: a tip set point
(:class:`TipTask`), a fixed set of tracking points (:class:`PointsTask`), a letter
whose action ships in ``data/letters.json`` (:class:`LetterTask`), any planar curve
fitted by the shooting method or tracked as drawn (:class:`CurveTask`), or a sampler
of random targets drawn from the env's generator (:class:`SamplerTask`, and the
built-in :class:`RandomTargetTask`). :func:`register_task` adds one from any module
(a plugin: :mod:`soft_shape_envs.plugins`); the env's ``target=`` names, its per-task
Gymnasium ids (:func:`task_env_id`), the ``softarm`` choices, the evaluator, the
leaderboard and ``reproduce`` all read :data:`TASKS`.

The env declares the task it runs: ``env.unwrapped.task`` (this module's object) and
``env.unwrapped.tracked_points``; agents are told that (``agents.evaluation`` calls
their ``set_task``), never infer it from the length of a goal vector.
"""

from __future__ import annotations

import re
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, ClassVar, Protocol

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from soft_shape_envs.config import RodConfig
from soft_shape_envs.plugins import load_plugins
from soft_shape_envs.targets import (
    N_HELDOUT_TARGETS,
    SHAPE_TRACKED_POINTS,
    TIP_TRACKED_POINTS,
    Target,
    check_tracked_points,
    heldout_target_ids,
    letter_target,
    pool_target,
    random_target,
    split_target_id,
    steady_target,
    tip_target,
)

ENV_ID = "SoftArmShape-v0"
"""The env of every task (``target=`` picks the task; default ``"tip"``)."""
MAX_EPISODE_STEPS = 300
"""Truncation of every registered env id (3 s at the 0.01 s control period)."""
ENTRY_POINT = "soft_shape_envs.arm_shape_v0:SoftArmShapeEnv"
VECTOR_ENTRY_POINT = "soft_shape_envs.vector:SoftArmShapeVectorEnv"
RESERVED_NAMES = ("custom", "heldout")
"""Names no task may take: ``"custom"`` is an array ``target=``, ``"heldout"`` the
leaderboard's held-out split of ``"random"``."""
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*")


class TaskContext(Protocol):
    """What a task may read to build its target: the env's settings
    (:class:`soft_shape_envs.settings.EnvSettings` has these and more)."""

    @property
    def rod_config(self) -> RodConfig:
        """The arm."""
        ...

    @property
    def max_torque_density(self) -> float:
        """Torque density [N*m/m] of a control point at action 1."""
        ...

    @property
    def tip_target(self) -> tuple[float, float, float]:
        """The env's ``tip_target`` [m]."""
        ...

    @property
    def random_target_scale(self) -> float:
        """The env's ``random_target_scale``."""
        ...

    @property
    def random_target_split(self) -> str:
        """The env's ``random_target_split``."""
        ...


@dataclass(frozen=True, kw_only=True)
class Task(ABC):
    """One named task: the points it tracks and how it builds its target.

    Attributes:
        name: the ``target=`` name (letters, digits, ``_``; starts with a letter).
        description: one line for ``--help`` and the docs.
        tracked_points: tracking-point indices the task scores, increasing, in 1..5
            (0 is the fixed base): ``desired_goal`` holds their xyz, flattened.
        benchmark: a benchmark task: listed by :func:`benchmark_task_names` (the
            leaderboard's default tasks).
    """

    name: str
    description: str
    tracked_points: tuple[int, ...] = SHAPE_TRACKED_POINTS
    benchmark: bool = False
    resample: ClassVar[bool] = False
    """True if every ``reset`` builds a new target (from the env's generator)."""

    def __post_init__(self) -> None:
        if not (isinstance(self.name, str) and _NAME.fullmatch(self.name)):
            raise ValueError(
                f"task name must be letters, digits or '_', starting with a letter (it "
                f"becomes the env id {task_env_id('Name')!r}), got {self.name!r}"
            )
        check_tracked_points(self.tracked_points)

    @property
    def kind(self) -> str:
        """``"tip"`` if the task tracks the tip alone, else ``"shape"`` (a label for
        tables; nothing dispatches on it)."""
        return "tip" if self.tracked_points == TIP_TRACKED_POINTS else "shape"

    @property
    def goal_dim(self) -> int:
        """Size of ``desired_goal``: 3 per tracked point."""
        return 3 * len(self.tracked_points)

    @abstractmethod
    def target(
        self, context: TaskContext, rng: np.random.Generator, seed: int | None = None
    ) -> Target:
        """The target on the env of ``context``.

        Args:
            context: the env's settings (rod, action scale, task arguments).
            rng: the env's generator (``env.np_random``); only tasks that
                :attr:`resample` draw from it.
            seed: the ``reset`` seed, if one was given.
        """


@dataclass(frozen=True, kw_only=True)
class TipTask(Task):
    """The tip to a set point: ``point_m``, or the env's ``tip_target`` if None."""

    tracked_points: tuple[int, ...] = TIP_TRACKED_POINTS
    point_m: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.tracked_points != TIP_TRACKED_POINTS:
            raise ValueError(
                f"a TipTask tracks the tip {TIP_TRACKED_POINTS}, not {self.tracked_points}"
            )
        if self.point_m is not None:
            point = tip_target(self.point_m).points_m[0]  # checks 3 finite numbers
            object.__setattr__(self, "point_m", tuple(float(v) for v in point))

    def target(
        self, context: TaskContext, rng: np.random.Generator, seed: int | None = None
    ) -> Target:
        point = context.tip_target if self.point_m is None else self.point_m
        return tip_target(point, name=self.name)


@dataclass(frozen=True, kw_only=True)
class PointsTask(Task):
    """Fixed positions of the tracked points: ``points_m`` (len(tracked_points), 3) [m]
    (any array-like; stored as nested tuples so the task stays hashable)."""

    points_m: Any

    def __post_init__(self) -> None:
        super().__post_init__()
        points = np.asarray(self.points_m, dtype=np.float64)
        # Target checks the shape against tracked_points and that the values are finite
        Target(self.name, points, self.tracked_points)
        object.__setattr__(self, "points_m", tuple(tuple(row) for row in points.tolist()))

    def target(
        self, context: TaskContext, rng: np.random.Generator, seed: int | None = None
    ) -> Target:
        return Target(self.name, np.array(self.points_m), self.tracked_points)


@dataclass(frozen=True, kw_only=True)
class LetterTask(Task):
    """A shipped letter: the steady state, on the env's rod, of the action
    ``data/letters.json`` holds for ``name`` (``softarm shapes`` regenerates it)."""

    benchmark: bool = True

    def target(
        self, context: TaskContext, rng: np.random.Generator, seed: int | None = None
    ) -> Target:
        return letter_target(self.name, context.rod_config, context.max_torque_density)


TangentAngle = Callable[[NDArray[np.float64]], NDArray[np.float64]]
"""A planar curve in the x-z plane: tangent angle phi(u) [rad] from +z towards +x at
the arc-length fraction u = s / L in [0, 1]."""


@dataclass(frozen=True, kw_only=True)
class CurveTask(Task):
    """A planar shape from a curve (``tangent_angle``, as the letters of
    :mod:`soft_shape_envs.shapes` are drawn).

    With ``fit=True`` (default) the target is the steady state of the constant action
    the shooting method (:func:`soft_shape_envs.shapes.fit_letter`) finds within
    ``bound_n_m_per_m`` (default: the env's ``max_torque_density``): reachable by
    construction. It is computed once per rod and bound and cached (a J-shaped curve:
    0.5 s at 10 elements, 1.9 s at 50 on this suite's 2-core machine). With
    ``fit=False`` the target is the curve itself at the tracked points, which the arm
    may not be able to reach.
    """

    tangent_angle: TangentAngle
    fit: bool = True
    bound_n_m_per_m: float | None = None
    n_starts: int = 8

    def target(
        self, context: TaskContext, rng: np.random.Generator, seed: int | None = None
    ) -> Target:
        config, scale = context.rod_config, context.max_torque_density
        if not self.fit:
            from soft_shape_envs.shapes import curve_points

            nodes = curve_points(self._curve(), config)[config.tracking_nodes()]
            return Target(self.name, nodes[list(self.tracked_points)], self.tracked_points)
        bound = scale if self.bound_n_m_per_m is None else float(self.bound_n_m_per_m)
        torques = _shooting_torques(self, config, bound)
        if np.abs(torques).max() > scale * (1.0 + 1e-9):
            raise ValueError(
                f"task {self.name!r} was fitted within {bound:g} N*m/m and needs "
                f"{np.abs(torques).max():.0f} N*m/m, above max_torque_density={scale:g}"
            )
        return steady_target(self.name, config, torques / scale, scale, self.tracked_points)

    def _curve(self) -> Any:
        from soft_shape_envs.shapes import LetterCurve

        return LetterCurve(self.name, self.description, self.tangent_angle)


@lru_cache(maxsize=64)
def _shooting_torques(task: CurveTask, config: RodConfig, bound: float) -> NDArray[np.float64]:
    """Torque densities (10,) [N*m/m] the shooting method fits to ``task`` on ``config``."""
    from soft_shape_envs.shapes import fit_letter

    fitted = fit_letter(task._curve(), config, bound, n_starts=task.n_starts)
    torques = np.asarray(fitted["torque_densities_n_m_per_m"], dtype=np.float64)
    torques.setflags(write=False)
    return torques


@dataclass(frozen=True, kw_only=True)
class SamplerTask(Task):
    """A new target every reset: ``sample(context, rng)`` returns the tracked points'
    positions (len(tracked_points), 3) [m], drawn from ``rng`` (the env's generator,
    so ``reset(seed=...)`` makes it reproducible)."""

    sample: Callable[[TaskContext, np.random.Generator], Any]
    resample: ClassVar[bool] = True

    def target(
        self, context: TaskContext, rng: np.random.Generator, seed: int | None = None
    ) -> Target:
        points = np.asarray(self.sample(context, rng), dtype=np.float64)
        return Target(self.name, points, self.tracked_points)


@dataclass(frozen=True, kw_only=True)
class RandomTargetTask(Task):
    """The steady state of a random constant action, new each reset, uniform in
    [-random_target_scale, random_target_scale]^10; ``random_target_split`` draws from
    the fixed pool instead (``soft_shape_envs.targets``): ``"train"`` never a held-out
    target, ``"heldout"`` one of the 20 held-out ones (number ``seed % 20`` on a seeded
    reset, so seeds 0..19 enumerate them)."""

    resample: ClassVar[bool] = True

    def target(
        self, context: TaskContext, rng: np.random.Generator, seed: int | None = None
    ) -> Target:
        config, scale = context.rod_config, context.random_target_scale
        split = context.random_target_split
        if split == "any":
            return random_target(config, context.max_torque_density, rng, scale)
        if split == "heldout" and seed is not None:
            target_id = heldout_target_ids()[seed % N_HELDOUT_TARGETS]
        else:
            target_id = split_target_id(split, rng)  # type: ignore[arg-type]
        return pool_target(config, context.max_torque_density, scale, target_id)


TASKS: dict[str, Task] = {}
"""Registered tasks by name, in the order tables list them."""


def register_task(task: Task) -> Task:
    """Add ``task`` to :data:`TASKS` and register its Gymnasium id
    :func:`task_env_id` (``ValueError`` if the name is taken or reserved).

    ``gym.make("SoftArmShape-v0", target=task.name)``, ``gym.make(task_env_id(task.name))``
    and ``softarm evaluate --target NAME`` then run it.
    """
    if not isinstance(task, Task):
        raise TypeError(f"register_task takes a Task, got {type(task).__name__}")
    if task.name in TASKS or task.name in RESERVED_NAMES:
        taken = "reserved" if task.name in RESERVED_NAMES else "already registered"
        raise ValueError(f"task {task.name!r} is {taken}")
    env_id = task_env_id(task.name)
    if env_id in gym.registry:  # "Tip" would take "tip"'s id
        raise ValueError(f"task {task.name!r}: its env id {env_id!r} is already registered")
    TASKS[task.name] = task
    register_env_id(env_id, {"target": task.name})
    return task


def get_task(name: str) -> Task:
    """The task ``name`` (``ValueError`` listing the task names).

    A name not registered yet first loads the installed plugins' entry points
    (:func:`soft_shape_envs.plugins.load_plugins`), so ``gym.make(..., target=NAME)``
    finds a task an installed package declares without importing it.
    """
    if name not in TASKS:
        load_plugins()
    try:
        return TASKS[name]
    except KeyError:
        raise ValueError(f"unknown task {name!r}; tasks: {', '.join(TASKS)}") from None


def task_names() -> tuple[str, ...]:
    """Every registered task's name, in registration order (plugins' included)."""
    return tuple(TASKS)


def benchmark_task_names() -> tuple[str, ...]:
    """The registered tasks on the leaderboard by default."""
    return tuple(name for name, task in TASKS.items() if task.benchmark)


def leaderboard_task_names() -> tuple[str, ...]:
    """The leaderboard's default tasks: :func:`benchmark_task_names` and
    :data:`HELDOUT_TASK`."""
    return (*benchmark_task_names(), HELDOUT_TASK)


def task_env_id(name: str) -> str:
    """The Gymnasium id of task ``name``: ``SoftArmShape`` + ``name`` capitalised + ``-v0``.

    ``"tip"`` -> ``"SoftArmShapeTip-v0"``, ``"C"`` -> ``"SoftArmShapeC-v0"``,
    ``"random"`` -> ``"SoftArmShapeRandom-v0"``. ``gym.make(task_env_id(name))`` is
    ``gym.make(ENV_ID, target=name)``.
    """
    return "SoftArmShape" + name[:1].upper() + name[1:] + "-v0"


def register_env_id(env_id: str, kwargs: dict[str, Any] | None = None) -> None:
    """Register ``env_id`` with Gymnasium (once): the entry points and episode length of
    :data:`ENV_ID`, with ``kwargs`` as its default arguments."""
    if env_id in gym.registry:
        return
    gym.register(
        id=env_id,
        entry_point=ENTRY_POINT,
        # gym.make_vec(env_id, num_envs=K, vectorization_mode="vector_entry_point")
        vector_entry_point=VECTOR_ENTRY_POINT,
        max_episode_steps=MAX_EPISODE_STEPS,
        kwargs=dict(kwargs or {}),
    )


register_env_id(ENV_ID)
for _task in (
    TipTask(
        name="tip",
        description="the tip to a set point (default the paper's [0.1, 0.2, 0.3] m)",
        benchmark=True,
    ),
    LetterTask(name="C", description="the letter C: an arc turning 135 deg"),
    LetterTask(name="S", description="the letter S: two opposite arcs of 90 deg"),
    LetterTask(name="U", description="an inverted U: a half circle"),
    RandomTargetTask(
        name="random", description="the steady state of a random constant action, new each reset"
    ),
):
    register_task(_task)

TIP_TASK = "tip"
"""The paper's tip task."""
TASK_NAMES = task_names()
"""The built-in tasks ``("tip", "C", "S", "U", "random")``; :func:`task_names` also
lists those registered later (plugins)."""
LETTERS = tuple(name for name, task in TASKS.items() if isinstance(task, LetterTask))
"""``("C", "S", "U")``: the shipped letter references."""
BENCHMARK_TASKS = benchmark_task_names()
"""``("tip", "C", "S", "U")``: the built-in leaderboard tasks; see
:func:`benchmark_task_names` for the registry's."""
GOAL_TASK = "random"
"""The goal-conditioned task (a new pool target every episode)."""
HELDOUT_TASK = "heldout"
"""The goal task ranked on the 20 held-out pool targets (``target="random"``,
``random_target_split="heldout"``, reset seeds 0..19: every target once); its RL runs
are those trained on :data:`GOAL_TASK` (the training split). Robustness cells name
its targets ``heldout-<target id>``."""
LEADERBOARD_TASKS = (*BENCHMARK_TASKS, HELDOUT_TASK)
"""The leaderboard's default tasks."""


def training_task(task: str) -> str:
    """The task whose RL runs an evaluation of ``task`` loads: :data:`GOAL_TASK` for
    :data:`HELDOUT_TASK` (and its robustness cells), else ``task`` itself."""
    held_out = task == HELDOUT_TASK or task.startswith(f"{HELDOUT_TASK}-")
    return GOAL_TASK if held_out else task


__all__ = [
    "BENCHMARK_TASKS",
    "ENV_ID",
    "LETTERS",
    "MAX_EPISODE_STEPS",
    "TASKS",
    "TASK_NAMES",
    "CurveTask",
    "LetterTask",
    "PointsTask",
    "RandomTargetTask",
    "SamplerTask",
    "Task",
    "TaskContext",
    "TipTask",
    "get_task",
    "register_task",
    "task_env_id",
    "task_names",
]

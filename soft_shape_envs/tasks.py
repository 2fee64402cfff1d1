"""The task table: every named task, its tracked points and where it is used by default.

The one place the task names are written out. The env (``target=`` names), the
``softarm`` choices, the evaluator, the RL hyperparameter files' keys, the
leaderboard and ``reproduce`` all read this table. Adding a letter is one curve in
``soft_shape_envs.shapes.LETTER_CURVES`` (then ``softarm shapes`` fits it) and one
:class:`Task` row here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import gymnasium as gym

ENV_ID = "SoftArmShape-v0"
"""The env of every task (``target=`` picks the task; default ``"tip"``)."""
MAX_EPISODE_STEPS = 300
"""Truncation of every registered env id (3 s at the 0.01 s control period)."""
ENTRY_POINT = "soft_shape_envs.arm_shape_v0:SoftArmShapeEnv"
VECTOR_ENTRY_POINT = "soft_shape_envs.vector:SoftArmShapeVectorEnv"

TaskKind = Literal["tip", "shape"]

TIP_TRACKED_POINTS = (5,)
"""Tracking-point indices a tip task scores (0 is the fixed base)."""
SHAPE_TRACKED_POINTS = (1, 2, 3, 4, 5)
"""Tracking-point indices a shape task scores."""


@dataclass(frozen=True)
class Task:
    """One named task.

    Attributes:
        name: the ``target=`` name of ``SoftArmShape-v0``.
        kind: ``"tip"`` tracks the tip only; ``"shape"`` tracks points 1..5.
        description: one line for ``--help`` and the README.
        letter: a letter reference (``data/letters.json`` holds its action).
        benchmark: on the leaderboard by default.
    """

    name: str
    kind: TaskKind
    description: str
    letter: bool = False
    benchmark: bool = True

    @property
    def tracked_points(self) -> tuple[int, ...]:
        """Tracking-point indices the task scores (0 is the fixed base)."""
        return TIP_TRACKED_POINTS if self.kind == "tip" else SHAPE_TRACKED_POINTS


TASKS: dict[str, Task] = {
    task.name: task
    for task in (
        Task("tip", "tip", "the tip to a set point (default the paper's [0.1, 0.2, 0.3] m)"),
        Task("C", "shape", "the letter C: an arc turning 135 deg", letter=True),
        Task("S", "shape", "the letter S: two opposite arcs of 90 deg", letter=True),
        Task("U", "shape", "an inverted U: a half circle", letter=True),
        Task(
            "random",
            "shape",
            "the steady state of a random constant action, new each reset",
            benchmark=False,
        ),
    )
}
"""The named tasks, in the order tables list them."""

TASK_NAMES = tuple(TASKS)
"""``("tip", "C", "S", "U", "random")``: every named task."""
LETTERS = tuple(name for name, task in TASKS.items() if task.letter)
"""``("C", "S", "U")``: the letter references."""
BENCHMARK_TASKS = tuple(name for name, task in TASKS.items() if task.benchmark)
"""``("tip", "C", "S", "U")``: the leaderboard's default tasks."""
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


def get_task(name: str) -> Task:
    """The task ``name`` (``ValueError`` listing the task names)."""
    try:
        return TASKS[name]
    except KeyError:
        raise ValueError(f"unknown task {name!r}; tasks: {', '.join(TASK_NAMES)}") from None


def task_env_id(name: str) -> str:
    """The Gymnasium id of task ``name``: ``SoftArmShape`` + ``name`` capitalised + ``-v0``.

    ``"tip"`` -> ``"SoftArmShapeTip-v0"``, ``"C"`` -> ``"SoftArmShapeC-v0"``,
    ``"random"`` -> ``"SoftArmShapeRandom-v0"``. ``gym.make(task_env_id(name))`` is
    ``gym.make(ENV_ID, target=name)``.
    """
    return "SoftArmShape" + name[:1].upper() + name[1:] + "-v0"


def register_env_id(env_id: str, kwargs: dict[str, str] | None = None) -> None:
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
for _name in TASKS:
    register_env_id(task_env_id(_name), {"target": _name})

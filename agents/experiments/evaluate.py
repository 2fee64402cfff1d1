"""One registered agent on one task: the document behind ``softarm evaluate``."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.evaluation import evaluate, summarise
from agents.registry import make_agent
from soft_shape_envs import ENV_ID
from soft_shape_envs.tasks import task_names

TargetSpec = str | np.ndarray
"""A task name or (5, 3) tracking points [m]."""


def parse_target(text: str) -> TargetSpec:
    """A registered task's name (plugins' included), or a ``.npy`` file of (5, 3)
    tracking points [m]."""
    if text in task_names():
        return text
    path = Path(text)
    if path.suffix != ".npy":
        raise ValueError(
            f"--target must be {', '.join(task_names())} or a (5, 3) .npy file: {text}"
        )
    points = np.load(path, allow_pickle=False)
    if points.shape != (5, 3):
        raise ValueError(f"{path}: target points must have shape (5, 3), got {points.shape}")
    return points


def parse_env_overrides(items: Sequence[str]) -> dict[str, Any]:
    """``KEY=VALUE`` strings -> env kwargs; a value is read as JSON when it parses
    (numbers, ``true``/``false``, ``null``, lists), as a Python-style boolean when it is
    ``True``/``False``, and kept as a string otherwise.

    Raises:
        ValueError: an item has no ``=``, an empty key, or a key given twice.
    """
    overrides: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"--env takes KEY=VALUE, got {item!r}")
        if key in overrides:
            raise ValueError(f"--env {key} is given twice")
        if text in ("True", "False"):
            value: Any = text == "True"
        else:
            try:
                value = json.loads(text)
            except json.JSONDecodeError:
                value = text
        overrides[key] = value
    return overrides


def env_arguments(
    tip_target: Sequence[float] | None = None,
    n_elements: int | None = None,
    max_steps: int | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The ``gym.make`` arguments of ``softarm evaluate``'s options: ``tip_target`` [m],
    ``n_elements``, ``max_episode_steps`` and any others (``--env KEY=VALUE``).

    Raises:
        ValueError: ``env_kwargs`` repeats one that has its own option.
    """
    kwargs: dict[str, Any] = {}
    if tip_target is not None:
        kwargs["tip_target"] = tuple(float(v) for v in tip_target)
    if n_elements:
        kwargs["n_elements"] = n_elements
    if max_steps:
        kwargs["max_episode_steps"] = max_steps
    clashes = sorted(set(env_kwargs or {}) & set(kwargs))
    if clashes:
        raise ValueError(f"env_kwargs repeat {clashes}, which have their own arguments")
    return {**kwargs, **(env_kwargs or {})}


def evaluate_agent(
    agent: str,
    target: TargetSpec,
    model: Path | str | None = None,
    tip_target: Sequence[float] | None = None,
    episodes: int = 1,
    seed: int = 0,
    n_elements: int | None = None,
    max_steps: int | None = None,
    task: str | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    mpc_solver: str | None = None,
) -> dict[str, Any]:
    """Run the registered ``agent`` for ``episodes`` episodes from reset seeds
    ``seed, seed + 1, ...``.

    Args:
        agent: a name of :data:`agents.registry.AGENTS`.
        target: a task name or (5, 3) tracking points [m].
        model: the agent's model file or run folder, if it needs one.
        tip_target: the tip set point [m] of the tip task.
        episodes: evaluation episodes.
        seed: first reset seed.
        n_elements: rod elements (default: the env's 50).
        max_steps: episode length (default: the env's 300).
        task: the task's label in the document (default: the name, or ``"custom"``).
        env_kwargs: any other ``SoftArmShape-v0`` arguments (perturbations: RodConfig
            fields, ``tip_mass_kg``, ``observation_noise_std``, ``action_delay_steps``).
            An MPC agent is told ``observation_noise_std`` as its sensor model.
        mpc_solver: the QP solver of an MPC agent (None: its default, OSQP).

    Returns:
        JSON-ready: the agent, task, model, env kwargs, :func:`agents.evaluation.summarise`
        of the episodes (plus ``solve_ms_median`` / ``solve_ms_p95`` /
        ``solver_failures`` for agents that time a solver) and ``episodes_detail``.
    """
    import gymnasium as gym

    import soft_shape_envs  # noqa: F401  (registers the env)

    kwargs = {"target": target, **env_arguments(tip_target, n_elements, max_steps, env_kwargs)}
    env = gym.make(ENV_ID, **kwargs)
    try:
        max_torque = float(env.unwrapped.max_torque_density)  # type: ignore[attr-defined]
        sensor = float(kwargs.get("observation_noise_std", 0.0))  # the stated sensor model
        predictor = make_agent(
            agent, model, max_torque, seed, mpc_solver, observation_noise_std=sensor
        )
        records = evaluate(predictor, env, seeds=[seed + i for i in range(episodes)])
    finally:
        env.close()
    summary = summarise(records)
    stats = getattr(predictor, "stats", None)
    if stats is not None:
        summary["solve_ms_median"] = stats["solve_ms_median"]
        summary["solve_ms_p95"] = stats["solve_ms_p95"]
        summary["solver_failures"] = stats["failures"]
    return {
        "agent": agent,
        "task": task or (target if isinstance(target, str) else "custom"),
        "model": None if model is None else str(model),
        "env_kwargs": {
            k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in kwargs.items()
        },
        **summary,
        "episodes_detail": [r.to_dict() for r in records],
    }


def format_summary(document: dict[str, Any]) -> str:
    """The one line ``softarm evaluate`` prints."""
    t1 = document["time_to_1cm_s"]
    line = (
        f"{document['agent']} on {document['task']}: final error "
        f"{document['final_error_m'] * 100:.3f} cm (+- {document['final_error_m_std'] * 100:.3f}), "
        f"at 0.5 s {document['error_at_0p5s_m'] * 100:.2f} cm, time to 1 cm "
        f"{'never' if t1 is None else f'{t1:.2f} s'}, success {document['success_rate']:.2f}"
    )
    if "solve_ms_median" in document:
        line += (
            f", solve {document['solve_ms_median']:.2f} ms median / "
            f"{document['solve_ms_p95']:.2f} ms p95"
        )
    return line

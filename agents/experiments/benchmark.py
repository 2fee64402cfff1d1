"""``softarm evaluate --benchmark OUT``: result files of any registered agent, by the
leaderboard's protocol.

Each chosen agent is planned and evaluated exactly as the leaderboard does it
(:func:`agents.experiments.leaderboard.plan_board`: one entry per model file, per
finished ``seed_<n>`` run of a run-folder agent, once for an agent that needs nothing;
then the board's evaluation of a task, its env and its seeds), and every evaluated run
becomes one result file (:mod:`agents.experiments.result_files`)
``OUT/<agent>/<task>/<run>.json``, written atomically. ``softarm leaderboard --results
OUT`` then ranks them beside its own rows.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from concurrent.futures import Executor
from pathlib import Path
from typing import Any

from agents.experiments.leaderboard import (
    _evaluate_task,
    _run_folders,
    check_trained_runs,
    plan_board,
)
from agents.experiments.result_files import result_document, task_protocol, write_result
from agents.registry import AgentChoice, get_agent_spec
from soft_shape_envs.executors import InlineExecutor, run_jobs
from soft_shape_envs.tasks import leaderboard_task_names


def run_benchmark(
    out_dir: Path | str,
    agents: Sequence[AgentChoice],
    tasks: Sequence[str] | None = None,
    seeds: Sequence[int] = (0,),
    env_kwargs: Mapping[str, Any] | None = None,
    action_seeds: Sequence[int] = (0,),
    mpc_solver: str | None = None,
    run_seeds: Sequence[int] | None = None,
    executor: Executor | None = None,
    progress: bool = False,
) -> list[Path]:
    """Evaluate the chosen agents on the tasks by the board's protocol and write one
    result file per agent x task x run.

    Args:
        out_dir: the files go to ``out_dir/<agent>/<task>/<run>.json``.
        agents: registered agents with their sources (``--agent NAME --model ...``).
        tasks: registered tasks or ``"heldout"`` (default: the leaderboard's).
        seeds: evaluation reset seeds (the board's default: ``(0,)``; the held-out task
            always runs its 20 targets).
        env_kwargs: extra ``gym.make`` arguments (``n_elements``, ``max_episode_steps``,
            perturbations), as the board takes them.
        action_seeds: the action seeds of a seeded baseline (``random``), each a run
            ``seed_<n>``.
        mpc_solver: the QP solver of an MPC agent (None: OSQP).
        run_seeds: the training seeds of run-folder agents (None: every finished one).
        executor: where the per-task evaluations run (None: here, in turn).
        progress: a progress bar over the tasks on stderr.

    Returns:
        The files written, in task then plan order.

    Raises:
        ValueError: an unregistered agent, no run of a run-folder agent on any task, or
            two runs that would write the same file.
    """
    env_kwargs = dict(env_kwargs or {})
    tasks = leaderboard_task_names() if tasks is None else tuple(tasks)
    if not seeds:
        raise ValueError("seeds must name at least one evaluation episode")
    plan = plan_board(agents, tasks, run_seeds, action_seeds)
    check_trained_runs(_run_folders(plan))  # an unfinished or mixed run, as the board does
    if not any(plan.values()):
        raise ValueError(f"no runs of {', '.join(c.name for c in agents)} on {', '.join(tasks)}")
    paths = [
        Path(out_dir) / entry.name / task / f"{entry.run_id}.json"
        for task in tasks
        for entry in plan[task]
    ]
    clashes = sorted({str(p) for p in paths if paths.count(p) > 1})
    if clashes:
        raise ValueError(f"two runs would write the same result file: {', '.join(clashes)}")
    jobs = [(task, plan[task], seeds, env_kwargs, mpc_solver) for task in tasks]
    per_task = run_jobs(
        _evaluate_task, jobs, executor or InlineExecutor(), progress=progress, label="tasks"
    )
    runs = [run for task_runs in per_task for run in task_runs]
    for path, run in zip(paths, runs, strict=True):
        spec = get_agent_spec(run.agent)
        document = result_document(
            run, task_protocol(run.task, seeds, env_kwargs), spec.family, spec.description
        )
        write_result(path, document)
    return paths

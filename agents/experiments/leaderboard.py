"""The leaderboard: any registered agents on the tasks; by default Koopman-MPC against
the SB3 baselines (PPO, SAC, TD3), zero and random actions.

The agents are :class:`agents.registry.AgentChoice` s (``--agent NAME[=SOURCE]``, or
:func:`agents.registry.default_choices`); :func:`plan_board` turns them into one entry
per agent and run on each task (a run-folder agent's runs by
:func:`agents.registry.find_runs`, the robustness grid's convention too), one job per
task and entry runs on :func:`soft_shape_envs.executors.run_jobs`, and a row aggregates an
agent's runs on a task. This module evaluates (it builds the agents through
:mod:`agents.registry`, so RL rows load torch); the statistics are
:mod:`agents.experiments.statistics` and the tables and figures
:mod:`agents.experiments.report`, neither of which needs torch.
Every agent runs through the one evaluator (:func:`agents.evaluation.evaluate`) on
the same env (``SoftArmShape-v0`` with the same kwargs) and the same reset seeds.
Per (task, agent) the leaderboard reports:

- final tracking error [m] and success rate as mean +- std and as the interquartile
  mean (IQM, the mean of the middle 50 %; Agarwal et al., "Deep RL at the Edge of the
  Statistical Precipice", NeurIPS 2021) with a stratified-bootstrap 95 % CI;
- the ``softarm evaluate`` figures (error at 0.5 s, time to 1 cm, return, control
  compute per step);
- the training budget: identification samples for Koopman-MPC, env steps for the RL
  runs, and training wall-clock where known.

The statistical unit is a run (RL: one per training seed; Koopman-MPC: one per
identification seed, :mod:`agents.experiments.identification_seeds`; a seeded baseline
such as ``random``: one per action seed); over runs x
tasks the board adds each agent's IQM, performance profile and the probability of
improvement between the best rows (``leaderboard.json``'s ``statistics``); see
:mod:`agents.experiments.statistics`. Submitted result files (``results=``, ``softarm
leaderboard --results``; :mod:`agents.experiments.result_files`) are checked against
the board's protocol and their runs join the rows like the board's own; rows carry
their agent's ``family``.

Outputs (all written atomically): ``leaderboard.md``, ``leaderboard.csv``,
``leaderboard.json``, the figures ``final_error.png``, ``learning_curves.png``,
``final_shapes.png``, ``aggregate_iqm.png``, ``performance_profile.png``,
``probability_of_improvement.png`` and the page ``leaderboard.html``
(:mod:`agents.experiments.board_page`).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Executor
from pathlib import Path
from typing import Any, NamedTuple

from agents.evaluation import evaluate
from agents.experiments.board_page import PAGE_NAME, PageInput, read_page_input, write_board_page
from agents.experiments.report import (
    GENERATED_HEADER,
    format_csv,
    format_markdown,
    plot_aggregate_iqm,
    plot_final_errors,
    plot_final_shapes,
    plot_learning_curves,
    plot_performance_profiles,
    plot_probability_of_improvement,
    registry_order,
)
from agents.experiments.result_files import board_env_kwargs, evaluation_seeds, submitted_runs
from agents.experiments.robustness import ROBUSTNESS_FORMAT
from agents.experiments.statistics import (
    ROW_FIELDS,
    AgentRun,
    aggregate,
    board_statistics,
    equal_sample_comparison,
    koopman_training_samples,
    learning_curve_plateau,
)
from agents.registry import (
    AgentChoice,
    agent_family,
    base_agent,
    find_runs,
    get_agent_spec,
    make_agent,
    run_seed,
)
from agents.rl.hyperparams import hyperparams_digest
from agents.rl.run import RUN_FILE, read_run, run_algo, run_configuration
from soft_shape_envs import ENV_ID
from soft_shape_envs.executors import InlineExecutor, run_jobs
from soft_shape_envs.provenance import atomic_write_text, git_commit, package_versions, write_json
from soft_shape_envs.tasks import leaderboard_task_names, training_task

LEADERBOARD_FORMAT = "softarm-leaderboard"
LEADERBOARD_FORMAT_VERSION = 1


def _koopman_wall_clock(metadata: Mapping[str, Any]) -> float | None:
    """A model's identification wall-clock [s]: collection and fit of an identification
    seed (:mod:`agents.experiments.identification_seeds`; None where its data were
    collected before, untimed), else what the file records."""
    if "identification_wall_clock_s" in metadata:
        seconds = metadata["identification_wall_clock_s"]
        return None if seconds is None else float(seconds)
    dataset = metadata.get("dataset") or {}
    for source in (metadata, dataset):
        for key in ("fit_wall_clock_s", "wall_clock_s"):
            if source.get(key) is not None:
                return float(source[key])
    return None


class Entry(NamedTuple):
    """One run of an agent on a task.

    Attributes:
        name: the registered agent.
        source: its model file or run folder (None for an agent that needs nothing).
        seed: the action seed of a seeded agent (:attr:`AgentSpec.seeded`), else None.
    """

    name: str
    source: str | None
    seed: int | None = None

    @property
    def run_id(self) -> str:
        """The run's name in the board: ``seed_<n>`` for a seeded agent's action seed,
        the agent's name for another agent that needs nothing, else the source's file or
        folder name (a run folder's ``seed_<n>``, a model's file name)."""
        if self.seed is not None:
            return f"seed_{self.seed}"
        return self.name if self.source is None else Path(self.source).name


def plan_board(
    agents: Sequence[AgentChoice],
    tasks: Sequence[str],
    run_seeds: Sequence[int] | None = None,
    action_seeds: Sequence[int] = (0,),
) -> dict[str, list[Entry]]:
    """What the leaderboard evaluates on each task: every chosen agent once, a run-folder
    agent once per finished run of the task (:func:`agents.registry.find_runs`), a seeded
    agent once per seed of ``action_seeds``.

    Raises:
        ValueError: an unregistered agent, or a source that does not fit its needs.
        FileNotFoundError: a source that does not exist.
    """
    plan: dict[str, list[Entry]] = {task: [] for task in tasks}
    for choice in agents:
        spec = choice.check()
        choice = choice.resolved()
        for task in tasks:
            if spec.needs == "run folder":
                assert choice.source is not None
                runs = find_runs(choice.source, choice.name, task, run_seeds)
                plan[task] += [Entry(choice.name, str(run)) for run in runs]
            elif spec.seeded:
                plan[task] += [Entry(choice.name, None, int(seed)) for seed in action_seeds]
            else:
                source = None if choice.source is None else str(choice.source)
                plan[task].append(Entry(choice.name, source))
    return plan


def _evaluate_task(
    task: str,
    entries: Sequence[Entry],
    seeds: Sequence[int],
    env_kwargs: Mapping[str, Any],
    mpc_solver: str | None = None,
) -> list[AgentRun]:
    """Every entry of one task on one env (a job of the leaderboard's grid)."""
    import gymnasium as gym

    import soft_shape_envs  # noqa: F401  (registers the env)
    from soft_shape_envs.plugins import load_plugins

    load_plugins()  # a fresh worker (Ray) registers the installed plugins' agents too

    env = gym.make(ENV_ID, **board_env_kwargs(task, env_kwargs))
    seeds = evaluation_seeds(task, seeds)  # the held-out task: one episode per target
    try:
        return [
            _evaluate_entry(Entry(*entry), task, env, seeds, env_kwargs, mpc_solver)
            for entry in entries
        ]
    finally:
        env.close()


def _evaluate_entry(
    entry: Entry,
    task: str,
    env: Any,
    seeds: Sequence[int],
    env_kwargs: Mapping[str, Any],
    mpc_solver: str | None = None,
) -> AgentRun:
    """One agent on one task, with what its row reports of its training: an RL run's
    ``run.json``, a Koopman model's identification data, nothing for a fixed baseline,
    an agent's ``training_record``, else "not recorded"; and the seeds that made the run
    (training, identification or action seeds)."""
    name, source = entry.name, entry.source
    max_torque = float(env.unwrapped.max_torque_density)
    seed = 0 if entry.seed is None else entry.seed
    agent = make_agent(name, source, max_torque, seed=seed, mpc_solver=mpc_solver)
    if source is None:
        return AgentRun(
            agent=name,
            task=task,
            run=entry.run_id,
            records=evaluate(agent, env, seeds),
            training_samples=0,
            training_samples_kind="none",
            training_wall_clock_s=0.0,
            seeds=[] if entry.seed is None else [entry.seed],
            seed_kind=None if entry.seed is None else "action",
        )
    if getattr(agent, "run_info", None) is not None:
        return _evaluate_rl_run(name, task, Path(source), agent, env, seeds, env_kwargs)
    metadata = getattr(getattr(agent, "model", None), "metadata", None)
    run = AgentRun(
        agent=name,
        task=task,
        run=entry.run_id,
        records=evaluate(agent, env, seeds),
        source=source,
        training_samples_kind="not recorded",
    )
    if isinstance(metadata, Mapping):  # a Koopman model file
        run.training_samples = koopman_training_samples(metadata)
        run.training_samples_kind = "identification samples"
        run.training_wall_clock_s = _koopman_wall_clock(metadata)
        dataset = metadata.get("dataset") or {}
        run.seeds = [int(s) for s in dataset.get("seeds", [dataset.get("seed")]) if s is not None]
        run.seed_kind = "identification" if run.seeds else None
    elif isinstance(record := getattr(agent, "training_record", None), Mapping):
        # an agent that says what it learnt from (a distilled student's expert labels)
        run.training_samples = record.get("samples")
        run.training_samples_kind = record.get("samples_kind", "not recorded")
        run.training_wall_clock_s = record.get("wall_clock_s")
        run.seeds = [int(s) for s in record.get("seeds", [])]
        run.seed_kind = record.get("seed_kind") if run.seeds else None
    else:  # a plugin's seed_<n> run folder
        run.seeds, run.seed_kind = _folder_seeds(source)
    return run


def _folder_seeds(folder: Path | str) -> tuple[list[int], str | None]:
    """The training seed of a ``seed_<n>`` run folder and its kind (none otherwise)."""
    seed = run_seed(folder)
    return ([], None) if seed is None else ([seed], "training")


def _evaluate_rl_run(
    algo: str,
    task: str,
    directory: Path,
    agent: Any,
    env: Any,
    seeds: Sequence[int],
    env_kwargs: Mapping[str, Any],
) -> AgentRun:
    """One RL run folder on ``task``, checked against the task and arm it trained on."""
    info = agent.run_info
    config = info.get("config") or {}
    trained_on = config.get("target")
    expected = training_task(task)
    if trained_on is not None and trained_on != expected:
        raise ValueError(f"{directory}: {algo} run trained on task {trained_on!r}, not {task!r}")
    trained_algo = run_algo(info)
    if trained_algo != base_agent(algo):  # a labelled row (sac@600k) holds its agent's runs
        raise ValueError(f"{directory}: a {trained_algo} run, listed as {algo}")
    trained_kwargs = config.get("env_kwargs") or {}
    differing = sorted(
        key
        # the goal task trains on the "train" split and is ranked on the held-out one
        for key in (set(trained_kwargs) | set(env_kwargs))
        - {"max_episode_steps", "random_target_split"}
        if trained_kwargs.get(key) != env_kwargs.get(key)
    )
    if differing:
        warnings.warn(
            f"{directory}: {algo} was trained with env kwargs {trained_kwargs}, evaluated "
            f"with {dict(env_kwargs)} (they differ in {differing})",
            stacklevel=3,
        )
    recorded = run_configuration(info)
    run_seeds, seed_kind = _folder_seeds(directory)
    return AgentRun(
        agent=algo,
        task=task,
        run=Path(directory).name,
        records=evaluate(agent, env, seeds),
        source=str(directory),
        training_samples=(info.get("budget") or {}).get("env_steps"),
        training_samples_kind="env steps",
        training_wall_clock_s=info.get("wall_clock_s"),
        learning_curve=list(info.get("learning_curve") or []),
        hyperparams=recorded["hyperparams"],
        hyperparams_file=recorded["hyperparams_file"],
        n_envs=recorded["n_envs"],
        seeds=run_seeds,
        seed_kind=seed_kind,
    )


def check_rl_runs(rl_dirs: Mapping[str, Mapping[str, Sequence[Path | str]]]) -> None:
    """Refuse, from the runs' ``run.json`` alone and before any evaluation, an RL run
    that has not finished (``status`` other than complete: a resume in progress or
    killed) and a leaderboard row whose seeds trained with different hyperparameters,
    numbers of arms or budgets (its spread would mix configurations with seeds; PPO's ``n_steps``
    and an off-policy ``gradient_steps`` mean what they say at one ``n_envs`` only)."""
    for algo, by_task in rl_dirs.items():
        for task, directories in by_task.items():
            configurations: dict[str, list[str]] = {}
            for directory in directories:
                info = read_run(directory)
                status = info.get("status", "complete")  # legacy records: finished runs
                if status != "complete":
                    raise ValueError(
                        f"{directory}: the {algo} run on {task} is {status!r}, not complete; "
                        "finish it (softarm train ... --resume) or move it out of the root"
                    )
                key = _run_configuration(info)
                if key is not None:
                    configurations.setdefault(key, []).append(str(directory))
            if len(configurations) > 1:
                listed = "; ".join(f"{key}: {', '.join(d)}" for key, d in configurations.items())
                raise ValueError(
                    f"the {algo} runs on {task} trained with different hyperparameters, arms or "
                    "budgets "
                    f"({listed}); rank each configuration as a row of its own: "
                    f"--agent {base_agent(algo)}@LABEL=DIR"
                )


def check_trained_runs(rl_dirs: Mapping[str, Mapping[str, Sequence[Path]]]) -> None:
    """:func:`check_rl_runs` on the run folders of ``softarm train`` among ``rl_dirs``
    (``{agent: {task: run folders}}``): those whose ``run.json`` records the run."""
    check_rl_runs(
        {a: {t: [d for d in ds if (d / RUN_FILE).is_file()] for t, ds in by_task.items()}
         for a, by_task in rl_dirs.items()}
    )  # fmt: skip


def _configuration(hyperparams: Mapping[str, Any], n_envs: int | None, timesteps: Any) -> str:
    """A run's configuration in messages: its hyperparameters' hash, arms and budget."""
    return f"{hyperparams_digest(hyperparams)[:12]} x {n_envs} arms x {timesteps} timesteps"


def _run_configuration(info: Mapping[str, Any]) -> str | None:
    """:func:`_configuration` of a run's ``run.json`` (None: a record without
    hyperparameters, written before they were recorded)."""
    recorded = run_configuration(info)
    if recorded["hyperparams"] is None:
        return None
    return _configuration(recorded["hyperparams"], recorded["n_envs"], recorded["timesteps"])


def train_missing_runs(
    rl_root: Path | str,
    tasks: Sequence[str],
    n_seeds: int,
    timesteps: int,
    n_envs: int,
    env_kwargs: Mapping[str, Any] | None = None,
    log: Callable[[str], None] | None = None,
    executor: Executor | None = None,
    algo: str = "ppo",
    **train_options: Any,
) -> list[Path]:
    """Train the runs ``rl_root/<algo>/<task>/seed_<s>`` that hold no model yet.

    With an ``executor`` (a process pool, :class:`soft_shape_envs.executors.RayExecutor`)
    the runs train as independent jobs, each writing its own run folder; without one
    they train here, one after the other.

    Args:
        rl_root: holds ``<algo>/<task>/seed_<s>/`` run folders.
        tasks: the tasks to fill.
        n_seeds: training seeds ``0 .. n_seeds - 1`` per task.
        timesteps: training budget of each new run [env steps].
        n_envs: parallel arms per run.
        env_kwargs: extra ``gym.make`` kwargs.
        log: called with one line per run before it trains.
        executor: where the runs train (None: in this process, in turn).
        algo: ``"ppo"``, ``"sac"`` or ``"td3"``.
        train_options: passed to :func:`agents.rl.training.train_rl`.

    Returns:
        The run folders trained by this call.
    """
    from agents.rl.run import MODEL_FILE

    root = Path(rl_root) / algo
    # the held-out task is evaluated with the runs trained on the goal task
    training_tasks = list(dict.fromkeys(training_task(t) for t in tasks))
    missing = [
        (task, seed, root / task / f"seed_{seed}")
        for task in training_tasks
        for seed in range(n_seeds)
        if not (root / task / f"seed_{seed}" / MODEL_FILE).is_file()
    ]
    _check_planned_configuration(root, missing, algo, n_envs, timesteps, train_options)
    if log is not None:
        for task, seed, directory in missing:
            log(f"training {algo} {task} seed {seed} -> {directory}")
    options = {"env_kwargs": dict(env_kwargs or {}), **train_options}
    jobs = [((algo, t, timesteps, seed, n_envs, d), options) for t, seed, d in missing]
    run_jobs(_train_job, jobs, executor or InlineExecutor(), label=f"training {algo}")
    return [directory for _, _, directory in missing]


def _train_job(arguments: tuple[Any, ...], options: Mapping[str, Any]) -> Path:
    """One RL run of :func:`train_missing_runs` (a job: module-level, picklable)."""
    from agents.rl.training import train_rl

    return train_rl(*arguments, **options)


def _check_planned_configuration(
    root: Path,
    missing: Sequence[tuple[str, int, Path]],
    algo: str,
    n_envs: int,
    timesteps: int,
    train_options: Mapping[str, Any],
) -> None:
    """Refuse, before training anything, new seeds whose configuration (resolved
    hyperparameters, arms and budget) differs from the finished seeds of their task: the
    leaderboard would refuse the row after hours of training."""
    from agents.rl.hyperparams import hyperparams_path, load_hyperparams, resolve_hyperparams
    from agents.rl.run import run_dirs

    path = resolve_hyperparams(train_options.get("hyperparams_path") or hyperparams_path(algo))
    overrides = train_options.get("hyperparams")
    for task in dict.fromkeys(task for task, _, _ in missing):
        resolved = load_hyperparams(task, path, overrides, algo)
        planned = _configuration(resolved, n_envs, timesteps)
        for directory in run_dirs(root, task):
            theirs = _run_configuration(read_run(directory))
            if theirs is not None and theirs != planned:
                raise ValueError(
                    f"{directory}: trained with {theirs}, but the new {algo} seeds of {task} "
                    f"would train with {planned}; pass its --n-envs and --hyperparams, or "
                    "train into another --rl-root"
                )


def run_leaderboard(
    out_dir: Path | str,
    agents: Sequence[AgentChoice],
    tasks: Sequence[str] | None = None,
    seeds: Sequence[int] = (0,),
    env_kwargs: Mapping[str, Any] | None = None,
    action_seeds: Sequence[int] = (0,),
    n_bootstrap: int = 2000,
    plots: bool = True,
    executor: Executor | None = None,
    run_seeds: Sequence[int] | None = None,
    progress: bool = False,
    mpc_solver: str | None = None,
    results: Sequence[Path | str] = (),
    robustness: Path | str | None = None,
    identification: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Evaluate every chosen agent on every task and write the leaderboard files.

    Args:
        out_dir: folder for ``leaderboard.{md,csv,json}`` and the figures.
        agents: the registered agents to rank with their sources
            (:func:`agents.registry.default_choices`: Koopman-MPC on model files, the RL
            runs under a root, zero and random); a Koopman model gets the rows of its
            lift's agent (``koopman-mpc-strain`` for a strain-lift model), a run-folder
            agent one run per finished ``seed_<n>`` of each task
            (:func:`agents.registry.find_runs`; a task without runs has no row of it).
        tasks: registered task names or :data:`HELDOUT_TASK` (the 20 held-out targets,
            one episode each; its RL runs are the ``"random"`` ones); default
            :func:`~soft_shape_envs.tasks.leaderboard_task_names` (the registered
            benchmark tasks and the held-out targets).
        seeds: reset seeds of the evaluation episodes (the same for every agent).
        env_kwargs: extra ``gym.make`` kwargs, e.g. ``n_elements``, ``max_episode_steps``.
        action_seeds: the seeds of a seeded baseline (``random``), each a run of its row.
        n_bootstrap: bootstrap resamples of the 95 % CIs.
        plots: write the figures.
        executor: where the evaluations run, one job per task and entry (None: here, in
            turn); the document is the same either way but for wall-clock fields.
        run_seeds: the training seeds of run-folder agents to rank (None: all).
        progress: a progress bar over the tasks on stderr.
        mpc_solver: the QP solver of the Koopman-MPC rows (None: OSQP, as published).
        results: folders (or files) of submitted result files
            (:mod:`agents.experiments.result_files`); each is checked against this
            board's protocol before anything is evaluated, and its run joins the runs of
            its (task, agent) row like one the board evaluated.
        robustness: a robustness grid's ``robustness.json`` that the page shows below
            the board (read first: a bad file fails before anything is evaluated).
        identification: how the Koopman models were made, recorded as
            ``config.identification`` (the record of
            :func:`agents.experiments.identification_seeds.identification_choices`).

    Returns:
        The ``leaderboard.json`` document.
    """
    env_kwargs = dict(env_kwargs or {})
    grid = None if robustness is None else read_page_input(robustness, ROBUSTNESS_FORMAT)
    tasks = leaderboard_task_names() if tasks is None else tuple(tasks)
    if not seeds:
        raise ValueError("seeds must name at least one evaluation episode")
    if not action_seeds:
        raise ValueError("action_seeds must name at least one seed of a seeded baseline")
    plan = plan_board(agents, tasks, run_seeds, action_seeds)
    rl_dirs = _run_folders(plan)
    check_trained_runs(rl_dirs)
    submitted = _submitted(results, plan, tasks, seeds, env_kwargs)
    start = time.perf_counter()
    # one job per task and entry: a task's runs (the held-out task's 20 episodes each,
    # a Koopman row's identification seeds) spread over the workers
    jobs = [
        (task, [entry], seeds, env_kwargs, mpc_solver) for task in tasks for entry in plan[task]
    ]
    per_job = run_jobs(
        _evaluate_task, jobs, executor or InlineExecutor(), progress=progress, label="evaluations"
    )
    runs = [run for job_runs in per_job for run in job_runs] + [r for _, r in submitted]
    order = registry_order(r.agent for r in runs)  # raises for an unregistered agent
    rows = []
    for task in tasks:
        for agent in order:
            group = [r for r in runs if r.task == task and r.agent == agent]
            if group:
                rows.append({**aggregate(group, n_bootstrap), "family": agent_family(agent)})
    document = _document(
        plan, rl_dirs, rows, runs, seeds, env_kwargs, action_seeds, n_bootstrap, mpc_solver
    )
    _record_submissions(document, runs, submitted, results)
    document["config"]["identification"] = None if identification is None else dict(identification)
    document["statistics"] = board_statistics(runs, rows, n_bootstrap)
    document["evaluation_wall_clock_s"] = time.perf_counter() - start
    write_leaderboard(Path(out_dir), document, runs, plots, grid)
    return document


def _submitted(
    results: Sequence[Path | str],
    plan: Mapping[str, Sequence[Entry]],
    tasks: Sequence[str],
    seeds: Sequence[int],
    env_kwargs: Mapping[str, Any],
) -> list[tuple[Path, AgentRun]]:
    """The submitted result files' runs, checked against this board's protocol and
    refused where the board evaluates the same run itself."""
    if not results:
        return []
    submitted = submitted_runs(results, tasks, seeds, env_kwargs)
    own = {(entry.name, task, entry.run_id) for task, entries in plan.items() for entry in entries}
    for path, run in submitted:
        if (run.agent, run.task, run.run) in own:
            raise ValueError(
                f"{path}: the board evaluates run {run.run!r} of {run.agent} on {run.task} "
                "itself; rank the file on a board without that agent, or rename its run"
            )
    return submitted


def _record_submissions(
    document: dict[str, Any],
    runs: Sequence[AgentRun],
    submitted: Sequence[tuple[Path, AgentRun]],
    results: Sequence[Path | str],
) -> None:
    """Name the result file of each submitted run in ``document`` (``runs[].result_file``;
    None: evaluated by this board) and the folders read (``config.results``)."""
    files = {id(run): str(path) for path, run in submitted}
    for run, entry in zip(runs, document["runs"], strict=True):
        entry["result_file"] = files.get(id(run))
    document["config"]["results"] = [str(folder) for folder in results]


def _run_folders(plan: Mapping[str, Sequence[Entry]]) -> dict[str, dict[str, list[Path]]]:
    """``{agent: {task: run folders}}`` of the run-folder agents with at least one run."""
    names = [
        name
        for name in dict.fromkeys(entry.name for entries in plan.values() for entry in entries)
        if get_agent_spec(name).needs == "run folder"
    ]
    return {
        name: {
            task: [Path(str(e.source)) for e in entries if e.name == name]
            for task, entries in plan.items()
        }
        for name in names
    }


def _document(
    plan: Mapping[str, Sequence[Entry]],
    rl_dirs: Mapping[str, Mapping[str, Sequence[Path]]],
    rows: list[dict[str, Any]],
    runs: Sequence[AgentRun],
    seeds: Sequence[int],
    env_kwargs: Mapping[str, Any],
    action_seeds: Sequence[int],
    n_bootstrap: int,
    mpc_solver: str | None = None,
) -> dict[str, Any]:
    """The ``leaderboard.json`` document of evaluated runs and their rows."""
    tasks = list(plan)

    def sample_counts(agent: str) -> list[int]:
        counts = {r.training_samples for r in runs if r.agent == agent}
        return sorted(c for c in counts if c is not None)

    models = dict.fromkeys(
        entry.source
        for entries in plan.values()
        for entry in entries
        if entry.source is not None and get_agent_spec(entry.name).needs == "model file"
    )
    koopman = {r.agent for r in runs if r.training_samples_kind == "identification samples"}
    return {
        "format": LEADERBOARD_FORMAT,
        "format_version": LEADERBOARD_FORMAT_VERSION,
        "generated_by": GENERATED_HEADER,
        "commit": git_commit(),
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "versions": package_versions(),
        "config": {
            "env_id": ENV_ID,
            "env_kwargs": dict(env_kwargs),
            "tasks": tasks,
            "seeds": list(seeds),
            "agents": registry_order(e.name for entries in plan.values() for e in entries),
            "koopman_model": ", ".join(models) or None,
            "rl_dirs": {
                algo: {task: [str(d) for d in dirs] for task, dirs in by_task.items()}
                for algo, by_task in rl_dirs.items()
            },
            "action_seeds": [int(seed) for seed in action_seeds],
            "n_bootstrap": n_bootstrap,
            "mpc_solver": mpc_solver or "osqp",
        },
        "budget": {
            "rl_env_steps_per_run": {algo: sample_counts(algo) for algo in rl_dirs},
            "rl_runs_per_task": {
                algo: {task: len(by_task[task]) for task in tasks}
                for algo, by_task in rl_dirs.items()
            },
            "koopman_identification_samples": sorted(
                {c for agent in koopman for c in sample_counts(agent)}
            ),
        },
        "row_fields": list(ROW_FIELDS),
        "rows": rows,
        "equal_samples": equal_sample_comparison(runs),
        "plateau": learning_curve_plateau(runs),
        "runs": [run.to_dict() for run in runs],
    }


def write_leaderboard(
    out: Path,
    document: Mapping[str, Any],
    runs: Sequence[AgentRun],
    plots: bool = True,
    grid: PageInput | None = None,
) -> None:
    """Write ``leaderboard.{json,csv,md}``, (``plots``) the figures and the page
    ``leaderboard.html`` (with the robustness ``grid`` if given) into ``out``."""
    rows = document["rows"]
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "leaderboard.json", document, sort_keys=True)
    atomic_write_text(out / "leaderboard.csv", format_csv(rows))
    atomic_write_text(out / "leaderboard.md", format_markdown(document))
    if plots:
        plot_final_errors(rows, runs, out / "final_error.png")
        plot_learning_curves(runs, out / "learning_curves.png")
        learners = list(dict.fromkeys(run.agent for run in runs if run.learning_curve))
        for stale in out.glob("learning_curves_*.png"):  # an agent no longer ranked
            if stale.stem.removeprefix("learning_curves_") not in learners:
                stale.unlink()
        for algo in learners:
            plot_learning_curves(runs, out / f"learning_curves_{algo}.png", algos=[algo])
        plot_final_shapes(runs, out / "final_shapes.png")
        statistics = document.get("statistics")
        if statistics:
            plot_aggregate_iqm(statistics, out / "aggregate_iqm.png")
            plot_performance_profiles(statistics, out / "performance_profile.png")
            plot_probability_of_improvement(statistics, out / "probability_of_improvement.png")
    # last: the page shows the figures beside it
    write_board_page(out / PAGE_NAME, PageInput(document, out), grid)


__all__ = [
    "GENERATED_HEADER",
    "LEADERBOARD_FORMAT",
    "ROW_FIELDS",
    "plan_board",
    "write_leaderboard",
    "run_leaderboard",
    "train_missing_runs",
]

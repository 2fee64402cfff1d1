"""``softarm robustness``: every agent x task x perturbation, one cell file each.

Agents are identified or trained on the nominal arm only; each cell evaluates one of
them on one task of one perturbed arm (:data:`PERTURBATIONS`, env arguments of
``SoftArmShape-v0``). Tasks are the letters, the paper's tip target and the 20 held-out
pool targets (:func:`soft_shape_envs.targets.heldout_target_ids`), all as their
points on the *nominal* arm, so a perturbation changes the arm and never the goal.

A job is one (agent, task) pair over every perturbation (the strain agent fits a
target once and reuses it); jobs run on a process pool (or any
``concurrent.futures.Executor``), and every cell is written atomically to
``DIR/cells/<agent>/<run>/<task>/<perturbation>.json``: an interrupted grid resumes
without recomputing finished cells, and the tables are made from the cell files. A
cell records its agent's settings (``MPCSettings`` for the Koopman agents); a cell
whose settings differ from the agent's current ones (its defaults changed) is
recomputed, never reused.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.experiments.report import format_csv
from soft_shape_envs.executors import ProgressCallback, run_jobs
from soft_shape_envs.provenance import atomic_write_text, git_commit, package_versions, write_json
from soft_shape_envs.tables import markdown_table
from soft_shape_envs.tasks import training_task

ROBUSTNESS_FORMAT = "softarm-robustness"
ROBUSTNESS_FORMAT_VERSION = 1
CELL_FORMAT_VERSION = 1
SUCCESS_THRESHOLD_M = 0.01

PERTURBATIONS: dict[str, dict[str, Any]] = {
    "nominal": {},
    "E x0.7": {"youngs_modulus_pa": 0.7e7},
    "E x0.85": {"youngs_modulus_pa": 0.85e7},
    "E x1.15": {"youngs_modulus_pa": 1.15e7},
    "E x1.3": {"youngs_modulus_pa": 1.3e7},
    "gravity": {"gravity": True},
    "payload 0.05 kg": {"gravity": True, "tip_mass_kg": 0.05},
    "payload 0.2 kg": {"gravity": True, "tip_mass_kg": 0.2},
    "noise 1 mm": {"observation_noise_std": 1e-3},
    "noise 5 mm": {"observation_noise_std": 5e-3},
    "delay 1": {"action_delay_steps": 1},
    "delay 3": {"action_delay_steps": 3},
    "combined": {
        "youngs_modulus_pa": 0.85e7,
        "gravity": True,
        "tip_mass_kg": 0.05,
        "observation_noise_std": 1e-3,
        "action_delay_steps": 1,
    },
}
"""The perturbation grid: name -> env arguments (E = Young's modulus, 1e7 Pa nominal)."""


@dataclass(frozen=True)
class AgentEntry:
    """One agent of the grid: a registry name, what it is loaded from, and its seed.

    Attributes:
        name: the agent registry name (``koopman-mpc-strain``, ``ppo``, ``zero``, ...).
        source: its model file; for a run-folder agent where its runs are (one run
            folder, or a folder that :func:`agents.registry.find_runs` searches for
            ``<task>/seed_<seed>/`` per training task: the held-out targets use the
            goal-conditioned ``random`` run).
        seed: the training seed of a run-folder agent's runs; None for one run folder
            and for the other agents.
        mpc_solver: the QP solver of an MPC agent (``--mpc-solver``; None: its default).
    """

    name: str
    source: str | None = None
    seed: int | None = None
    mpc_solver: str | None = None

    @property
    def needs(self) -> str:
        """What the registered agent needs (``"nothing"``, ``"model file"``, ``"run folder"``)."""
        from agents.registry import get_agent_spec

        return get_agent_spec(self.name).needs

    @property
    def run(self) -> str:
        """The cell folder of this agent's source (``-`` for fixed baselines):
        ``<agent folder>-seed_<n>`` for seeded runs."""
        from agents.registry import runs_root

        if self.source is None:
            return "-"
        if self.seed is None:
            return Path(self.source).name
        return f"{runs_root(self.source, self.name).name}-seed_{self.seed}"

    def source_for(self, task: str) -> str | None:
        """What the agent is loaded from on ``task`` (None: no finished run of it)."""
        if self.source is None or self.needs != "run folder" or self.seed is None:
            return self.source
        from agents.registry import find_runs

        runs = find_runs(self.source, self.name, task, [self.seed])
        return str(runs[0]) if runs else None

    def covers(self, task: str) -> bool:
        """False for a run-folder agent without a finished run of ``task``.

        Raises:
            ValueError: an RL run trained with another algorithm than ``name``.
        """
        if self.needs != "run folder":
            return True
        from agents.rl.run import RUN_FILE, read_run, run_algo

        source = self.source_for(task)
        if source is None:
            return False
        if (Path(source) / RUN_FILE).is_file():
            trained = run_algo(read_run(Path(source)))
            if trained != self.name:
                raise ValueError(f"{source}: a {trained} run, listed as {self.name}")
        return True


def grid_entries(
    choices: Sequence[Any],
    tasks: Sequence[str],
    run_seeds: Sequence[int] | None = None,
    mpc_solver: str | None = None,
) -> list[AgentEntry]:
    """The grid's agents from chosen ones (:class:`agents.registry.AgentChoice`): a
    Koopman model under its lift's agent name, a run-folder agent once per training
    seed that has a finished run of any task (:func:`agents.registry.find_runs`, the
    leaderboard's convention), any other agent once; ``mpc_solver`` is every entry's
    QP solver (None: each agent's default)."""
    from agents.registry import find_runs, run_seed

    entries: list[AgentEntry] = []
    for choice in choices:
        spec = choice.check()
        choice = choice.resolved()
        source = None if choice.source is None else str(choice.source)
        if spec.needs != "run folder":
            entries.append(AgentEntry(choice.name, source, mpc_solver=mpc_solver))
            continue
        assert source is not None  # checked: a run-folder agent has a source
        runs = [run for task in tasks for run in find_runs(source, choice.name, task, run_seeds)]
        seeds = sorted({run_seed(run) for run in runs} - {None})  # type: ignore[type-var]
        if any(run_seed(run) is None for run in runs):  # SOURCE is one run folder
            entries.append(AgentEntry(choice.name, source, mpc_solver=mpc_solver))
        entries += [AgentEntry(choice.name, source, seed, mpc_solver) for seed in seeds]
    return entries


def grid_tasks(n_heldout: int | None = None) -> dict[str, Any]:
    """Task name -> ``target=`` of every task of the grid: the tip task by name, the
    letters and the held-out targets as their (5, 3) points on the nominal arm."""
    from soft_shape_envs.config import RodConfig
    from soft_shape_envs.targets import heldout_target_ids, letter_target, pool_target
    from soft_shape_envs.tasks import LETTERS, benchmark_task_names

    nominal = RodConfig()
    tasks: dict[str, Any] = {}
    for name in benchmark_task_names():
        tasks[name] = letter_target(name, nominal, 1000.0).points_m if name in LETTERS else name
    ids = heldout_target_ids()
    for target_id in ids[:n_heldout] if n_heldout is not None else ids:
        tasks[f"heldout-{target_id:03d}"] = pool_target(nominal, 1000.0, 0.3, target_id).points_m
    return tasks


def _cell_path(out_dir: Path, agent: AgentEntry, task: str, perturbation: str) -> Path:
    safe = perturbation.replace(" ", "_").replace(".", "p")
    return out_dir / "cells" / agent.name / agent.run / task / f"{safe}.json"


def agent_settings(predictor: Any) -> dict[str, Any]:
    """The settings a cell records for its agent (JSON values): the predictor's
    ``settings`` dataclass, or {} for an agent without one (baselines, RL runs)."""
    settings = getattr(predictor, "settings", None)
    if not dataclasses.is_dataclass(settings) or isinstance(settings, type):
        return {}
    # MPCSettings under its flat names, as cells recorded them before it was split
    flat = settings.to_flat() if hasattr(settings, "to_flat") else dataclasses.asdict(settings)
    document: dict[str, Any] = json.loads(json.dumps(flat))
    return document


def _is_current(path: Path, settings: Mapping[str, Any]) -> bool:
    """True when the cell file exists and was computed with these agent settings."""
    if not path.is_file():
        return False
    return bool(json.loads(path.read_text()).get("agent_settings", {}) == settings)


def _run_fingerprint(agent: AgentEntry, task: str) -> dict[str, Any]:
    """What identifies a run-folder agent's run on ``task`` in its cells: the sha256 of
    the file that finishes it (an RL run's final model), so that a run retrained in the
    same folder is evaluated again; {} for an agent that is not a run."""
    if agent.needs != "run folder":
        return {}
    from agents.registry import get_agent_spec

    model = Path(str(agent.source_for(task))) / get_agent_spec(agent.name).run_file
    return {"model_sha256": hashlib.sha256(model.read_bytes()).hexdigest()}


def _rl_runs(covered: Mapping[AgentEntry, Sequence[str]]) -> list[dict[str, Any]]:
    """What each RL row evaluated, task by task (training tasks once each): the run
    folder, its hyperparameter file, a hash of the resolved values, arms and budget,
    from its ``run.json``. A row may hold runs of different configurations (one task
    retrained with a newer tuned file), which its section then says."""
    from agents.rl.hyperparams import hyperparams_digest
    from agents.rl.run import RUN_FILE, read_run, run_configuration

    runs: list[dict[str, Any]] = []
    for agent, tasks in covered.items():
        if agent.needs != "run folder":
            continue
        for task in dict.fromkeys(training_task(t) for t in tasks):
            source = Path(str(agent.source_for(task)))
            info = read_run(source) if (source / RUN_FILE).is_file() else {}
            recorded = run_configuration(info)
            hyperparams = recorded.pop("hyperparams")
            runs.append(
                {
                    "agent": agent.name,
                    "run": agent.run,
                    "task": task,
                    "source": str(source),
                    "hyperparams_sha256": None
                    if hyperparams is None
                    else hyperparams_digest(hyperparams),
                    **recorded,
                }
            )
    return runs


def _sensor_noise(kwargs: Mapping[str, Any]) -> float:
    """The sensor model a cell states (its ``observation_noise_std`` [m], 0 if none):
    what an MPC agent's state estimator is told."""
    return float(kwargs.get("observation_noise_std", 0.0))


def _build_agent(agent: AgentEntry, task: str, env: Any, sensor_noise: float = 0.0) -> Any:
    from agents.registry import make_agent

    max_torque = float(env.unwrapped.max_torque_density)
    return make_agent(
        agent.name,
        agent.source_for(task),
        max_torque,
        mpc_solver=agent.mpc_solver,
        observation_noise_std=sensor_noise,
    )


def _current_settings(
    agent: AgentEntry, env_kwargs: Mapping[str, Any], grid: Mapping[str, Mapping[str, Any]]
) -> dict[str, dict[str, Any]]:
    """Per perturbation, the settings of ``agent`` as the grid builds it (one env and
    one load per sensor model); {} for runs, whose cells record their model's hash
    instead (:func:`_run_fingerprint`)."""
    if agent.needs == "run folder":
        return {name: {} for name in grid}
    import gymnasium as gym

    import soft_shape_envs  # noqa: F401  (registers the env)
    from soft_shape_envs import ENV_ID

    by_noise: dict[float, dict[str, Any]] = {}
    env = gym.make(ENV_ID, **env_kwargs)
    try:
        for noise in {_sensor_noise({**env_kwargs, **p}) for p in grid.values()}:
            by_noise[noise] = agent_settings(_build_agent(agent, "nominal", env, noise))
    finally:
        env.close()
    return {name: by_noise[_sensor_noise({**env_kwargs, **p})] for name, p in grid.items()}


def _job(
    out_dir: str,
    agent: AgentEntry,
    task: str,
    target: Any,
    perturbations: Mapping[str, Mapping[str, Any]],
    episodes: int,
    env_kwargs: Mapping[str, Any],
    commit: str = "",
    settings: Mapping[str, Mapping[str, Any]] | None = None,
) -> int:
    """Evaluate one agent on one task under every missing perturbation; cells written
    (``settings``: the agent's per perturbation, as :func:`_current_settings` gives
    them). An MPC agent is told each cell's sensor model (``observation_noise_std``)."""
    import gymnasium as gym

    import soft_shape_envs  # noqa: F401  (registers the env)
    from agents.evaluation import evaluate, summarise
    from soft_shape_envs import ENV_ID
    from soft_shape_envs.plugins import load_plugins

    load_plugins()  # a fresh worker (Ray) registers the installed plugins' agents too

    root = Path(out_dir)
    predictors: dict[float, Any] = {}
    written = 0
    fingerprint = _run_fingerprint(agent, task)
    for name, perturbation in perturbations.items():
        path = _cell_path(root, agent, task, name)
        if _is_current(path, {**(settings or {}).get(name, {}), **fingerprint}):
            continue
        kwargs = {**env_kwargs, **perturbation, "target": target}
        noise = _sensor_noise(kwargs)
        env = gym.make(ENV_ID, **kwargs)
        try:
            predictor = predictors.get(noise)
            if predictor is None or agent.source is None:
                # a model-based agent restarts from its model every episode, so one
                # instance per sensor model serves every cell (and keeps its per-target
                # caches); a baseline is rebuilt so that each cell's random stream is
                # its own
                predictor = predictors[noise] = _build_agent(agent, task, env, noise)
            records = evaluate(predictor, env, seeds=list(range(episodes)))
        finally:
            env.close()
        summary = summarise(records)
        cell = {
            "format_version": CELL_FORMAT_VERSION,
            "commit": commit,
            "agent": agent.name,
            "run": agent.run,
            "source": agent.source_for(task),
            "task": task,
            "perturbation": name,
            "env_kwargs": dict(perturbation),
            "episodes": len(records),
            "final_error_m": summary["final_error_m"],
            "final_error_m_std": summary["final_error_m_std"],
            "success_rate": float(
                np.mean([r.final_error_m < SUCCESS_THRESHOLD_M for r in records])
            ),
            "diverged": summary["diverged"],
            "time_to_1cm_s": summary["time_to_1cm_s"],
            "control_ms_median": summary["control_ms_median"],
            "agent_settings": {**agent_settings(predictor), **fingerprint},
        }
        write_json(path, cell)
        written += 1
    return written


def run_robustness(
    out_dir: Path | str,
    agents: Sequence[AgentEntry],
    perturbations: Mapping[str, Mapping[str, Any]] | None = None,
    n_heldout: int | None = None,
    episodes: int = 1,
    env_kwargs: Mapping[str, Any] | None = None,
    executor: Executor | None = None,
    progress: bool | ProgressCallback = False,
    plots: bool = True,
) -> dict[str, Any]:
    """Run (or resume) the grid and write ``robustness.{md,csv,json}`` and the heat map.

    Args:
        out_dir: the grid folder (``cells/`` holds one file per finished cell).
        agents: the agents (registry names with their model file or run folder;
            :func:`grid_entries` makes them from ``--agent`` choices).
        perturbations: name -> env arguments (default :data:`PERTURBATIONS`).
        n_heldout: held-out targets (default all 20).
        episodes: evaluation episodes per cell (reset seeds 0, 1, ...; the noise of a
            noisy arm differs between them).
        env_kwargs: extra ``gym.make`` arguments of every cell (e.g. ``n_elements``).
        executor: where jobs run (default a process pool on every core).
        progress: True: a progress bar with the ETA; a callable: called as
            ``progress(done, total, eta_s)`` after each job
            (:func:`soft_shape_envs.executors.run_jobs`).
        plots: write ``robustness.png``.

    Returns:
        The ``robustness.json`` document.
    """
    out = Path(out_dir)
    commit = git_commit()  # of the code that computes this call's cells
    grid = dict(PERTURBATIONS if perturbations is None else perturbations)
    _check_agents(agents)
    tasks = grid_tasks(n_heldout)
    covered = {agent: [task for task in tasks if agent.covers(task)] for agent in agents}
    env_kwargs = dict(env_kwargs or {})
    settings = {agent: _current_settings(agent, env_kwargs, grid) for agent in agents}
    fingerprints = {  # one model hash per agent and task
        (agent, task): _run_fingerprint(agent, task) for agent in agents for task in covered[agent]
    }

    def finished(job: Sequence[Any]) -> bool:  # every cell of the job is current
        _, agent, task, *_ = job
        return all(
            _is_current(
                _cell_path(out, agent, task, n), {**settings[agent][n], **fingerprints[agent, task]}
            )
            for n in grid
        )

    start = time.perf_counter()
    jobs = [
        (str(out), agent, task, target, grid, episodes, env_kwargs, commit, settings[agent])
        for agent in agents
        for task, target in tasks.items()
        if task in covered[agent]
    ]
    run_jobs(_job, jobs, executor, finished=finished, progress=progress, label="robustness")
    cells = [
        json.loads(_cell_path(out, agent, task, name).read_text())
        for agent in agents
        for task in covered[agent]
        for name in grid
    ]
    document = _document(commit, agents, tasks, grid, episodes, env_kwargs, cells, covered)
    document["wall_clock_s"] = time.perf_counter() - start
    write_grid(out, document, plots)
    return document


def _check_agents(agents: Sequence[AgentEntry]) -> None:
    """``ValueError`` for an unregistered agent or one without the source it needs."""
    from agents.registry import get_agent_spec

    for agent in agents:
        spec = get_agent_spec(agent.name)  # ValueError for an unregistered name
        if spec.needs != "nothing" and agent.source is None:
            raise ValueError(f"agent {agent.name!r} needs a {spec.needs}")


def _document(
    commit: str,
    agents: Sequence[AgentEntry],
    tasks: Mapping[str, Any],
    grid: Mapping[str, Mapping[str, Any]],
    episodes: int,
    env_kwargs: Mapping[str, Any],
    cells: list[dict[str, Any]],
    covered: Mapping[AgentEntry, Sequence[str]],
) -> dict[str, Any]:
    """The ``robustness.json`` document of the grid's cells."""
    return {
        "format": ROBUSTNESS_FORMAT,
        "format_version": ROBUSTNESS_FORMAT_VERSION,
        "commit": commit,
        "cell_commits": sorted({c.get("commit") or "unrecorded" for c in cells}),
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "versions": package_versions(),
        "config": {
            "agents": [
                {"name": a.name, "source": a.source, "seed": a.seed, "run": a.run} for a in agents
            ],
            "tasks": list(tasks),
            "perturbations": dict(grid),
            "episodes": episodes,
            "env_kwargs": dict(env_kwargs),
            "heldout_targets": "pool ids 0, 10, ..., 190 of soft_shape_envs.targets "
            "(RANDOM_TARGET_POOL_SEED), on the nominal arm",
        },
        "rows": cells,
        "runs": _rl_runs(covered),
    }


def write_grid(out: Path, document: Mapping[str, Any], plots: bool = True) -> None:
    """Write ``robustness.{json,csv,md}`` and (``plots``) the heat map into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "robustness.json", document, sort_keys=True)
    atomic_write_text(out / "robustness.csv", format_csv(document["rows"], CSV_FIELDS))
    atomic_write_text(out / "robustness.md", format_markdown(document))
    if plots:
        plot_heat_map(document, out / "robustness.png")


CSV_FIELDS = (
    "agent",
    "run",
    "task",
    "perturbation",
    "final_error_m",
    "success_rate",
    "diverged",
    "episodes",
    "time_to_1cm_s",
    "control_ms_median",
)


def _groups(document: Mapping[str, Any]) -> dict[str, list[str]]:
    tasks = document["config"]["tasks"]
    heldout = [t for t in tasks if t.startswith("heldout-")]
    named = [t for t in tasks if not t.startswith("heldout-")]
    groups = {task: [task] for task in named}
    if heldout:
        groups[f"held-out ({len(heldout)})"] = heldout
    return groups


def summary_table(document: Mapping[str, Any]) -> list[dict[str, Any]]:
    """One row per agent (and run) x task group x perturbation: mean final error over
    the group's cells (held-out: also the worst), success rate, divergences."""
    rows = []
    agents = document["config"]["agents"]  # a document written before "run": rebuilt
    for agent, run in ((a["name"], a.get("run") or _entry(a).run) for a in agents):
        for group, tasks in _groups(document).items():
            for name in document["config"]["perturbations"]:
                cells = [
                    c
                    for c in document["rows"]
                    if c["agent"] == agent
                    and c["run"] == run
                    and c["task"] in tasks
                    and c["perturbation"] == name
                ]
                if not cells:  # an RL agent with no run for this task
                    continue
                errors = np.array([c["final_error_m"] for c in cells])
                rows.append(
                    {
                        "agent": agent,
                        "run": run,
                        "group": group,
                        "perturbation": name,
                        "final_error_m": float(errors.mean()),
                        "worst_final_error_m": float(errors.max()),
                        "success_rate": float(np.mean([c["success_rate"] for c in cells])),
                        "diverged": int(sum(c["diverged"] for c in cells)),
                        "episodes": int(sum(c["episodes"] for c in cells)),
                    }
                )
    return rows


def _entry(recorded: Mapping[str, Any]) -> AgentEntry:
    return AgentEntry(recorded["name"], recorded["source"], recorded.get("seed"))


def format_markdown(document: Mapping[str, Any]) -> str:
    """``robustness.md``: per agent, final error [cm] by task group and perturbation."""
    perturbations = list(document["config"]["perturbations"])
    rows = summary_table(document)
    lines = [
        "# Robustness: agents identified or trained on the nominal arm, off it",
        "",
        f"Generated by `softarm robustness` at commit `{document['commit']}` (cells "
        f"computed at {', '.join(f'`{c}`' for c in document.get('cell_commits', []))}; a "
        "resumed grid keeps finished cells). Final mean "
        "tracking error [cm] after one episode (300 steps, 3 s) per cell; a held-out cell "
        "is the mean over the held-out targets (worst in brackets); `!` marks a cell with "
        "a divergence. An RL agent's row evaluates its run of each task (trained on the "
        "nominal arm; the held-out targets use its goal-conditioned `random` run); `-`: "
        "no such run. Perturbations: "
        + "; ".join(
            f"{name}: {', '.join(f'{k}={v}' for k, v in kwargs.items()) or 'Table I'}"
            for name, kwargs in document["config"]["perturbations"].items()
        )
        + ".",
        "",
    ]
    agents: list[tuple[str, str]] = []
    for row in rows:
        if (row["agent"], row["run"]) not in agents:
            agents.append((row["agent"], row["run"]))
    for agent, run in agents:
        mine = [r for r in rows if r["agent"] == agent and r["run"] == run]
        table = [
            [group, *(_grid_cell(mine, group, name) for name in perturbations)]
            for group in _groups(document)
        ]
        lines += [
            f"## {agent}" + ("" if run == "-" else f" ({run})"),
            "",
            markdown_table(
                ["task", *perturbations], table, ["left"] + ["right"] * len(perturbations)
            ),
        ]
        lines += _run_lines(document.get("runs", []), agent, run)
        lines.append("")
    return "\n".join(lines)


def _grid_cell(rows: Sequence[Mapping[str, Any]], group: str, perturbation: str) -> str:
    """One cell of a section's table: the mean final error [cm] of a task group under a
    perturbation (held-out: the worst in brackets), ``!`` after a divergence, ``-``
    where the agent has no run of the group's tasks."""
    found = [r for r in rows if r["group"] == group and r["perturbation"] == perturbation]
    if not found:
        return "-"
    [row] = found
    text = f"{row['final_error_m'] * 100:.2f}"
    if group.startswith("held-out"):
        text += f" ({row['worst_final_error_m'] * 100:.1f})"
    if row["diverged"]:
        text += " !"
    return text


def _run_lines(runs: Sequence[Mapping[str, Any]], agent: str, run: str) -> list[str]:
    """The runs an RL section evaluated: per training task its folder, hyperparameter
    file and hash (12 characters), arms and budget; [] for a section without runs."""
    mine = [r for r in runs if r["agent"] == agent and r["run"] == run]
    if not mine:
        return []
    lines = ["", "Runs evaluated (`run.json`):", ""]
    for r in mine:
        digest = (r["hyperparams_sha256"] or "-")[:12]
        lines.append(
            f"- {r['task']}: `{r['source']}`, `{r['hyperparams_file'] or '-'}` "
            f"(sha256 {digest}), {r['n_envs'] or '-'} arms, {r['timesteps'] or '-'} env steps"
        )
    digests = {r["hyperparams_sha256"] for r in mine}
    if len(digests) > 1:
        lines += ["", f"These runs trained with {len(digests)} different configurations."]
    return lines


def plot_heat_map(document: Mapping[str, Any], path: Path) -> Path:
    """Heat map of the mean final error (log colour scale): rows agent x task group,
    columns perturbations."""
    from matplotlib.colors import LogNorm
    from matplotlib.figure import Figure

    perturbations = list(document["config"]["perturbations"])
    rows = summary_table(document)
    labels: list[str] = []
    for row in rows:
        label = f"{row['agent']} | {row['group']}"
        if label not in labels:
            labels.append(label)
    values = np.full((len(labels), len(perturbations)), np.nan)
    for row in rows:
        i = labels.index(f"{row['agent']} | {row['group']}")
        values[i, perturbations.index(row["perturbation"])] = row["final_error_m"] * 100
    figure = Figure(figsize=(1.0 * len(perturbations) + 4, 0.28 * len(labels) + 2), dpi=100)
    ax = figure.add_subplot()
    image = ax.imshow(
        np.clip(values, 1e-3, None), aspect="auto", cmap="viridis", norm=LogNorm(1e-3, 100)
    )
    ax.set_xticks(range(len(perturbations)), perturbations, rotation=45, ha="right", fontsize=8)
    ax.set_yticks(range(len(labels)), labels, fontsize=7)
    for i in range(len(labels)):
        for j in range(len(perturbations)):
            ax.text(j, i, f"{values[i, j]:.2g}", ha="center", va="center", fontsize=5, color="w")
    figure.colorbar(image, ax=ax, label="final tracking error [cm]")
    ax.set_title("Final tracking error off the nominal arm")
    figure.tight_layout()
    figure.savefig(path)
    return path

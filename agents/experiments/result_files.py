"""Result files: one versioned JSON document per agent x task x run, and its protocol.

A result file is what ``softarm evaluate --benchmark OUT`` writes and ``softarm
leaderboard --results DIR`` reads: one run of one agent on one task (the run: an RL
training seed, a Koopman model fitted on one set of identification data, a plugin
agent's run id), with the protocol it was evaluated under, what it was trained on,
every evaluation episode and their summary. ``docs/protocol.md`` is its user guide;
``result.schema.json`` (beside this module, JSON Schema draft 2020-12) is its formal
definition, checked whenever a file is written or read (``jsonschema``, the ``[board]``
extra).

Layout (every key required unless marked optional)::

    format          "softarm-result"
    format_version  1
    agent           {name, family, description}
    run             {id, seeds, seed_kind, source}
    protocol        {env_id, env_version, env_kwargs, task, evaluation_seeds, metrics}
    training        {samples, samples_kind, wall_clock_s, learning_curve,
                     hyperparams, hyperparams_file, n_envs}
    episodes        [one agents.evaluation.EpisodeRecord each, errors_m included]
    summary         agents.evaluation.summarise(episodes)
    provenance      {commit, versions, created_utc, generated_by, platform}

``protocol`` is what a board compares (:func:`protocol_mismatches`): the env id and
version, the env's resolved arguments (every ``EnvSettings`` and ``RodConfig`` field
and ``max_episode_steps``, so the control period, perturbations and noise too; not
``physics_backend``, which changes how the rod is stepped, not what is simulated), the
task (name, kind, tracked points and the target of every evaluation seed), the
evaluation seeds and the metrics' units and parameters.

:data:`RESULT_FORMAT_VERSION` is bumped when a reader of the previous version would
misread a file of the new one: a required key added, removed or renamed, a unit or
the meaning of a value changed (a metric's definition included). Optional keys may be
added without a bump. A reader refuses any other version.

No torch and no simulator at import time; :func:`task_protocol` builds the env.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import fields
from functools import lru_cache
from pathlib import Path
from typing import Any

from agents.evaluation import EARLY_ERROR_TIME_S, SETTLE_THRESHOLD_M, EpisodeRecord, summarise
from agents.experiments.statistics import AgentRun
from soft_shape_envs import ENV_ID
from soft_shape_envs.blas import numeric_platform
from soft_shape_envs.provenance import git_commit, package_versions, write_json
from soft_shape_envs.settings import json_ready
from soft_shape_envs.tasks import HELDOUT_TASK

RESULT_FORMAT = "softarm-result"
RESULT_FORMAT_VERSION = 1
SCHEMA_PATH = Path(__file__).with_name("result.schema.json")
"""The JSON Schema of a result file (package data)."""

NOT_PROTOCOL = ("env_kwargs.physics_backend",)
"""Recorded but not compared: how the rod is stepped (both backends give the same
trajectories to about 1e-15 m), not what is simulated."""
FLOAT_TOLERANCE = 1e-9
"""Relative tolerance of a number's comparison (targets are computed by the statics
solver, whose last bits may differ between numpy builds)."""

METRICS: dict[str, dict[str, Any]] = {
    "final_error_m": {
        "unit": "m",
        "definition": "mean over the task's tracked points of the Euclidean distance "
        "between each point and its target, after the episode's last step",
        "parameters": {},
    },
    "success": {
        "unit": "1",
        "definition": "the env's is_success after the last step: final_error_m below "
        "the env argument success_threshold_m",
        "parameters": {},
    },
    "error_at_0p5s_m": {
        "unit": "m",
        "definition": "the tracking error (as final_error_m) after round(time_s / "
        "control_period_s) steps, or at the last step of a shorter episode",
        "parameters": {"time_s": EARLY_ERROR_TIME_S},
    },
    "time_to_1cm_s": {
        "unit": "s",
        "definition": "(k + 1) * control_period_s for the last step k (0 = reset) whose "
        "tracking error is >= threshold_m; 0 if none is; null if the last one is",
        "parameters": {"threshold_m": SETTLE_THRESHOLD_M},
    },
    "episode_return": {
        "unit": "m^2",
        "definition": "sum over the steps of the reward -sum_i ||p_i - p_i_ref||^2 - "
        "ctrl_cost_weight * ||a||^2 (a: the clipped action)",
        "parameters": {},
    },
    "control_ms_median": {
        "unit": "ms",
        "definition": "median wall time of one predict call over the episode",
        "parameters": {},
    },
    "control_ms_p95": {
        "unit": "ms",
        "definition": "95th percentile of the wall time of one predict call",
        "parameters": {},
    },
    "diverged": {
        "unit": "1",
        "definition": "the episode ended in a numerical blow-up (the env's diverged)",
        "parameters": {},
    },
}
"""The per-episode metrics of :class:`agents.evaluation.EpisodeRecord`: unit, definition
and parameters. A run's score on a metric is its mean over the run's episodes."""


class ResultFileError(ValueError):
    """A result file that is malformed, of another format, or of another protocol."""


def board_env_kwargs(task: str, env_kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """The ``gym.make(ENV_ID, ...)`` arguments the board evaluates ``task`` with:
    ``target=task``, or for :data:`~soft_shape_envs.tasks.HELDOUT_TASK` the random
    task's held-out split."""
    if task == HELDOUT_TASK:
        return {"target": "random", "random_target_split": "heldout", **env_kwargs}
    return {"target": task, **env_kwargs}


def evaluation_seeds(task: str, seeds: Sequence[int]) -> list[int]:
    """The reset seeds the board evaluates ``task`` on: ``seeds``, or for the held-out
    task 0..19 (one episode per held-out target)."""
    if task == HELDOUT_TASK:
        from soft_shape_envs.targets import N_HELDOUT_TARGETS

        return list(range(N_HELDOUT_TARGETS))
    return [int(seed) for seed in seeds]


def resolved_env_kwargs(env: Any) -> dict[str, Any]:
    """Every argument of ``env`` (a made ``SoftArmShape-v0``), flat and JSON-ready: the
    ``EnvSettings`` fields, the ``RodConfig`` fields and ``max_episode_steps``."""
    settings = env.unwrapped.settings
    kwargs = {
        item.name: json_ready(getattr(settings, item.name))
        for item in fields(settings)
        if item.name != "rod_config"
    }
    kwargs.update(settings.rod_config.to_dict())
    kwargs["max_episode_steps"] = env.spec.max_episode_steps
    return kwargs


@lru_cache(maxsize=32)
def _task_protocol(task: str, seeds: tuple[int, ...], env_json: str) -> str:
    """:func:`task_protocol` as JSON text (hashable arguments, an immutable result: cached)."""
    import gymnasium as gym

    import soft_shape_envs  # noqa: F401  (registers the env)
    from soft_shape_envs.arm_shape_v0 import SoftArmShapeEnv

    env = gym.make(ENV_ID, **board_env_kwargs(task, json.loads(env_json)))
    try:
        unwrapped: SoftArmShapeEnv = env.unwrapped  # type: ignore[assignment]
        targets = []
        for seed in evaluation_seeds(task, seeds):
            observation, _ = env.reset(seed=seed)
            targets.append(observation["desired_goal"].astype(float).reshape(-1, 3).tolist())
        protocol = {
            "env_id": ENV_ID,
            "env_version": env.spec.version if env.spec is not None else None,
            "env_kwargs": resolved_env_kwargs(env),
            "task": {
                "name": task,
                "kind": type(unwrapped.task).__name__,
                "tracked_points": list(unwrapped.tracked_points),
                "targets_m": targets,
            },
            "evaluation_seeds": evaluation_seeds(task, seeds),
            "metrics": METRICS,
        }
    finally:
        env.close()
    return json.dumps(protocol)


def task_protocol(
    task: str, seeds: Sequence[int], env_kwargs: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """The protocol of ``task`` on the board's env: what a result file records and the
    board compares (built once per arguments; the targets from a reset at each seed).

    Args:
        task: a registered task or ``"heldout"``.
        seeds: the board's evaluation reset seeds (the held-out task: always 0..19).
        env_kwargs: the board's extra ``gym.make`` arguments (``n_elements``, ...).
    """
    env_json = json.dumps(json_ready(dict(env_kwargs or {})), sort_keys=True)
    return json.loads(_task_protocol(task, tuple(int(s) for s in seeds), env_json))


@lru_cache(maxsize=1)
def _validator() -> Any:
    try:
        from jsonschema import Draft202012Validator
    except ImportError as error:  # pragma: no cover - the [board] extra is missing
        raise ImportError(
            "result files are checked with jsonschema: pip install 'soft-shape-envs[board]'"
        ) from error
    schema = json.loads(SCHEMA_PATH.read_text())
    Draft202012Validator.check_schema(schema)
    return Draft202012Validator(schema)


def validate_result(document: Mapping[str, Any], where: str = "result file") -> None:
    """Check ``document`` against the format and the schema.

    Raises:
        ResultFileError: another format or version, or a schema violation; the message
            names ``where``, the JSON path and what is wrong.
    """
    found = (document.get("format"), document.get("format_version"))
    if found != (RESULT_FORMAT, RESULT_FORMAT_VERSION):
        raise ResultFileError(
            f"{where}: not a {RESULT_FORMAT} file of format_version {RESULT_FORMAT_VERSION} "
            f"(format {found[0]!r}, format_version {found[1]!r})"
        )
    from jsonschema.exceptions import best_match

    error = best_match(_validator().iter_errors(json_ready(dict(document))))
    if error is not None:
        at = error.json_path.removeprefix("$.") if error.json_path != "$" else "the document"
        raise ResultFileError(f"{where}: {at}: {error.message}")


def write_result(path: Path | str, document: Mapping[str, Any]) -> None:
    """Validate ``document`` (:func:`validate_result`) and write it atomically."""
    validate_result(document, str(path))
    write_json(path, document, sort_keys=True)


def read_result(path: Path | str) -> dict[str, Any]:
    """A result file, validated (:func:`validate_result`; ``ResultFileError`` also for
    a file that is not JSON)."""
    try:
        document = json.loads(Path(path).read_text())
    except json.JSONDecodeError as error:
        raise ResultFileError(f"{path}: not JSON ({error})") from None
    if not isinstance(document, dict):
        raise ResultFileError(f"{path}: a result file is a JSON object, got {type(document)}")
    validate_result(document, str(path))
    return document


def result_document(
    run: AgentRun,
    protocol: Mapping[str, Any],
    family: str,
    description: str,
    generated_by: str = "softarm evaluate --benchmark",
) -> dict[str, Any]:
    """The result file of one evaluated run.

    Args:
        run: the run, evaluated under ``protocol``.
        protocol: :func:`task_protocol` of its task.
        family: the agent's family (:data:`agents.registry.AGENT_FAMILIES`).
        description: the agent's one-line description.
        generated_by: the command that wrote it.
    """
    return {
        "format": RESULT_FORMAT,
        "format_version": RESULT_FORMAT_VERSION,
        "agent": {"name": run.agent, "family": family, "description": description},
        "run": {
            "id": run.run,
            "seeds": [int(s) for s in run.seeds],
            "seed_kind": run.seed_kind,
            "source": run.source,
        },
        "protocol": dict(protocol),
        "training": {
            "samples": run.training_samples,
            "samples_kind": run.training_samples_kind,
            "wall_clock_s": run.training_wall_clock_s,
            "learning_curve": run.learning_curve,
            "hyperparams": run.hyperparams,
            "hyperparams_file": run.hyperparams_file,
            "n_envs": run.n_envs,
        },
        "episodes": [record.to_dict() for record in run.records],
        "summary": summarise(run.records),
        "provenance": {
            "commit": git_commit(),
            "versions": package_versions(),
            "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "generated_by": generated_by,
            "platform": numeric_platform(),
        },
    }


def agent_run(document: Mapping[str, Any]) -> AgentRun:
    """The :class:`~agents.experiments.statistics.AgentRun` a result file holds (the
    leaderboard aggregates it like the runs it evaluates itself)."""
    training = document["training"]
    return AgentRun(
        agent=document["agent"]["name"],
        task=document["protocol"]["task"]["name"],
        run=document["run"]["id"],
        records=[EpisodeRecord(**record) for record in document["episodes"]],
        source=document["run"]["source"],
        training_samples=training["samples"],
        training_samples_kind=training["samples_kind"],
        training_wall_clock_s=training["wall_clock_s"],
        learning_curve=list(training["learning_curve"]),
        hyperparams=training["hyperparams"],
        hyperparams_file=training["hyperparams_file"],
        n_envs=training["n_envs"],
        seeds=[int(s) for s in document["run"]["seeds"]],
        seed_kind=document["run"]["seed_kind"],
    )


def protocol_mismatches(expected: Any, found: Any, path: str = "") -> list[tuple[str, Any, Any]]:
    """Where ``found`` differs from ``expected``: ``(dotted path, expected, found)``,
    numbers within :data:`FLOAT_TOLERANCE`, :data:`NOT_PROTOCOL` and the metrics'
    prose definitions skipped."""
    if path in NOT_PROTOCOL or (path.startswith("metrics.") and path.endswith(".definition")):
        return []
    if isinstance(expected, Mapping) and isinstance(found, Mapping):
        return [
            mismatch
            for key in dict.fromkeys([*expected, *found])
            for mismatch in protocol_mismatches(
                expected.get(key, "<absent>"),
                found.get(key, "<absent>"),
                f"{path}.{key}" if path else str(key),
            )
        ]
    if isinstance(expected, list) and isinstance(found, list) and len(expected) == len(found):
        return [
            mismatch
            for index, (a, b) in enumerate(zip(expected, found, strict=True))
            for mismatch in protocol_mismatches(a, b, f"{path}[{index}]")
        ]
    if _number(expected) and _number(found):
        if math.isclose(expected, found, rel_tol=FLOAT_TOLERANCE, abs_tol=1e-12):
            return []
    elif expected == found and type(expected) is type(found):
        return []
    return [(path, expected, found)]


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def check_protocol(document: Mapping[str, Any], expected: Mapping[str, Any], where: str) -> None:
    """Refuse a result file whose protocol is not ``expected`` (the board's), or whose
    episodes were not run on it (their seeds and targets).

    Raises:
        ResultFileError: names the first differing field and both values, e.g.
            ``env_kwargs.n_elements: the board uses 50, x.json has 20``, and how many
            more differ.
    """
    protocol = document["protocol"]
    mismatches = protocol_mismatches(expected, protocol)
    episodes = document["episodes"]
    mismatches += protocol_mismatches(
        {
            "evaluation_seeds": protocol["evaluation_seeds"],
            "targets_m": protocol["task"]["targets_m"],
        },
        {
            "evaluation_seeds": [e["seed"] for e in episodes],
            "targets_m": [e["desired_m"] for e in episodes],
        },
        "episodes",
    )
    if mismatches:
        field, ours, theirs = mismatches[0]
        more = f" (and {len(mismatches) - 1} more differences)" if len(mismatches) > 1 else ""
        raise ResultFileError(
            f"{field}: the board uses {json.dumps(ours)}, {where} has {json.dumps(theirs)}{more}"
        )


def find_result_files(folders: Sequence[Path | str]) -> list[Path]:
    """Every ``*.json`` under ``folders`` (recursively), sorted; a folder that does not
    exist or holds none raises (``FileNotFoundError``)."""
    found: list[Path] = []
    for folder in map(Path, folders):
        if folder.is_file():
            found.append(folder)
            continue
        if not folder.is_dir():
            raise FileNotFoundError(f"--results: no such folder {folder}")
        files = sorted(folder.rglob("*.json"))
        if not files:
            raise FileNotFoundError(f"--results: no result files (*.json) under {folder}")
        found += files
    return found


def submitted_runs(
    folders: Sequence[Path | str],
    tasks: Sequence[str],
    seeds: Sequence[int],
    env_kwargs: Mapping[str, Any] | None = None,
) -> list[tuple[Path, AgentRun]]:
    """The runs of the result files under ``folders``, each checked against the board's
    protocol (:func:`task_protocol` of its task with the board's ``seeds`` and
    ``env_kwargs``) and its agent against the registry.

    Raises:
        ResultFileError: a malformed file, one on a task the board does not rank, of an
            agent of another family than the registered one, of another protocol, or a
            run given twice.
        ValueError: the file's agent is not registered (load its plugin).
    """
    from agents.registry import get_agent_spec

    runs: dict[tuple[str, str, str], tuple[Path, AgentRun]] = {}
    for path in find_result_files(folders):
        document = read_result(path)
        task = document["protocol"]["task"]["name"]
        if task not in tasks:
            raise ResultFileError(
                f"task.name: the board ranks {', '.join(tasks)}, {path} has {task!r}"
            )
        agent = document["agent"]
        try:
            spec = get_agent_spec(agent["name"])
        except ValueError as error:
            raise ValueError(
                f"{path}: {error} (load the plugin that registers it: softarm --plugin MODULE)"
            ) from None
        if spec.family != agent["family"]:
            raise ResultFileError(
                f"agent.family: the board registers {agent['name']} as {spec.family!r}, "
                f"{path} has {agent['family']!r}"
            )
        check_protocol(document, task_protocol(task, seeds, env_kwargs), str(path))
        run = agent_run(document)
        key = (run.agent, run.task, run.run)
        if key in runs:
            raise ResultFileError(f"{path}: run {key} is also in {runs[key][0]}")
        runs[key] = (path, run)
    check_row_configurations(list(runs.values()))
    return list(runs.values())


BUDGET_TOLERANCE = 0.01
"""Relative spread of training samples a row's runs may have: one budget, whose last
rollout or resume ends a few thousand env steps past it (PPO at 1M: 1,003,520 and
1,003,664)."""


def row_configuration(run: AgentRun) -> tuple[str, int | None] | None:
    """What a row's trained runs must share: their hyperparameters' digest and arm
    count (None: the run records no hyperparameters, a Koopman or plugin run)."""
    from agents.rl.hyperparams import hyperparams_digest

    if run.hyperparams is None:
        return None
    return hyperparams_digest(run.hyperparams)[:12], run.n_envs


def check_row_configurations(submitted: Sequence[tuple[Path, AgentRun]]) -> None:
    """Refuse the submitted runs of one row (agent and task) that trained with other
    hyperparameters, arm counts or budgets than each other, like the board refuses its
    own run folders' (its spread would mix configurations with seeds).

    Raises:
        ResultFileError: naming the field, both values and both files.
    """
    rows: dict[tuple[str, str], list[tuple[Path, AgentRun]]] = {}
    for path, run in submitted:
        rows.setdefault((run.agent, run.task), []).append((path, run))
    for (agent, task), members in rows.items():
        (first_path, first), *others = members
        expected = row_configuration(first)
        for path, run in others:
            where = f"{path} and {first_path} (the {agent} row on {task})"
            found = row_configuration(run)
            if found != expected:
                raise ResultFileError(
                    f"training: hyperparameters x arms {expected} and {found} in {where}; "
                    "rank each configuration as a row of its own (--agent NAME@LABEL)"
                )
            theirs, its = first.training_samples, run.training_samples
            if theirs is None or its is None:
                continue
            if max(theirs, its) > min(theirs, its) * (1 + BUDGET_TOLERANCE):
                kind = run.training_samples_kind
                raise ResultFileError(
                    f"training.samples: {its:,} and {theirs:,} {kind} in {where}; "
                    "rank each budget as a row of its own (--agent NAME@LABEL)"
                )

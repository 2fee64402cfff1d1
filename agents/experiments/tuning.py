"""``tune``: a small Optuna search over one algorithm's hyperparameters on one task.

Each trial is a real training run (:func:`agents.rl.training.train_rl`) in
``out/trials/trial_<n>``, scored by the mean final tracking error (m) of its last
``score_points`` learning-curve points, the saved model's own evaluation included
(one deterministic evaluation is one sample of a noisy curve; a few smooth it).

- **The baseline in the same run.** The first trial is the shipped configuration (the
  file's values, searched only where they fall inside the space), so the table compares
  the search with the first guess at the same budget, seed and machine load.
- **Sampler and pruner.** Optuna's TPE sampler, seeded; a median pruner that stops a
  trial whose running score (the same smoothed error) is worse than the median of the
  earlier trials at the same env step, from half the budget on.
- **Resumable.** The study lives in ``out/study.db`` (SQLite), one study per folder,
  continued only with the same settings, which are checked before anything is
  recorded. Call :func:`tune` again with the same ``out`` to continue it: a trial
  whose process is gone is marked failed and queued again with its parameters (the
  baseline too). A process on this host is known gone from ``out/tune.lock`` (pid and
  host; a second live ``tune`` on the folder is refused); one on another host from its
  heartbeat, silent for :data:`HEARTBEAT_GRACE_S`. A trial stopped by Ctrl-C is queued
  again the same way. Trials run one at a time.
- **Outputs** (rewritten atomically after each trial): ``tuning.json`` (every trial:
  params, state, score, wall-clock), ``tuning.md`` (the table), ``tuning.png`` (every
  trial's learning curve) and ``best.yml``, an RL Zoo file (the tuned task's env id
  entry) that ``softarm train --hyperparams out/best.yml`` and ``python -m
  rl_zoo3.train -conf out/best.yml`` take.

A trial's folder is a run folder (``run.json``, ``model.zip``, ``best/``, ``tb/``, ...)
without checkpoints or replay buffer (an off-policy buffer is tens of MB, and a trial
is never resumed: a killed trial is retried from the start).

Optuna is an optional extra: ``pip install 'soft-shape-envs[tune]'``.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import math
import os
import socket
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from agents.rl.hyperparams import (
    ResolvedHyperparams,
    check_her_start,
    hyperparams_digest,
    merge_hyperparams,
    resolve_entry,
    resolve_hyperparams,
    zoo_entry,
)
from agents.rl.hyperparams import hyperparams_path as shipped_hyperparams_path
from agents.rl.run import REPLAY_BUFFER_FILE, read_run
from soft_shape_envs import MAX_EPISODE_STEPS
from soft_shape_envs.provenance import atomic_write_text, git_commit, json_ready, write_json
from soft_shape_envs.tables import markdown_table
from soft_shape_envs.tasks import task_env_id

STUDY_FILE = "study.db"
TUNING_FILE = "tuning.json"
TABLE_FILE = "tuning.md"
FIGURE_FILE = "tuning.png"
SEARCHED_FILE = "searched.yml"
"""The study's copy of the hyperparameter file it searches around."""
BEST_FILE = "best.yml"


class OptunaMissingError(ImportError, ValueError):
    """``tune`` without Optuna installed (a ``ValueError`` too: a bad option)."""


def _import_optuna() -> Any:
    try:
        import optuna
    except ImportError as error:
        raise OptunaMissingError(
            "tuning needs Optuna: pip install 'soft-shape-envs[tune]'"
        ) from error
    return optuna


@dataclasses.dataclass(frozen=True)
class Choice:
    """One of ``values`` (Optuna's categorical distribution)."""

    values: tuple[Any, ...]

    def suggest(self, trial: Any, name: str) -> Any:
        return trial.suggest_categorical(name, list(self.values))

    def contains(self, value: Any) -> bool:
        return value in self.values


@dataclasses.dataclass(frozen=True)
class FloatRange:
    """A float in ``[low, high]``, sampled uniformly (in its logarithm if ``log``)."""

    low: float
    high: float
    log: bool = False

    def suggest(self, trial: Any, name: str) -> Any:
        return trial.suggest_float(name, self.low, self.high, log=self.log)

    def contains(self, value: Any) -> bool:
        return isinstance(value, int | float) and self.low <= value <= self.high


Distribution = Choice | FloatRange

NET_ARCHS = {"64-64": [64, 64], "256-256": [256, 256], "400-300": [400, 300]}
"""``policy_kwargs.net_arch`` labels of the search spaces -> hidden layer sizes."""

SEARCH_SPACES: dict[str, dict[str, Distribution]] = {
    "ppo": {
        "learning_rate": FloatRange(5e-5, 1e-3, log=True),
        "n_steps": Choice((128, 256, 512)),
        "batch_size": Choice((128, 256, 512)),
        "n_epochs": Choice((5, 10, 20)),
        "gamma": Choice((0.95, 0.98, 0.99, 0.995)),
        "gae_lambda": Choice((0.9, 0.95, 0.98)),
        "clip_range": Choice((0.1, 0.2, 0.3)),
        "policy_kwargs.log_std_init": FloatRange(-2.0, 0.0),
        "policy_kwargs.net_arch": Choice(("64-64", "256-256")),
    },
    "sac": {
        "learning_rate": FloatRange(1e-4, 1e-3, log=True),
        "batch_size": Choice((128, 256, 512)),
        "gamma": Choice((0.95, 0.98, 0.99)),
        "tau": Choice((0.005, 0.01, 0.02)),
        "learning_starts": Choice((1000, 5000)),
        "gradient_steps": Choice((1, 2, 4)),
        "policy_kwargs.net_arch": Choice(("256-256", "400-300")),
    },
    "td3": {
        "learning_rate": FloatRange(1e-4, 1e-3, log=True),
        "batch_size": Choice((128, 256, 512)),
        "gamma": Choice((0.95, 0.98, 0.99)),
        "tau": Choice((0.005, 0.01, 0.02)),
        "gradient_steps": Choice((1, 2, 4)),
        "action_noise_std": Choice((0.05, 0.1, 0.2)),
        "policy_kwargs.net_arch": Choice(("256-256", "400-300")),
    },
}
"""Per algorithm: dotted hyperparameter key -> its range. Small on purpose (a handful
of trials); ``gradient_steps`` counts updates per vector step, i.e. per ``n_envs``
transitions."""


def hyperparams_of(algo: str, params: Mapping[str, Any]) -> dict[str, Any]:
    """The hyperparameter overrides of one trial's ``params`` (dotted keys nested;
    ``net_arch`` labels resolved, as ``{pi, vf}`` for PPO)."""
    overrides: dict[str, Any] = {}
    for key, value in params.items():
        if key == "policy_kwargs.net_arch":
            layers = NET_ARCHS[value]
            value = {"pi": list(layers), "vf": list(layers)} if algo == "ppo" else list(layers)
        *parents, leaf = key.split(".")
        node = overrides
        for parent in parents:
            node = node.setdefault(parent, {})
        node[leaf] = value
    return overrides


def baseline_params(
    algo: str,
    hyperparams: Mapping[str, Any],
    target: str,
    space: Mapping[str, Distribution] | None = None,
) -> dict[str, Any]:
    """The search-space params of the configuration ``hyperparams`` (a resolved task
    entry of ``target``), leaving out the keys whose value falls outside the space
    (``space``; default :func:`search_space` of ``algo`` on ``target``)."""
    params: dict[str, Any] = {}
    for key, distribution in (space or search_space(algo, target)).items():
        value: Any = hyperparams
        for part in key.split("."):
            value = value.get(part) if isinstance(value, Mapping) else None
        if key == "policy_kwargs.net_arch":
            if isinstance(value, Mapping):  # PPO {pi, vf}: only equal sizes have a label
                value = value.get("pi") if value.get("pi") == value.get("vf") else None
            labels = [label for label, sizes in NET_ARCHS.items() if sizes == value]
            value = labels[0] if labels else None
        if value is not None and distribution.contains(value):
            params[key] = value
    return params


def score_of(curve: Sequence[Mapping[str, Any]], points: int) -> float:
    """The mean ``final_error_m`` of the last ``points`` learning-curve points."""
    if not curve:
        return math.inf
    return float(sum(p["final_error_m"] for p in curve[-points:]) / len(curve[-points:]))


@dataclasses.dataclass(frozen=True)
class TuningResult:
    """What :func:`tune` wrote: the trials, the best one and the output files."""

    out: Path
    trials: list[dict[str, Any]]
    best: dict[str, Any] | None
    best_hyperparams_path: Path | None


HEARTBEAT_INTERVAL_S = 30
HEARTBEAT_GRACE_S = 120
"""A running trial whose process has sent no heartbeat for this long (it was killed)
is marked failed, and retried once, when the study is next continued."""
LOCK_FILE = "tune.lock"
"""The process running a folder's study (pid and host), removed when it stops."""
TPE_STARTUP_TRIALS = 4
"""Random trials before TPE models the results (Optuna's default, 10, exceeds the
handful of trials this search runs)."""
PRUNE_STARTUP_TRIALS = 3
"""Finished trials before the median pruner stops anyone: the baseline and two more."""
_RESERVED_OPTIONS = frozenset(
    {"hyperparams", "hyperparams_path", "overwrite", "resume", "on_evaluation", "overrides"}
    | {"progress_bar", "checkpoint_freq"}
)
"""``train_rl`` options the tuner sets itself."""


def search_space(
    algo: str, target: str, n_envs: int = 8, episode_steps: int = MAX_EPISODE_STEPS
) -> dict[str, Distribution]:
    """The search space of ``algo`` on ``target``: :data:`SEARCH_SPACES`, with
    ``learning_starts`` above one episode of every arm (``n_envs x episode_steps``)
    where HER relabels (the goal task of SAC and TD3: HER samples finished episodes
    only): 5000 and 10000 env steps when both exceed it, else 2 and 4 episodes of
    every arm."""
    space = dict(SEARCH_SPACES[algo])
    if target == "random" and "learning_starts" in space:
        episodes = n_envs * episode_steps
        starts = (5000, 10000) if episodes < 5000 else (2 * episodes, 4 * episodes)
        space["learning_starts"] = Choice(starts)
    return space


def _training_defaults(train_rl: Callable[..., Any]) -> dict[str, Any]:
    """``train_rl``'s defaults of the options a study may set, so that a study run
    with them spelled out and one run without are the same study."""
    skipped = _RESERVED_OPTIONS | {"verbose"}
    return {
        name: parameter.default
        for name, parameter in inspect.signature(train_rl).parameters.items()
        if parameter.default is not inspect.Parameter.empty and name not in skipped
    }


def _identity(
    algo: str,
    target: str,
    timesteps: int,
    seed: int,
    n_envs: int,
    score_points: int,
    entry: Mapping[str, Any],
    train_options: Mapping[str, Any],
) -> dict[str, Any]:
    """What makes two trials' scores comparable: a study is continued only with these
    (``entry``: the resolved task entry searched around)."""
    return {
        "algo": algo,
        "target": target,
        "timesteps": timesteps,
        "seed": seed,
        "n_envs": n_envs,
        "score_points": score_points,
        "hyperparams_sha256": hyperparams_digest(entry),
        "train_options": json.loads(json.dumps(json_ready(train_options), sort_keys=True)),
    }


def tune(
    algo: str,
    target: str,
    out_dir: Path | str,
    n_trials: int,
    timesteps: int,
    seed: int = 0,
    n_envs: int = 8,
    hyperparams_path: Path | str | None = None,
    score_points: int = 3,
    pruner: Any = None,
    progress: Callable[[int, int, float], None] | None = None,
    overrides: Mapping[str, Any] | None = None,
    **train_options: Any,
) -> TuningResult:
    """Run (or continue) the study in ``out_dir`` until ``n_trials`` trials have
    finished (complete or pruned), and write its table and best hyperparameters.

    Args:
        algo: ``"ppo"``, ``"sac"`` or ``"td3"``.
        target: the task tuned on (:data:`agents.rl.hyperparams.TASKS`).
        out_dir: the study folder (``study.db``, ``trials/``, reports); one study each.
        n_trials: finished trials wanted in all, the baseline trial included.
        timesteps: env steps per trial (PPO rounds up to whole rollouts).
        seed: seeds every trial's training and the TPE sampler (a continued study
            seeds its sampler with ``seed`` plus the trials already run, so it does
            not repeat them).
        n_envs: arms per trial (the search's ``n_steps`` and ``gradient_steps`` are
            per vector step, so they mean what they say at this ``n_envs`` only).
        hyperparams_path: the file searched around (its task entry is the baseline
            and fixes every key outside the space); default the shipped ``<algo>.yml``,
            or ``ppo_native8.yml`` for PPO at 8 arms. A new study copies it to
            ``out/searched.yml``; a continued one uses that copy by default, and
            refuses a file whose entry differs.
        score_points: learning-curve points averaged into a trial's score.
        pruner: an Optuna pruner (default: median, from half the budget on).
        progress: called with (finished trials, ``n_trials``, ETA in s) after each.
        overrides: hyperparameters fixed over the file's entry in every trial
            (``softarm tune --hyperparams KEY=VALUE``; part of the study's identity);
            the sampled values override them.
        **train_options: passed to :func:`agents.rl.training.train_rl` (``vector``,
            ``eval_freq``, ``env_kwargs``, ``n_eval_episodes``, ...).

    Returns:
        A :class:`TuningResult`.

    Raises:
        OptunaMissingError: Optuna is not installed.
        ValueError: a bad argument, or ``out_dir`` holds a study with other settings
            (algorithm, task, budget, seed, arms, hyperparameter entry or training
            options; the message lists both).
    """
    optuna = _import_optuna()
    options = _checked_options(
        algo, target, timesteps, n_envs, n_trials, score_points, train_options
    )
    out = Path(out_dir)
    source, entry = _searched_entry(out, algo, target, n_envs, hyperparams_path, overrides)
    shipped, env_kwargs = entry.hyperparams, {**entry.env_kwargs, **options["env_kwargs"]}
    check_her_start(algo, target, shipped, n_envs, env_kwargs)  # the baseline's
    identity = _identity(algo, target, timesteps, seed, n_envs, score_points, shipped, options)
    study = _open_study(optuna, out, identity, pruner)
    copy = _keep_searched_copy(study, out, source)
    report_info = {**identity, "searched_around": study.user_attrs.get("searched_around")}
    episode_steps = int(env_kwargs.get("max_episode_steps", MAX_EPISODE_STEPS))
    space = search_space(algo, target, n_envs, episode_steps)
    _queue_baseline(study, baseline_params(algo, shipped, target, space))
    trial = _Trial(
        algo, target, timesteps, seed, n_envs, out, score_points, space, dict(overrides or {}),
        train_options,
    )  # fmt: skip

    def write_reports() -> TuningResult:
        return _write_reports(study, out, algo, target, copy, report_info, overrides)

    try:
        return _run_trials(optuna, study, trial.objective, n_trials, write_reports, progress)
    finally:
        (out / LOCK_FILE).unlink(missing_ok=True)


def _keep_searched_copy(study: Any, out: Path, source: Path) -> Path:
    """``out/searched.yml``: the study keeps the file it searches around, so that later
    edits of the shipped file (the tuned entry, say) do not change its trials."""
    copy = out / SEARCHED_FILE
    if not copy.is_file():
        atomic_write_text(copy, source.read_text(encoding="utf-8"))
        study.set_user_attr("searched_around", source.name)
    return copy


def _checked_options(
    algo: str,
    target: str,
    timesteps: int,
    n_envs: int,
    n_trials: int,
    score_points: int,
    train_options: Mapping[str, Any],
) -> dict[str, Any]:
    """``train_rl``'s options of every trial (its defaults filled in), checked before
    the study records them as its identity: a typo must not leave a folder that the
    corrected call is refused."""
    from agents.rl.training import check_training_arguments, train_rl

    if not isinstance(n_trials, int) or isinstance(n_trials, bool) or n_trials < 1:
        raise ValueError(f"n_trials must be a positive integer, got {n_trials!r}")
    if score_points < 1:
        raise ValueError(f"score_points must be >= 1, got {score_points}")
    reserved = sorted(_RESERVED_OPTIONS & set(train_options))
    if reserved:
        raise ValueError(f"tune sets {reserved} itself; leave them out of the training options")
    options = {**_training_defaults(train_rl), **train_options}
    unknown = sorted(set(options) - set(inspect.signature(train_rl).parameters))
    if unknown:
        known = sorted(set(options) - set(unknown))
        raise ValueError(f"unknown training options {unknown}; train_rl takes {known}")
    check_training_arguments(
        algo, target, timesteps, n_envs, options["vector"], options["eval_freq"]
    )
    options["env_kwargs"] = dict(options.get("env_kwargs") or {})  # None is no kwargs
    return options


def _searched_entry(
    out: Path,
    algo: str,
    target: str,
    n_envs: int,
    hyperparams_path: Path | str | None,
    overrides: Mapping[str, Any] | None,
) -> tuple[Path, ResolvedHyperparams]:
    """The file searched around (a continued study's own copy by default) and its
    resolved task entry with ``overrides``: the baseline trial's hyperparameters."""
    copy = out / SEARCHED_FILE
    if hyperparams_path is None and copy.is_file():
        source = copy  # a continued study searches around its own copy of the file
    else:
        if hyperparams_path is None:
            native8 = algo == "ppo" and n_envs == 8
            hyperparams_path = "ppo_native8" if native8 else shipped_hyperparams_path(algo)
        source = resolve_hyperparams(hyperparams_path)
    try:
        entry = resolve_entry(target, source, overrides, algo)
    except ValueError as error:
        if source != copy:
            raise
        raise ValueError(
            f"{out}: holds a study that searches around its own {SEARCHED_FILE}, which does "
            f"not fit {algo} on {target} ({error}); another algorithm or task needs another "
            "folder"
        ) from error
    return source, entry


def _queue_baseline(study: Any, baseline: dict[str, Any]) -> None:
    """Queue the baseline trial in a new study, or again in one whose baseline was
    interrupted."""
    queued = ("COMPLETE", "PRUNED", "WAITING", "RUNNING")
    if not any(
        t.user_attrs.get("baseline") and t.state.name in queued
        for t in study.get_trials(deepcopy=False)
    ):
        study.enqueue_trial(
            baseline, user_attrs={"baseline": True, "searched_keys": sorted(baseline)}
        )


@dataclasses.dataclass(frozen=True)
class _Trial:
    """One trial's training run: the objective Optuna minimises."""

    algo: str
    target: str
    timesteps: int
    seed: int
    n_envs: int
    out: Path
    score_points: int
    space: Mapping[str, Distribution]
    overrides: dict[str, Any]
    train_options: Mapping[str, Any]

    def objective(self, trial: Any) -> float:
        """Train with the trial's values, report each evaluation (pruning), score it."""
        import optuna

        from agents.rl.training import train_rl

        # the baseline searches only the keys whose shipped value lies in the space: the
        # others keep the file's value rather than a sampled one
        keys = trial.user_attrs.get("searched_keys", sorted(self.space))
        params = {key: self.space[key].suggest(trial, key) for key in keys}
        run_dir = self.out / "trials" / f"trial_{trial.number}"
        start = time.perf_counter()

        def report(curve: list[dict[str, Any]]) -> None:
            trial.report(score_of(curve, self.score_points), int(curve[-1]["env_steps"]))
            if trial.should_prune():
                trial.set_user_attr("wall_clock_s", time.perf_counter() - start)
                trial.set_user_attr("env_steps", int(curve[-1]["env_steps"]))
                raise optuna.TrialPruned()

        train_rl(
            self.algo, self.target, self.timesteps, self.seed, self.n_envs, run_dir,
            hyperparams_path=self.out / SEARCHED_FILE,
            hyperparams=merge_hyperparams(self.overrides, hyperparams_of(self.algo, params)),
            on_evaluation=report,
            progress_bar=False,
            checkpoint_freq=10 * self.timesteps,  # none: a trial is never resumed
            **self.train_options,
        )  # fmt: skip
        (run_dir / REPLAY_BUFFER_FILE).unlink(missing_ok=True)
        run = read_run(run_dir)
        trial.set_user_attr("wall_clock_s", time.perf_counter() - start)
        trial.set_user_attr("env_steps", int(run["budget"]["env_steps"]))
        score = score_of(run["learning_curve"], self.score_points)
        if not math.isfinite(score):
            raise ValueError(f"{run_dir}: the learning curve gives no finite score ({score})")
        return score


def _run_trials(
    optuna: Any,
    study: Any,
    objective: Callable[[Any], float],
    n_trials: int,
    write_reports: Callable[[], TuningResult],
    progress: Callable[[int, int, float], None] | None,
) -> TuningResult:
    """One trial at a time until ``n_trials`` have finished, the reports rewritten after
    each; a trial stopped by Ctrl-C is queued again."""
    finished_states = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)

    def finished() -> list[Any]:
        return [t for t in study.get_trials(deepcopy=False) if t.state in finished_states]

    start = time.perf_counter()
    done_before = len(finished())
    result = None
    while len(finished()) < n_trials:
        failed = {t.number for t in study.get_trials(deepcopy=False) if _failed(t)}
        try:
            study.optimize(objective, n_trials=1, catch=())
        except KeyboardInterrupt:  # Optuna marks the trial failed: queue it again
            stopped = study.get_trials(deepcopy=False)
            _retry(study, [t for t in stopped if _failed(t) and t.number not in failed])
            raise
        result = write_reports()
        done = len(finished())
        if progress is not None:
            ran = max(done - done_before, 1)
            elapsed = time.perf_counter() - start
            progress(done, n_trials, elapsed / ran * max(n_trials - done, 0))
    # a study already at n_trials runs nothing: its reports are rewritten all the same
    return result or write_reports()


def _open_study(optuna: Any, out: Path, identity: Mapping[str, Any], pruner: Any) -> Any:
    """The folder's one study, created or continued (``ValueError`` if its settings
    differ from ``identity``), with heartbeats that retry a killed trial once."""
    from optuna.storages import RDBStorage, RetryHeartbeatStaleTrialCallback

    out.mkdir(parents=True, exist_ok=True)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    with warnings.catch_warnings():  # heartbeats are "experimental" in Optuna 5
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        storage = RDBStorage(
            f"sqlite:///{(out / STUDY_FILE).resolve()}",
            heartbeat_interval=HEARTBEAT_INTERVAL_S,
            grace_period=HEARTBEAT_GRACE_S,
            heartbeat_stale_trial_callback=RetryHeartbeatStaleTrialCallback(max_retry=1),
        )
    names = optuna.get_all_study_names(storage)
    if len(names) > 1:
        raise ValueError(f"{out / STUDY_FILE}: holds several studies {names}; expected one")
    name = names[0] if names else f"{identity['algo']}-{identity['target']}"
    study = optuna.create_study(
        study_name=name, storage=storage, load_if_exists=True, direction="minimize"
    )
    if names:
        theirs = {key: study.user_attrs.get(key) for key in identity}
        if theirs != dict(identity):
            differ = sorted(k for k in identity if theirs[k] != identity[k])
            raise ValueError(
                f"{out}: holds another study (differs in {differ}: {theirs}); this call is "
                f"{dict(identity)}. Continue it with its settings, or give this search "
                "another folder (or delete this one)"
            )
    else:
        for key, value in identity.items():
            study.set_user_attr(key, value)
    _claim_folder(out, study)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        optuna.storages.fail_stale_trials(study)  # killed trials: failed, queued again
    seed = int(identity["seed"]) + len(study.trials)
    study.sampler = optuna.samplers.TPESampler(seed=seed, n_startup_trials=TPE_STARTUP_TRIALS)
    study.pruner = pruner or optuna.pruners.MedianPruner(
        n_startup_trials=PRUNE_STARTUP_TRIALS, n_warmup_steps=int(identity["timesteps"]) // 2
    )
    return study


def _claim_folder(out: Path, study: Any) -> None:
    """Record this process in ``out/tune.lock``; ``ValueError`` if a live process on
    this host holds it. A lock left by a process that is gone makes its running trials
    orphans, failed and queued again at once (without waiting for their heartbeat to go
    stale, which covers a process on another host)."""
    lock, host = out / LOCK_FILE, socket.gethostname()
    if lock.is_file():
        try:
            holder = json.loads(lock.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            holder = {}
        pid = holder.get("pid")
        if holder.get("host") == host and isinstance(pid, int):
            # a lock naming this process was left by an earlier call that failed
            if pid != os.getpid() and _process_alive(pid):
                raise ValueError(
                    f"{out}: another softarm tune (pid {pid}) is running this study; wait "
                    f"for it, or stop it and run this again (if pid {pid} is no softarm "
                    f"tune, delete {lock})"
                )
            orphans = [t for t in study.get_trials(deepcopy=False) if t.state.name == "RUNNING"]
            _retry(study, orphans)
    write_json(lock, {"pid": os.getpid(), "host": host})


def _failed(trial: Any) -> bool:
    return bool(trial.state.name == "FAIL")


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def _retry(study: Any, trials: Sequence[Any]) -> None:
    """Mark ``trials`` failed and queue each again with its parameters (as Optuna's
    heartbeat retry does), keeping whether it is the baseline and which keys it searches."""
    from optuna.trial import TrialState

    for trial in trials:
        if trial.state == TrialState.RUNNING:
            study._storage.set_trial_state_values(trial._trial_id, state=TrialState.FAIL)
        kept = {k: v for k, v in trial.user_attrs.items() if k in ("baseline", "searched_keys")}
        study.enqueue_trial(trial.params, user_attrs={**kept, "retry_of": trial.number})


def _trial_record(trial: Any, algo: str) -> dict[str, Any]:
    complete = trial.state.name == "COMPLETE"
    last = max(trial.intermediate_values) if trial.intermediate_values else None
    return {
        "number": trial.number,
        "state": trial.state.name.lower(),
        "baseline": bool(trial.user_attrs.get("baseline", False)),
        "score_m": trial.value if complete else None,
        "last_reported_m": trial.intermediate_values[last] if last is not None else None,
        "env_steps": trial.user_attrs.get("env_steps", last or 0),
        "wall_clock_s": trial.user_attrs.get("wall_clock_s"),
        "params": dict(trial.params),
        "hyperparams": hyperparams_of(algo, trial.params),
    }


def _write_reports(
    study: Any,
    out: Path,
    algo: str,
    target: str,
    path: Path,
    identity: Mapping[str, Any],
    fixed: Mapping[str, Any] | None = None,
) -> TuningResult:
    trials = [_trial_record(t, algo) for t in study.get_trials(deepcopy=False)]
    complete = [t for t in trials if t["state"] == "complete" and t["score_m"] is not None]
    best = min(complete, key=lambda t: t["score_m"]) if complete else None
    write_json(
        out / TUNING_FILE,
        {**identity, "commit": git_commit(), "trials": trials, "best_trial": best},
        sort_keys=True,
    )
    atomic_write_text(out / TABLE_FILE, _table(trials, best, identity))
    _plot(out, trials, best, identity)
    best_path = None
    if best is not None:
        best_path = out / BEST_FILE
        overrides = merge_hyperparams(dict(fixed or {}), best["hyperparams"])
        entry = resolve_entry(target, path, overrides, algo)
        header = (
            f"# {algo.upper()} hyperparameters tuned on task {target} by `softarm tune` "
            f"(Optuna, {sum(t['state'] in ('complete', 'pruned') for t in trials)} finished "
            f"trials of {identity['timesteps']} env steps, seed "
            f"{identity['seed']}, {identity['n_envs']} arms).\n# Best: trial {best['number']}, "
            f"{100 * best['score_m']:.2f} cm (mean final error of the last "
            f"{identity['score_points']} evaluations). Searched around "
            f"{identity['searched_around']}. An RL Zoo file (softarm train --hyperparams "
            "best.yml; python -m rl_zoo3.train -conf best.yml).\n"
        )
        zoo = zoo_entry(
            entry.hyperparams,
            entry.n_timesteps or int(identity["timesteps"]),
            int(identity["n_envs"]),
            entry.env_kwargs,
        )
        body = yaml.safe_dump({task_env_id(target): zoo}, sort_keys=False)
        atomic_write_text(best_path, header + body)
    return TuningResult(out=out, trials=trials, best=best, best_hyperparams_path=best_path)


def _plot(
    out: Path,
    trials: list[dict[str, Any]],
    best: dict[str, Any] | None,
    identity: Mapping[str, Any],
) -> None:
    """``tuning.png``: every trial's learning curve, read from its run folder."""
    from agents.experiments.report import plot_tuning_curves

    curves = []
    for trial in trials:
        run_file = out / "trials" / f"trial_{trial['number']}" / "run.json"
        curve = read_run(run_file.parent)["learning_curve"] if run_file.is_file() else []
        is_best = best is not None and trial["number"] == best["number"]
        curves.append({**trial, "best": is_best, "learning_curve": curve})
    finished = sum(t["state"] in ("complete", "pruned") for t in trials)
    title = f"{identity['algo'].upper()} on {identity['target']}: {finished} finished trials"
    plot_tuning_curves(curves, title, out / FIGURE_FILE)


def _table(
    trials: list[dict[str, Any]], best: dict[str, Any] | None, identity: Mapping[str, Any]
) -> str:
    keys = sorted({key for t in trials for key in t["params"]})
    lines = [
        f"# Tuning {identity['algo'].upper()} on {identity['target']}",
        "",
        f"Optuna TPE (seed {identity['seed']}), {identity['timesteps']} env steps per trial, "
        f"{identity['n_envs']} arms; score: mean final tracking error of the last "
        f"{identity['score_points']} evaluations (cm; a pruned trial shows its running "
        f"score in brackets). The (shipped) row is the configuration of "
        f"{identity['searched_around']}; - marks a value left to that file. Every trial "
        f"trains with seed {identity['seed']}: the best is chosen on one training seed.",
        "",
    ]
    rows = []
    for t in trials:
        mark = " (shipped)" if t["baseline"] else ""
        mark += " **best**" if best is not None and t["number"] == best["number"] else ""
        score, last = t["score_m"], t["last_reported_m"]
        score_text = (
            f"{100 * score:.2f}"
            if score is not None
            else (f"({100 * last:.2f})" if last is not None else "-")
        )
        wall = f"{t['wall_clock_s']:.0f}" if t["wall_clock_s"] is not None else "-"
        values = [_format_param(t["params"].get(key)) for key in keys]
        rows.append([f"{t['number']}{mark}", t["state"], score_text, t["env_steps"], wall, *values])
    headers = ["trial", "state", "score (cm)", "env steps", "wall-clock (s)", *keys]
    align = ["left", "left", "right", "right", "right"] + ["left"] * len(keys)
    return "\n".join([*lines, markdown_table(headers, rows, align)]) + "\n"


def _format_param(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3g}"
    return str(value)

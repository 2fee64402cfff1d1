"""``tune``: a small Optuna search over one algorithm's hyperparameters on one task.

Each trial is a real training run (:func:`agents.rl.training.train_rl`) in
``out/trials/trial_<n>``, scored by the mean final tracking error (m) of its last
``score_points`` learning-curve points, the saved model's own evaluation included
(one deterministic evaluation is one sample of a noisy curve; a few smooth it).

- **The baseline in the same run.** Trial 0 is the shipped configuration (the values of
  the hyperparameter file that fall inside the search space), so the table compares
  the search with the first guess at the same budget, seed and machine load.
- **Sampler and pruner.** Optuna's TPE sampler, seeded; a median pruner that stops a
  trial whose running score (the same smoothed error) is worse than the median of the
  earlier trials at the same env step, from half the budget on.
- **Resumable.** The study lives in ``out/study.db`` (SQLite). A trial that stops
  sending heartbeats (its process was killed) is marked failed and retried once; call
  :func:`tune` again with the same ``out`` to continue, or start a second process on it
  to run trials in parallel.
- **Outputs** (rewritten atomically after each trial): ``tuning.json`` (every trial:
  params, state, score, wall-clock), ``tuning.md`` (the table) and ``best.yml``, an RL
  Zoo style hyperparameter file (the shipped ``default`` and the tuned task's entry)
  that ``softarm train --hyperparams out/best.yml`` takes.

A finished trial keeps ``run.json``, ``model.zip`` and ``vecnormalize.pkl``; its
checkpoints and replay buffer are removed (an off-policy buffer is tens of MB, and a
trial is never resumed: a killed trial is retried from the start).

Optuna is an optional extra: ``pip install 'soft-shape-envs[tune]'``.
"""

from __future__ import annotations

import dataclasses
import math
import shutil
import time
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import yaml

from agents.rl.hyperparams import (
    ALGORITHMS,
    TASKS,
    load_hyperparams,
    resolve_hyperparams,
)
from agents.rl.hyperparams import hyperparams_path as shipped_hyperparams_path
from agents.rl.run import REPLAY_BUFFER_FILE, read_run
from soft_shape_envs.provenance import atomic_write_text, git_commit, write_json

STUDY_FILE = "study.db"
TUNING_FILE = "tuning.json"
TABLE_FILE = "tuning.md"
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
class LogUniform:
    """A float in ``[low, high]``, sampled uniformly in its logarithm."""

    low: float
    high: float

    def suggest(self, trial: Any, name: str) -> Any:
        return trial.suggest_float(name, self.low, self.high, log=True)

    def contains(self, value: Any) -> bool:
        return isinstance(value, int | float) and self.low <= value <= self.high


@dataclasses.dataclass(frozen=True)
class Uniform:
    """A float in ``[low, high]``."""

    low: float
    high: float

    def suggest(self, trial: Any, name: str) -> Any:
        return trial.suggest_float(name, self.low, self.high)

    def contains(self, value: Any) -> bool:
        return isinstance(value, int | float) and self.low <= value <= self.high


Distribution = Choice | LogUniform | Uniform

NET_ARCHS = {"64-64": [64, 64], "256-256": [256, 256], "400-300": [400, 300]}
"""``policy_kwargs.net_arch`` labels of the search spaces -> hidden layer sizes."""

SEARCH_SPACES: dict[str, dict[str, Distribution]] = {
    "ppo": {
        "learning_rate": LogUniform(5e-5, 1e-3),
        "n_steps": Choice((128, 256, 512)),
        "batch_size": Choice((128, 256, 512)),
        "n_epochs": Choice((5, 10, 20)),
        "gamma": Choice((0.95, 0.98, 0.99, 0.995)),
        "gae_lambda": Choice((0.9, 0.95, 0.98)),
        "clip_range": Choice((0.1, 0.2, 0.3)),
        "policy_kwargs.log_std_init": Uniform(-2.0, 0.0),
        "policy_kwargs.net_arch": Choice(("64-64", "256-256")),
    },
    "sac": {
        "learning_rate": LogUniform(1e-4, 1e-3),
        "batch_size": Choice((128, 256, 512)),
        "gamma": Choice((0.95, 0.98, 0.99)),
        "tau": Choice((0.005, 0.01, 0.02)),
        "learning_starts": Choice((1000, 5000)),
        "gradient_steps": Choice((1, 2, 4)),
        "policy_kwargs.net_arch": Choice(("256-256", "400-300")),
    },
    "td3": {
        "learning_rate": LogUniform(1e-4, 1e-3),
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


def baseline_params(algo: str, hyperparams: Mapping[str, Any]) -> dict[str, Any]:
    """The search-space params of the configuration ``hyperparams`` (a resolved task
    entry), leaving out the keys whose value falls outside the space."""
    params: dict[str, Any] = {}
    for key, distribution in SEARCH_SPACES[algo].items():
        value: Any = hyperparams
        for part in key.split("."):
            value = value.get(part) if isinstance(value, Mapping) else None
        if key == "policy_kwargs.net_arch":
            layers = value.get("pi") if isinstance(value, Mapping) else value
            labels = [label for label, sizes in NET_ARCHS.items() if sizes == layers]
            value = labels[0] if labels else None
        if value is not None and distribution.contains(value):
            params[key] = value
    return params


def score_of(curve: list[Mapping[str, Any]], points: int) -> float:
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
    **train_options: Any,
) -> TuningResult:
    """Run (or continue) the study in ``out_dir`` until ``n_trials`` trials have
    finished (complete or pruned), and write its table and best hyperparameters.

    Args:
        algo: ``"ppo"``, ``"sac"`` or ``"td3"``.
        target: the task tuned on (:data:`agents.rl.hyperparams.TASKS`).
        out_dir: the study folder (``study.db``, ``trials/``, reports).
        n_trials: finished trials wanted in all, the baseline trial included.
        timesteps: env steps per trial.
        seed: seeds every trial's training and the TPE sampler.
        n_envs: arms per trial (the search's ``n_steps`` and ``gradient_steps`` are
            per vector step, so they mean what they say at this ``n_envs`` only).
        hyperparams_path: the file searched around (its task entry is the baseline
            and fixes every key outside the space); default the shipped ``<algo>.yml``,
            or ``ppo_native8.yml`` for PPO at 8 arms.
        score_points: learning-curve points averaged into a trial's score.
        pruner: an Optuna pruner (default: median, from half the budget on).
        progress: called with (finished trials, ``n_trials``, ETA in s) after each.
        **train_options: passed to :func:`agents.rl.training.train_rl` (``vector``,
            ``eval_freq``, ``env_kwargs``, ...).

    Returns:
        A :class:`TuningResult`.

    Raises:
        OptunaMissingError: Optuna is not installed.
        ValueError: a bad argument, or ``out_dir`` holds a study of another algorithm,
            task, budget or seed.
    """
    optuna = _import_optuna()
    from optuna.storages import RDBStorage, RetryHeartbeatStaleTrialCallback

    from agents.rl.training import train_rl

    if algo not in ALGORITHMS:
        raise ValueError(f"algo must be one of {ALGORITHMS}, got {algo!r}")
    if target not in TASKS:
        raise ValueError(f"target must be one of {TASKS}, got {target!r}")
    for name, value in (("n_trials", n_trials), ("timesteps", timesteps), ("n_envs", n_envs)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    if score_points < 1:
        raise ValueError(f"score_points must be >= 1, got {score_points}")
    if hyperparams_path is None:
        native8 = algo == "ppo" and n_envs == 8
        hyperparams_path = "ppo_native8" if native8 else shipped_hyperparams_path(algo)
    hyperparams_path = resolve_hyperparams(hyperparams_path)
    shipped = load_hyperparams(target, hyperparams_path, None, algo)

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    with warnings.catch_warnings():  # heartbeats are "experimental" in Optuna 5
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        storage = RDBStorage(
            f"sqlite:///{(out / STUDY_FILE).resolve()}",
            heartbeat_interval=60,
            grace_period=300,
            heartbeat_stale_trial_callback=RetryHeartbeatStaleTrialCallback(max_retry=1),
        )
    identity: dict[str, Any] = {
        "algo": algo,
        "target": target,
        "timesteps": timesteps,
        "seed": seed,
        "n_envs": n_envs,
        "score_points": score_points,
        "hyperparams_path": str(hyperparams_path),
    }
    study = optuna.create_study(
        study_name=f"{algo}-{target}",
        storage=storage,
        load_if_exists=True,
        direction="minimize",
        sampler=optuna.samplers.TPESampler(seed=seed, n_startup_trials=4),
        pruner=pruner
        or optuna.pruners.MedianPruner(n_startup_trials=3, n_warmup_steps=timesteps // 2),
    )
    if not study.user_attrs:
        for key, value in identity.items():
            study.set_user_attr(key, value)
        baseline = baseline_params(algo, shipped)
        study.enqueue_trial(
            baseline, user_attrs={"baseline": True, "searched_keys": sorted(baseline)}
        )
    elif {k: study.user_attrs.get(k) for k in identity} != identity:
        theirs = {k: study.user_attrs.get(k) for k in identity}
        raise ValueError(f"{out}: holds another study ({theirs}); this call is {identity}")

    space = SEARCH_SPACES[algo]

    def objective(trial: Any) -> float:
        # the baseline searches only the keys whose shipped value lies in the space: the
        # others keep the file's value rather than a sampled one
        keys = trial.user_attrs.get("searched_keys", sorted(space))
        params = {key: space[key].suggest(trial, key) for key in keys}
        run_dir = out / "trials" / f"trial_{trial.number}"
        start = time.perf_counter()

        def report(point: Mapping[str, Any]) -> None:
            curve = read_run(run_dir)["learning_curve"]
            trial.report(score_of(curve, score_points), int(point["env_steps"]))
            if trial.should_prune():
                trial.set_user_attr("wall_clock_s", time.perf_counter() - start)
                raise optuna.TrialPruned()

        train_rl(
            algo,
            target,
            timesteps,
            seed,
            n_envs,
            run_dir,
            hyperparams_path=hyperparams_path,
            hyperparams=hyperparams_of(algo, params),
            on_evaluation=report,
            progress_bar=False,
            checkpoint_freq=timesteps + 1,
            **train_options,
        )
        shutil.rmtree(run_dir / "checkpoints", ignore_errors=True)
        (run_dir / REPLAY_BUFFER_FILE).unlink(missing_ok=True)
        trial.set_user_attr("wall_clock_s", time.perf_counter() - start)
        return score_of(read_run(run_dir)["learning_curve"], score_points)

    finished_states = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)

    def finished() -> list[Any]:
        return [t for t in study.get_trials(deepcopy=False) if t.state in finished_states]

    start = time.perf_counter()
    done_before = len(finished())
    while len(finished()) < n_trials:
        study.optimize(objective, n_trials=1, catch=())
        _write_reports(study, out, algo, target, hyperparams_path, identity)
        done = len(finished())
        if progress is not None:
            ran = max(done - done_before, 1)
            elapsed = time.perf_counter() - start
            progress(done, n_trials, elapsed / ran * max(n_trials - done, 0))
    return _write_reports(study, out, algo, target, hyperparams_path, identity)


def _trial_record(trial: Any, algo: str) -> dict[str, Any]:
    return {
        "number": trial.number,
        "state": trial.state.name.lower(),
        "baseline": bool(trial.user_attrs.get("baseline", False)),
        "score_m": trial.value,
        "last_reported_m": (
            trial.intermediate_values[max(trial.intermediate_values)]
            if trial.intermediate_values
            else None
        ),
        "env_steps": max(trial.intermediate_values) if trial.intermediate_values else 0,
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
    best_path = None
    if best is not None:
        best_path = out / BEST_FILE
        document = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
        entry = load_hyperparams(target, path, best["hyperparams"], algo)
        default = document.get("default") or {}
        header = (
            f"# {algo.upper()} hyperparameters tuned on task {target} by `softarm tune` "
            f"(Optuna, {len(trials)} trials of {identity['timesteps']} env steps, seed "
            f"{identity['seed']}, {identity['n_envs']} arms).\n# Best: trial {best['number']}, "
            f"{100 * best['score_m']:.2f} cm (mean final error of the last "
            f"{identity['score_points']} evaluations). Searched around {path.name}.\n"
        )
        body = yaml.safe_dump({"default": default, target: entry}, sort_keys=False)
        atomic_write_text(best_path, header + body)
    return TuningResult(out=out, trials=trials, best=best, best_hyperparams_path=best_path)


def _table(
    trials: list[dict[str, Any]], best: dict[str, Any] | None, identity: Mapping[str, Any]
) -> str:
    keys = sorted({key for t in trials for key in t["params"]})
    lines = [
        f"# Tuning {identity['algo'].upper()} on {identity['target']}",
        "",
        f"Optuna TPE (seed {identity['seed']}), {identity['timesteps']} env steps per trial, "
        f"{identity['n_envs']} arms; score: mean final tracking error of the last "
        f"{identity['score_points']} evaluations (cm). Trial 0 is the shipped configuration "
        f"({Path(identity['hyperparams_path']).name}).",
        "",
        "| trial | state | score (cm) | env steps | wall-clock (s) | " + " | ".join(keys) + " |",
        "|---|---|---:|---:|---:|" + "---|" * len(keys),
    ]
    for t in trials:
        mark = " (shipped)" if t["baseline"] else ""
        mark += " **best**" if best is not None and t["number"] == best["number"] else ""
        score = t["score_m"] if t["score_m"] is not None else t["last_reported_m"]
        score_text = f"{100 * score:.2f}" if score is not None else "-"
        wall = f"{t['wall_clock_s']:.0f}" if t["wall_clock_s"] is not None else "-"
        values = [_format_param(t["params"].get(key)) for key in keys]
        lines.append(
            f"| {t['number']}{mark} | {t['state']} | {score_text} | {t['env_steps']} | "
            f"{wall} | " + " | ".join(values) + " |"
        )
    return "\n".join(lines) + "\n"


def _format_param(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3g}"
    return str(value)

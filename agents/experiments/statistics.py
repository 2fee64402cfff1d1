"""Leaderboard statistics: rows per (task, agent), and the board's interval estimates
(Agarwal et al., "Deep RL at the Edge of the Statistical Precipice", NeurIPS 2021).

The statistical unit is a run: an agent's score on a task is its final tracking error
[m], the mean over its evaluation episodes. An RL agent has one run per training seed,
a Koopman-MPC agent one per identification seed (a model fitted on data collected with
that seed, :mod:`agents.experiments.identification_seeds`), so a row's spread and CI
reflect what a new seed would give. An agent with a single run (zero, random, one
model file) uses its episodes as the units instead (with deterministic agents on fixed
targets those are identical and the CI collapses to the value).

The point estimates are rliable's (``rliable.metrics``): the interquartile mean (IQM,
the mean of the middle 50 %, ``int(n / 4)`` values cut at each end) and the
probability of improvement (Mann-Whitney U over ``n * m``, averaged over tasks). The
intervals are rliable's stratified percentile bootstrap: each task's runs are
resampled with replacement, independently of the other tasks' (and of the other
agent's, for a probability of improvement). ``rliable.library`` itself cannot be
imported with the pinned set (arch 7.2 fails on pandas 3; arch 8 and later dropped the
``random_state`` that rliable 1.2 passes, and its resampling draws from numpy's global
generator), so the same bootstrap runs on ``scipy.stats.bootstrap``
(independent samples, ``method="percentile"``), from a fixed seed
(:data:`BOOTSTRAP_SEED`): a board is reproducible.

rliable warns that 3-5 runs give wide intervals; :data:`FEW_RUNS` is the count below
which the report names a row as a small sample.

numpy, scipy and rliable's metrics: no torch, no simulator.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

from agents.evaluation import EpisodeRecord, summarise
from agents.registry import AGENT_FAMILIES, agent_family

SNAPSHOTS_PER_TRAJECTORY = 2000
"""Identification samples per trajectory of the paper's protocol (20 s at 100 Hz)."""

ROW_FIELDS = (
    "task",
    "agent",
    "runs",
    "episodes",
    "final_error_m",
    "final_error_m_std",
    "final_error_m_iqm",
    "final_error_m_ci_low",
    "final_error_m_ci_high",
    "success_rate",
    "success_rate_std",
    "success_rate_iqm",
    "success_rate_ci_low",
    "success_rate_ci_high",
    "error_at_0p5s_m",
    "time_to_1cm_s",
    "reached_1cm_fraction",
    "episode_return",
    "episode_return_std",
    "control_ms_median",
    "control_ms_p95",
    "diverged",
    "training_samples",
    "training_samples_kind",
    "training_wall_clock_s",
)
"""Columns of ``leaderboard.csv`` and keys of each row of ``leaderboard.json``."""

FloatArray = NDArray[np.float64]

IQM_PROPORTION = 0.25
"""The share cut from each end for the interquartile mean (rliable's IQM)."""

BOOTSTRAP_SEED = 0
"""Seed of every bootstrap of the board (``np.random.default_rng``)."""

CONFIDENCE = 0.95
"""Coverage of the board's intervals."""

FEW_RUNS = 5
"""Rows with fewer runs than this are named in the report as small samples (rliable:
3-5 runs already give wide intervals)."""

PROFILE_TAUS_M = tuple(float(t) for t in np.logspace(-5, 0, 51))
"""Thresholds of the performance profiles [m]: 10 um to 1 m, 10 per decade."""


Statistic = Callable[..., Any]
"""A vectorised statistic of strata: ``statistic(*samples, axis=-1)``, each sample of
shape ``(..., n_i)``; returns ``(...)`` or, for ``k`` values, ``(k, ...)``."""


def _rliable_metrics() -> Any:
    try:
        from rliable import metrics
    except ImportError as error:  # pragma: no cover - the [board] extra is missing
        raise ImportError(
            "the leaderboard's statistics need rliable: pip install 'soft-shape-envs[board]'"
        ) from error
    return metrics


def _strata(strata: Sequence[ArrayLike], what: str) -> list[FloatArray]:
    arrays = [np.asarray(s, dtype=np.float64).ravel() for s in strata]
    if not arrays or any(a.size == 0 for a in arrays):
        raise ValueError(f"{what} of no values (every stratum needs at least one)")
    return arrays


def interquartile_mean(values: ArrayLike) -> float:
    """rliable's IQM of ``values`` (``int(n / 4)`` dropped at each end; with fewer than
    4 values nothing is dropped: the mean)."""
    (array,) = _strata([values], "interquartile_mean")
    return float(_rliable_metrics().aggregate_iqm(array))


def iqm_statistic(*samples: FloatArray, axis: int = -1) -> Any:
    """The IQM of the strata pooled (runs x tasks): vectorised, for the bootstrap (equal
    to ``rliable.metrics.aggregate_iqm`` of the pooled values)."""
    pooled = np.concatenate(samples, axis=axis)
    return stats.trim_mean(pooled, IQM_PROPORTION, axis=axis)


def stratified_bootstrap_ci(
    strata: Sequence[ArrayLike],
    statistic: Statistic,
    n_resamples: int = 2000,
    confidence: float = CONFIDENCE,
    seed: int = BOOTSTRAP_SEED,
) -> tuple[FloatArray, FloatArray]:
    """Percentile interval of ``statistic(*strata)`` under a stratified bootstrap.

    Each stratum (one task's runs, or one agent's runs on one task) is resampled with
    replacement independently of the others (rliable's ``StratifiedBootstrap`` without
    task resampling, and ``StratifiedIndependentBootstrap``), ``n_resamples`` times by
    ``scipy.stats.bootstrap`` from ``np.random.default_rng(seed)``. A stratum of one
    value resamples to itself and is held fixed (scipy refuses it).

    Args:
        strata: the values of each stratum, ``(n_i,)``.
        statistic: see :data:`Statistic`.
        n_resamples: bootstrap resamples.
        confidence: coverage of the interval, in (0, 1).
        seed: seed of the resampling.

    Returns:
        ``(low, high)``, each of the statistic's shape (``()`` or ``(k,)``).

    Raises:
        ValueError: an empty stratum, or a confidence outside (0, 1).
    """
    arrays = _strata(strata, "stratified_bootstrap_ci")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    varying = [i for i, a in enumerate(arrays) if a.size > 1]
    if not varying:
        point = np.asarray(statistic(*arrays, axis=-1), dtype=np.float64)
        return point, point.copy()

    def resampled(*samples: FloatArray, axis: int = -1) -> Any:
        batch = samples[0].shape[:-1]
        full = [np.broadcast_to(a, (*batch, a.size)) for a in arrays]
        for index, sample in zip(varying, samples, strict=True):
            full[index] = sample
        return statistic(*full, axis=axis)

    result = stats.bootstrap(
        [arrays[i] for i in varying],
        resampled,
        n_resamples=n_resamples,
        confidence_level=confidence,
        method="percentile",
        vectorized=True,
        paired=False,
        rng=np.random.default_rng(seed),
    )
    interval = result.confidence_interval
    return np.asarray(interval.low, dtype=np.float64), np.asarray(interval.high, dtype=np.float64)


def iqm_with_ci(
    strata: Sequence[ArrayLike], n_resamples: int = 2000, seed: int = BOOTSTRAP_SEED
) -> tuple[float, float, float]:
    """IQM of the pooled strata (runs x tasks) and its stratified-bootstrap 95 % CI:
    ``(iqm, low, high)``. One stratum: one task's IQM over its runs."""
    arrays = _strata(strata, "iqm_with_ci")
    low, high = stratified_bootstrap_ci(arrays, iqm_statistic, n_resamples, seed=seed)
    return interquartile_mean(np.concatenate(arrays)), float(low), float(high)


def performance_profile(
    strata: Sequence[ArrayLike],
    taus: Sequence[float] = PROFILE_TAUS_M,
    n_resamples: int = 2000,
    seed: int = BOOTSTRAP_SEED,
) -> dict[str, list[float]]:
    """The fraction of runs (runs x tasks, pooled) whose final error is below each
    threshold, with stratified-bootstrap 95 % bands: rliable's score distribution for a
    score where lower is better.

    Args:
        strata: final errors [m] of each task's runs.
        taus: thresholds [m].

    Returns:
        ``{"fraction": [...], "ci_low": [...], "ci_high": [...]}``, one value per tau.
    """
    thresholds = np.asarray(taus, dtype=np.float64)

    def below(*samples: FloatArray, axis: int = -1) -> Any:
        pooled = np.concatenate(samples, axis=axis)
        shape = (thresholds.size, *([1] * pooled.ndim))
        return np.mean(pooled[None] < thresholds.reshape(shape), axis=-1)

    arrays = _strata(strata, "performance_profile")
    low, high = stratified_bootstrap_ci(arrays, below, n_resamples, seed=seed)
    return {
        "fraction": [float(v) for v in below(*arrays)],
        "ci_low": [float(v) for v in np.atleast_1d(low)],
        "ci_high": [float(v) for v in np.atleast_1d(high)],
    }


def _lower_is_better(*samples: FloatArray, axis: int = -1) -> Any:
    """P(X's error < Y's error) averaged over tasks, samples ``x_1, y_1, x_2, y_2, ...``:
    the Mann-Whitney U over ``n * m`` (ties count a half), vectorised for the bootstrap
    (equal to ``rliable.metrics.probability_of_improvement`` of the negated errors)."""
    per_task = []
    for x, y in zip(samples[0::2], samples[1::2], strict=True):
        lower = x[..., :, None] < y[..., None, :]
        tied = x[..., :, None] == y[..., None, :]
        per_task.append(np.mean(lower + 0.5 * tied, axis=(-2, -1)))
    return np.mean(per_task, axis=0)


def probability_of_improvement(
    x_errors: Sequence[ArrayLike],
    y_errors: Sequence[ArrayLike],
    n_resamples: int = 2000,
    seed: int = BOOTSTRAP_SEED,
) -> tuple[float, float, float]:
    """rliable's probability of improvement of X over Y for errors (lower is better):
    the probability that a run of X ends closer than a run of Y, per task, averaged over
    tasks, with a stratified-bootstrap 95 % CI (each agent's runs on each task resampled
    independently).

    Args:
        x_errors: X's final errors [m], one sequence per task.
        y_errors: Y's final errors on the same tasks, in the same order.

    Returns:
        ``(probability, low, high)``; 1.0 when every run of X beats every run of Y,
        0.5 for equal scores.
    """
    xs = _strata(x_errors, "probability_of_improvement")
    ys = _strata(y_errors, "probability_of_improvement")
    if len(xs) != len(ys):
        raise ValueError(f"X has {len(xs)} tasks, Y {len(ys)}: compare them on the same tasks")
    metrics = _rliable_metrics()
    pairs = list(zip(xs, ys, strict=True))
    point = np.mean(
        [metrics.probability_of_improvement(-x[:, None], -y[:, None]) for x, y in pairs]
    )
    strata = [a for pair in pairs for a in pair]
    low, high = stratified_bootstrap_ci(strata, _lower_is_better, n_resamples, seed=seed)
    return float(point), float(low), float(high)


@dataclass
class AgentRun:
    """One agent (one training run) evaluated on one task."""

    agent: str
    task: str
    run: str
    records: list[EpisodeRecord]
    source: str | None = None
    training_samples: int | None = None
    training_samples_kind: str | None = None
    training_wall_clock_s: float | None = None
    learning_curve: list[dict[str, Any]] = field(default_factory=list)
    hyperparams: dict[str, Any] | None = None
    """An RL run's resolved hyperparameters (``run.json``'s ``config.hyperparams``)."""
    hyperparams_file: str | None = None
    """The name of the file they were read from."""
    n_envs: int | None = None
    """An RL run's number of training arms (``run.json``'s ``config.n_envs``)."""
    seeds: list[int] = field(default_factory=list)
    """The seeds that made this run (its training, identification or action seeds)."""
    seed_kind: str | None = None
    """Their kind: ``"training"``, ``"identification"``, ``"action"`` or None."""

    @property
    def final_error_m(self) -> float:
        return float(np.mean([r.final_error_m for r in self.records]))

    def to_dict(self) -> dict[str, Any]:
        summary = summarise(self.records)
        return {
            "agent": self.agent,
            "task": self.task,
            "run": self.run,
            "source": self.source,
            "training_samples": self.training_samples,
            "training_samples_kind": self.training_samples_kind,
            "training_wall_clock_s": self.training_wall_clock_s,
            "summary": summary,
            "learning_curve": self.learning_curve,
            "hyperparams": self.hyperparams,
            "hyperparams_file": self.hyperparams_file,
            "n_envs": self.n_envs,
            "seeds": self.seeds,
            "seed_kind": self.seed_kind,
            "episodes": [
                {k: v for k, v in r.to_dict().items() if k != "errors_m"} for r in self.records
            ],
        }


def koopman_training_samples(metadata: Mapping[str, Any]) -> int | None:
    """Identification samples behind a Koopman model, from its metadata.

    ``dataset.samples`` if recorded; else ``n_train`` trajectories times the snapshots
    per trajectory (``protocol.duration_s / 0.01 s`` if recorded, else 2000, the
    paper's 20 s at 100 Hz); ``None`` if the metadata holds neither.
    """
    dataset = metadata.get("dataset") or {}
    if dataset.get("samples") is not None:
        return int(dataset["samples"])
    protocol = dataset.get("protocol") or {}
    n_train = dataset.get("n_train", protocol.get("n_train", metadata.get("n_trajectories")))
    if n_train is None:
        return None
    per_trajectory = SNAPSHOTS_PER_TRAJECTORY
    duration_s = protocol.get("duration_s")
    period_s = (dataset.get("rod_config") or {}).get("control_period_s", 0.01)
    if duration_s is not None and period_s:
        per_trajectory = round(float(duration_s) / float(period_s))
    return int(n_train) * per_trajectory


def aggregate(
    runs: Sequence[AgentRun], n_bootstrap: int = 2000, seed: int = BOOTSTRAP_SEED
) -> dict[str, Any]:
    """The leaderboard row of one (task, agent) from its runs (see the module docstring):
    the IQM and its CI over the runs (one task's stratum), or over the episodes of a
    single run."""
    if not runs:
        raise ValueError("no runs to aggregate")
    pooled = [record for run in runs for record in run.records]
    summary = summarise(pooled)
    if len(runs) > 1:
        errors = np.array([run.final_error_m for run in runs])
        successes = np.array([np.mean([r.success for r in run.records]) for run in runs])
        returns = np.array([np.mean([r.episode_return for r in run.records]) for run in runs])
    else:
        errors = np.array([r.final_error_m for r in pooled])
        successes = np.array([float(r.success) for r in pooled])
        returns = np.array([r.episode_return for r in pooled])
    row: dict[str, Any] = {
        "task": runs[0].task,
        "agent": runs[0].agent,
        "runs": len(runs),
        "episodes": len(pooled),
    }
    for name, values in (("final_error_m", errors), ("success_rate", successes)):
        iqm, low, high = iqm_with_ci([values], n_bootstrap, seed=seed)
        row[name] = float(values.mean())
        row[f"{name}_std"] = float(values.std())
        row[f"{name}_iqm"] = iqm
        row[f"{name}_ci_low"] = low
        row[f"{name}_ci_high"] = high
    row["episode_return"] = float(returns.mean())
    row["episode_return_std"] = float(returns.std())
    for name in (
        "error_at_0p5s_m",
        "time_to_1cm_s",
        "reached_1cm_fraction",
        "control_ms_median",
        "control_ms_p95",
        "diverged",
    ):
        row[name] = summary[name]
    samples = [run.training_samples for run in runs if run.training_samples is not None]
    walls = [run.training_wall_clock_s for run in runs if run.training_wall_clock_s is not None]
    row["training_samples"] = int(np.mean(samples)) if samples else None
    row["training_samples_kind"] = runs[0].training_samples_kind
    row["training_wall_clock_s"] = float(np.mean(walls)) if walls else None
    return row


def run_scores(runs: Sequence[AgentRun]) -> dict[str, dict[str, list[float]]]:
    """``{agent: {task: final error [m] of each run}}``, in the order of ``runs``."""
    scores: dict[str, dict[str, list[float]]] = {}
    for run in runs:
        scores.setdefault(run.agent, {}).setdefault(run.task, []).append(run.final_error_m)
    return scores


def board_statistics(
    runs: Sequence[AgentRun],
    rows: Sequence[Mapping[str, Any]],
    n_bootstrap: int = 2000,
    seed: int = BOOTSTRAP_SEED,
    taus: Sequence[float] = PROFILE_TAUS_M,
) -> dict[str, Any]:
    """The board's interval estimates over runs x tasks (``leaderboard.json``'s
    ``statistics``): each agent's IQM final error over its tasks, its performance
    profile, the probability of improvement between the families' best rows, and the
    rows with fewer than :data:`FEW_RUNS` runs.

    Args:
        runs: every evaluated run; a run's score is its final error [m].
        rows: the board's rows (:func:`aggregate`): they pick each family's best
            agent per task (lowest IQM).
        n_bootstrap: resamples of every interval.
        seed: seed of every bootstrap.
        taus: thresholds of the performance profiles [m].
    """
    scores = run_scores(runs)
    # the rows' family (the registry's, agents.registry.agent_family), else the registry's
    families = {agent: agent_family(agent) for agent in scores}
    families.update({row["agent"]: row["family"] for row in rows if row.get("family")})
    aggregates = []
    for agent, by_task in scores.items():
        iqm, low, high = iqm_with_ci(list(by_task.values()), n_bootstrap, seed)
        aggregates.append(
            {
                "agent": agent,
                "family": families[agent],
                "tasks": list(by_task),
                "runs_per_task": {task: len(v) for task, v in by_task.items()},
                "final_error_m_iqm": iqm,
                "final_error_m_ci_low": low,
                "final_error_m_ci_high": high,
            }
        )
    profiles = {
        agent: performance_profile(list(by_task.values()), taus, n_bootstrap, seed)
        for agent, by_task in scores.items()
    }
    return {
        "method": {
            "library": "rliable metrics (IQM, probability of improvement); stratified "
            "percentile bootstrap on scipy.stats.bootstrap",
            "unit": "run (final error [m], mean over its evaluation episodes)",
            "confidence": CONFIDENCE,
            "n_bootstrap": n_bootstrap,
            "seed": seed,
            "few_runs": FEW_RUNS,
        },
        "aggregate": aggregates,
        "performance_profiles": {"tau_m": [float(t) for t in taus], "agents": profiles},
        "probability_of_improvement": _improvements(
            scores, families, rows, aggregates, n_bootstrap, seed
        ),
        "small_samples": [
            {"task": row["task"], "agent": row["agent"], "runs": row["runs"]}
            for row in rows
            if row["runs"] < FEW_RUNS
        ],
    }


def _family_bests(
    candidates: Sequence[tuple[str, float]], families: Mapping[str, str]
) -> list[str]:
    """The agent of lowest error in each family, in the order of
    :data:`agents.registry.AGENT_FAMILIES`."""
    best: dict[str, tuple[float, str]] = {}
    for agent, error in candidates:
        name = families[agent]
        if name not in best or error < best[name][0]:
            best[name] = (error, agent)
    return [best[name][1] for name in AGENT_FAMILIES if name in best]


def _improvements(
    scores: Mapping[str, Mapping[str, Sequence[float]]],
    families: Mapping[str, str],
    rows: Sequence[Mapping[str, Any]],
    aggregates: Sequence[Mapping[str, Any]],
    n_bootstrap: int,
    seed: int,
) -> list[dict[str, Any]]:
    """The probability of improvement between each pair of family-best agents, per task
    (best by the row's IQM) and, on a board of several tasks, over all of them (best by
    the aggregate IQM; the pair compared on the tasks both have)."""
    tasks = list(dict.fromkeys(row["task"] for row in rows))
    groups: list[tuple[str, list[str], list[str]]] = [
        (
            task,
            [task],
            _family_bests(
                [(r["agent"], r["final_error_m_iqm"]) for r in rows if r["task"] == task],
                families,
            ),
        )
        for task in tasks
    ]
    if len(tasks) > 1:  # over one task, "all" would repeat it
        overall = [(a["agent"], a["final_error_m_iqm"]) for a in aggregates]
        groups.append(("all", tasks, _family_bests(overall, families)))
    entries = []
    for label, group_tasks, bests in groups:
        for i, x in enumerate(bests):
            for y in bests[i + 1 :]:
                common = [t for t in group_tasks if t in scores[x] and t in scores[y]]
                if not common:
                    continue
                p, low, high = probability_of_improvement(
                    [scores[x][t] for t in common],
                    [scores[y][t] for t in common],
                    n_bootstrap,
                    seed,
                )
                entries.append(
                    {
                        "task": label,
                        "tasks": common,
                        "x_agent": x,
                        "x_family": families[x],
                        "x_runs": sum(len(scores[x][t]) for t in common),
                        "y_agent": y,
                        "y_family": families[y],
                        "y_runs": sum(len(scores[y][t]) for t in common),
                        "probability": p,
                        "ci_low": low,
                        "ci_high": high,
                    }
                )
    return entries


def equal_sample_comparison(runs: Sequence[AgentRun]) -> list[dict[str, Any]]:
    """Each RL algorithm at each Koopman-MPC's sample count, per task, from its
    learning curves.

    For every (task, Koopman agent, RL algorithm) the RL runs' evaluation at the
    learning-curve point nearest to the Koopman model's identification samples (the
    same deterministic task, evaluated during training), pooled over training seeds.
    """
    comparison = []
    tasks = list(dict.fromkeys(run.task for run in runs))
    for task in tasks:
        learners = [r for r in runs if r.task == task and r.learning_curve]
        koopman = [r for r in runs if r.task == task and r.agent.startswith("koopman")]
        for model_run in koopman:
            samples = model_run.training_samples
            if samples is None:
                continue
            for algo in dict.fromkeys(r.agent for r in learners):
                points = [
                    min(
                        run.learning_curve,
                        key=lambda p: (abs(p["env_steps"] - samples), p["env_steps"]),
                    )
                    for run in learners
                    if run.agent == algo
                ]
                errors = np.array([p["final_error_m"] for p in points])
                comparison.append(
                    {
                        "task": task,
                        "koopman_agent": model_run.agent,
                        "samples": samples,
                        "koopman_final_error_m": model_run.final_error_m,
                        "rl_agent": algo,
                        "rl_env_steps": sorted({int(p["env_steps"]) for p in points}),
                        "rl_final_error_m": float(errors.mean()),
                        "rl_final_error_m_std": float(errors.std()),
                        "rl_final_error_m_iqm": interquartile_mean(errors),
                        "rl_runs": len(points),
                    }
                )
    return comparison


PLATEAU_WINDOWS = ((0.7, 0.8), (0.9, 1.0))
"""The two stretches of a run's budget whose evaluations :func:`learning_curve_plateau`
compares, as fractions of its last learning-curve point: 70-80 % and the last tenth."""

STILL_IMPROVING_RATIO = 0.9
"""A run is still improving when its last tenth's median error is below this fraction
of its 70-80 % median (more than 10 % lower)."""


def learning_curve_plateau(runs: Sequence[AgentRun]) -> list[dict[str, Any]]:
    """Has each RL algorithm's learning curve flattened by the end of its budget?

    Per (task, RL algorithm): each run's median evaluation error over 70-80 % of its
    budget and over the last 10 % (:data:`PLATEAU_WINDOWS`), their medians over the
    training seeds, the range of the per-seed changes, and how many seeds are still
    improving (:data:`STILL_IMPROVING_RATIO`). A run with no evaluation in either
    stretch is left out; a task whose runs all are has no entry.
    """
    (early_lo, early_hi), (late_lo, late_hi) = PLATEAU_WINDOWS
    entries = []
    for task in dict.fromkeys(run.task for run in runs):
        learners = [r for r in runs if r.task == task and r.learning_curve]
        for algo in dict.fromkeys(r.agent for r in learners):
            earlier, late, budgets = [], [], []
            for run in (r for r in learners if r.agent == algo):
                steps = np.array([p["env_steps"] for p in run.learning_curve], dtype=float)
                errors = np.array([p["final_error_m"] for p in run.learning_curve])
                budget = steps.max()
                before = errors[(steps > early_lo * budget) & (steps <= early_hi * budget)]
                end = errors[(steps > late_lo * budget) & (steps <= late_hi * budget)]
                if before.size and end.size:
                    earlier.append(float(np.median(before)))
                    late.append(float(np.median(end)))
                    budgets.append(int(budget))
            if not budgets:
                continue
            change = np.subtract(late, earlier)
            entries.append(
                {
                    "task": task,
                    "rl_agent": algo,
                    "runs": len(budgets),
                    "env_steps": sorted(set(budgets)),
                    "earlier_median_m": float(np.median(earlier)),
                    "late_median_m": float(np.median(late)),
                    "change_m_min": float(change.min()),
                    "change_m_max": float(change.max()),
                    "still_improving": int(
                        np.sum(np.less(late, STILL_IMPROVING_RATIO * np.asarray(earlier)))
                    ),
                }
            )
    return entries

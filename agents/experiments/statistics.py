"""Leaderboard statistics: IQM, bootstrap CIs, one row per (task, agent), sample counts.

The statistical unit is a run: an agent's score on a task is the mean over its
evaluation episodes, and an RL agent has one run per training seed, so its spread and CI
reflect training-seed variability. An agent with a single run (Koopman-MPC, zero,
random) uses its episodes as the units instead (with deterministic agents on fixed
targets those are identical and the CI collapses to the value). IQM: the mean of the
middle 50 % (Agarwal et al., "Deep RL at the Edge of the Statistical Precipice",
NeurIPS 2021; ``scipy.stats.trim_mean`` with proportion 0.25), with a
percentile-bootstrap 95 % CI.

numpy and scipy: no torch, no simulator.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import trim_mean

from agents.evaluation import EpisodeRecord, summarise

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


def _trimmed_rows(samples: FloatArray) -> FloatArray:
    """IQM of each row of ``samples`` ``(n_rows, n)``: ``scipy.stats.trim_mean`` with a
    proportion of 0.25 (``int(n / 4)`` values dropped at each end)."""
    return np.asarray(trim_mean(samples, IQM_PROPORTION, axis=1), dtype=np.float64)


def interquartile_mean(values: ArrayLike) -> float:
    """Mean of the middle 50 % of ``values`` (``int(n / 4)`` dropped at each end).

    With fewer than 4 values nothing is dropped: the IQM is the mean.
    """
    array = np.asarray(values, dtype=np.float64).ravel()
    if array.size == 0:
        raise ValueError("interquartile_mean of no values")
    return float(_trimmed_rows(array[None, :])[0])


def bootstrap_ci(
    values: ArrayLike,
    statistic: Literal["iqm", "mean"] = "iqm",
    n_resamples: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile-bootstrap confidence interval of the IQM (or mean) of ``values``.

    Resamples ``values`` with replacement ``n_resamples`` times from
    ``np.random.default_rng(seed)``; returns the ``(1 - confidence) / 2`` and
    ``(1 + confidence) / 2`` quantiles of the statistic. One value gives ``(v, v)``.
    """
    array = np.asarray(values, dtype=np.float64).ravel()
    if array.size == 0:
        raise ValueError("bootstrap_ci of no values")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if statistic not in ("iqm", "mean"):
        raise ValueError(f"statistic must be 'iqm' or 'mean', got {statistic!r}")
    rng = np.random.default_rng(seed)
    samples = array[rng.integers(0, array.size, size=(n_resamples, array.size))]
    stats = _trimmed_rows(samples) if statistic == "iqm" else samples.mean(axis=1)
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(stats, [alpha, 1.0 - alpha])
    return float(low), float(high)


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


def aggregate(runs: Sequence[AgentRun], n_bootstrap: int = 2000, seed: int = 0) -> dict[str, Any]:
    """The leaderboard row of one (task, agent) from its runs (see the module docstring)."""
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
        low, high = bootstrap_ci(values, "iqm", n_bootstrap, seed=seed)
        row[name] = float(values.mean())
        row[f"{name}_std"] = float(values.std())
        row[f"{name}_iqm"] = interquartile_mean(values)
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

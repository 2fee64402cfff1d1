"""One evaluator for every predictor (anything with SB3's ``predict``).

``evaluate`` runs a predictor on an env over fixed seeds and returns one record per
episode; ``summarise`` aggregates records. The names of the figures are shared by
``softarm evaluate``, the leaderboard and the docs.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from agents.base import Predictor

SETTLE_THRESHOLD_M = 0.01
"""[m]: ``time_to_1cm_s`` is the first time after which the error stays below this."""
EARLY_ERROR_TIME_S = 0.5
"""[s]: ``error_at_0p5s_m`` is the error this long after reset."""


class ConstantAgent:
    """Baseline predictor that always returns one action (e.g. zero: the arm stays put)."""

    def __init__(self, action: np.ndarray) -> None:
        self.action = np.asarray(action, dtype=np.float32)

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, Any]:
        """The fixed action, one row per observation in a batch (SB3's ``predict``)."""
        batch = np.asarray(observation["observation"]).shape[:-1]
        return np.broadcast_to(self.action, (*batch, self.action.size)).copy(), state


class RandomActionAgent:
    """Baseline: actions uniform in [-1, 1]^10 from ``np.random.default_rng(seed)``."""

    def __init__(self, seed: int, action_dim: int = 10) -> None:
        self.rng = np.random.default_rng(seed)
        self.action_dim = action_dim

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, Any]:
        """A uniform random action in [-1, 1], one row per observation in a batch."""
        batch = np.asarray(observation["observation"]).shape[:-1]
        action = self.rng.uniform(-1.0, 1.0, size=(*batch, self.action_dim))
        return action.astype(np.float32), state


@dataclass(frozen=True)
class EpisodeRecord:
    """Figures of one evaluation episode.

    Attributes:
        seed: the episode's reset seed.
        final_error_m: mean Euclidean error over the tracked points at the end [m].
        final_point_errors_m: (n_tracked,) Euclidean error per tracked point [m].
        final_point_abs_xyz_m: (n_tracked, 3) |error| in x, y, z per point [m] (Fig. 5).
        error_at_0p5s_m: mean tracked-point error after 0.5 s [m].
        time_to_1cm_s: first time after which the error stays below 1 cm [s]; None if
            it never does.
        success: ``is_success`` at the end.
        episode_return: sum of rewards.
        steps: env steps taken.
        diverged: the episode ended in a numerical blow-up.
        control_ms_median: median wall time of one ``predict`` call [ms].
        control_ms_p95: 95th percentile of it [ms].
        errors_m: (steps + 1,) the error after reset and after every step [m].
        final_achieved_m: (n_tracked, 3) tracked points at the end [m].
        desired_m: (n_tracked, 3) the target [m].
    """

    seed: int
    final_error_m: float
    final_point_errors_m: list[float]
    final_point_abs_xyz_m: list[list[float]]
    error_at_0p5s_m: float
    time_to_1cm_s: float | None
    success: bool
    episode_return: float
    steps: int
    diverged: bool
    control_ms_median: float
    control_ms_p95: float
    errors_m: list[float]
    final_achieved_m: list[list[float]]
    desired_m: list[list[float]]

    def to_dict(self) -> dict[str, Any]:
        """The record as plain JSON-ready values."""
        return asdict(self)


def time_to_threshold(errors_m: Sequence[float], dt_s: float, threshold_m: float) -> float | None:
    """First time after which ``errors_m`` (sampled every ``dt_s``) stays below threshold."""
    errors = np.asarray(errors_m)
    above = np.flatnonzero(errors >= threshold_m)
    if len(above) == 0:
        return 0.0
    last = int(above[-1])
    return None if last == len(errors) - 1 else (last + 1) * dt_s


def tell_task(predictor: Predictor, env: gym.Env[Any, Any]) -> None:
    """Tell ``predictor`` the task ``env`` runs, if it wants to know: its
    ``set_task(tracked_points)`` gets the env's declared ``tracked_points`` (the
    tracking-point indices its goals hold). SB3 policies have no ``set_task``: their
    observation space already fixes the goal."""
    set_task = getattr(predictor, "set_task", None)
    if callable(set_task):
        set_task(tuple(env.unwrapped.tracked_points))  # type: ignore[attr-defined]


def run_episode(
    predictor: Predictor, env: gym.Env[Any, Any], seed: int, max_steps: int | None = None
) -> EpisodeRecord:
    """One episode from ``env.reset(seed=seed)`` until termination or truncation
    (the predictor is told the env's task first: :func:`tell_task`)."""
    tell_task(predictor, env)
    obs, info = env.reset(seed=seed)
    dt_s = float(env.unwrapped.rod_config.control_period_s)  # type: ignore[attr-defined]
    errors = [info["tracking_error_m"]]
    control_s: list[float] = []
    total_reward = 0.0
    steps = 0
    episode_start = np.array([True])
    terminated = truncated = False
    while not (terminated or truncated):
        start = time.perf_counter()
        action, _ = predictor.predict(obs, episode_start=episode_start, deterministic=True)
        control_s.append(time.perf_counter() - start)
        episode_start = np.array([False])
        obs, reward, terminated, truncated, info = env.step(action)
        total_reward += float(reward)
        errors.append(info["tracking_error_m"])
        steps += 1
        if max_steps is not None and steps >= max_steps:
            break
    achieved = np.asarray(obs["achieved_goal"], np.float64).reshape(-1, 3)
    desired = np.asarray(obs["desired_goal"], np.float64).reshape(-1, 3)
    index_0p5 = min(round(EARLY_ERROR_TIME_S / dt_s), len(errors) - 1)
    control_ms = np.array(control_s) * 1e3
    return EpisodeRecord(
        seed=seed,
        final_error_m=float(errors[-1]),
        final_point_errors_m=np.linalg.norm(achieved - desired, axis=1).tolist(),
        final_point_abs_xyz_m=np.abs(achieved - desired).tolist(),
        error_at_0p5s_m=float(errors[index_0p5]),
        time_to_1cm_s=time_to_threshold(errors, dt_s, SETTLE_THRESHOLD_M),
        success=bool(info["is_success"]),
        episode_return=total_reward,
        steps=steps,
        diverged=bool(info["diverged"]),
        control_ms_median=float(np.median(control_ms)) if steps else 0.0,
        control_ms_p95=float(np.percentile(control_ms, 95)) if steps else 0.0,
        errors_m=[float(e) for e in errors],
        final_achieved_m=achieved.tolist(),
        desired_m=desired.tolist(),
    )


def evaluate(
    predictor: Predictor,
    env: gym.Env[Any, Any],
    seeds: Sequence[int],
    max_steps: int | None = None,
) -> list[EpisodeRecord]:
    """Run ``predictor`` for one episode per seed; returns the per-episode records."""
    return [run_episode(predictor, env, seed, max_steps) for seed in seeds]


def summarise(records: Sequence[EpisodeRecord]) -> dict[str, Any]:
    """Mean and std over episodes of the scalar figures (``time_to_1cm_s``: of those
    that reached 1 cm, plus the fraction that did)."""
    if not records:
        raise ValueError("no episode records to summarise")
    summary: dict[str, Any] = {"episodes": len(records)}
    for name in (
        "final_error_m",
        "error_at_0p5s_m",
        "episode_return",
        "control_ms_median",
        "control_ms_p95",
    ):
        values = np.array([getattr(r, name) for r in records], dtype=np.float64)
        summary[name] = float(values.mean())
        summary[f"{name}_std"] = float(values.std())
    reached = [r.time_to_1cm_s for r in records if r.time_to_1cm_s is not None]
    summary["time_to_1cm_s"] = float(np.mean(reached)) if reached else None
    summary["reached_1cm_fraction"] = len(reached) / len(records)
    summary["success_rate"] = float(np.mean([r.success for r in records]))
    summary["diverged"] = int(sum(r.diverged for r in records))
    summary["final_point_errors_m"] = np.mean(
        [r.final_point_errors_m for r in records], axis=0
    ).tolist()
    summary["final_point_rmse_xyz_m"] = np.sqrt(
        np.mean(np.square([r.final_point_abs_xyz_m for r in records]), axis=0)
    ).tolist()
    return summary

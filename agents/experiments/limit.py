"""The physical limit of a task: how fast any admissible actuation can reach its target.

A controller's time to the target means little without the fastest time the arm
allows. This module bounds it from above by direct shooting through the real physics
(the env's PyElastica rod, not a model):

- **Admissible actuation** is the env's action space: one action in ``[-1, 1]^10`` per
  control step (times the env's ``max_torque_density``).
- **The search space** is a piecewise-linear time-spline of the 10 controls through
  knots at fixed times ``knot_times_s`` (denser early, where reaching happens); after the
  last knot the action stays at its last value. A candidate is the ``(n_knots, 10)``
  knot values, so every candidate is admissible by construction.
- **Or offsets from a start trajectory** (``offsets=True``): the spline is added to a
  given action sequence (an agent's exact closed-loop actions, :func:`agent_actions`)
  and the sum clipped to the box. CMA-ES then starts *at* that trajectory (zero
  offsets), not at its least-squares fit to the knots, which matters where the fit
  loses what the trajectory does: a fitted MPC start misses the 2 s tip hold that the
  MPC's own actions keep.
- **The optimiser** is CMA-ES (the ``cma`` package) with the box as its bounds. Every
  generation's candidates run as one block of the native vector env
  (``gym.make_vec(..., vectorization_mode="vector_entry_point")``), one rod each.
- **The objectives**, on the env's ``tracking_error_m`` e(t) (mean distance of the
  tracked points to the target [m]) and a threshold (1 cm):

  - *reach*: the first time ``e(t) < threshold``;
  - *hold*: the first time from which ``e`` stays below the threshold for ``hold_s``.

  A candidate that never does scores ``horizon_s + best / threshold``, where ``best``
  is its closest approach (the smallest e, or the smallest worst error of a window),
  so every success ranks above every failure and failures still rank by how close
  they came (CMA-ES uses only the ranking).

Independent restarts (seeds ``0 .. restarts - 1``) each write one JSON file, so an
interrupted search resumes at the next restart, and the best time after each fraction
of the evaluation budget shows how the bound still moves with the budget. The result is
an upper bound on the true minimum time: some admissible actuation achieves it (it is
re-simulated from its knots and checked); a larger budget or a richer spline can only
lower it.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

import soft_shape_envs
from soft_shape_envs.config import RodConfig
from soft_shape_envs.layout import ACTION_DIM
from soft_shape_envs.provenance import (
    atomic_write_bytes,
    atomic_write_text,
    git_commit,
    package_versions,
)

Objective = Literal["reach", "hold"]
OBJECTIVES: tuple[Objective, ...] = ("reach", "hold")
LIMIT_FORMAT_VERSION = 1
DEFAULT_KNOT_TIMES_S = (0.0, 0.1, 0.2, 0.3, 0.45, 0.6, 0.8, 1.0, 1.3, 1.6, 2.0, 2.5)
"""Knot times [s] of the control spline: denser early, where the arm is brought over."""


@dataclass(frozen=True)
class LimitSettings:
    """One trajectory-optimisation problem.

    Attributes:
        target: the env's ``target=`` (a registered task name).
        objective: ``"reach"`` or ``"hold"`` (module docstring).
        threshold_m: the tracking-error threshold [m].
        hold_s: how long ``"hold"`` must stay below the threshold [s].
        horizon_s: latest time of arrival the search looks at [s]; a ``"hold"`` rollout
            runs ``horizon_s + hold_s``.
        knot_times_s: knot times of the control spline [s], increasing from 0.
        generations: CMA-ES generations per restart.
        population: candidates per generation (the vector env's ``num_envs``).
        restarts: independent CMA-ES runs (seeds 0, 1, ...).
        sigma0: initial CMA-ES step size, in action units.
        start: where CMA-ES's mean starts: ``"steady"`` (:func:`initial_knots`) or a
            label of the start knots the caller passes (e.g. ``"agent <name> <model>"``
            for an agent's closed-loop actions fitted to the knots, :func:`fit_knots`).
        env_kwargs: further ``gym.make_vec`` keywords (``n_elements``, ``tip_target``,
            ``max_torque_density``, perturbations), JSON values.
        offsets: the spline is an offset added to the start's action sequence (module
            docstring; :func:`find_limit` needs ``start_actions``), not the actions.
    """

    target: str = "tip"
    objective: Objective = "reach"
    threshold_m: float = 0.01
    hold_s: float = 2.0
    horizon_s: float = 3.0
    knot_times_s: tuple[float, ...] = DEFAULT_KNOT_TIMES_S
    generations: int = 60
    population: int = 16
    restarts: int = 3
    sigma0: float = 0.3
    start: str = "steady"
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    offsets: bool = False

    def __post_init__(self) -> None:
        if self.objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {OBJECTIVES}, got {self.objective!r}")
        for name in ("threshold_m", "hold_s", "horizon_s", "sigma0"):
            if not float(getattr(self, name)) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)!r}")
        for name in ("generations", "population", "restarts"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if self.offsets and self.start == "steady":
            raise ValueError("offsets=True searches around a start trajectory; label it in start")
        if self.population < 4:
            raise ValueError(f"population must be at least 4 for CMA-ES, got {self.population}")
        knots = np.asarray(self.knot_times_s, dtype=np.float64)
        if knots.ndim != 1 or knots.size < 1 or knots[0] != 0.0 or np.any(np.diff(knots) <= 0):
            raise ValueError(
                f"knot_times_s must increase strictly from 0.0, got {self.knot_times_s!r}"
            )

    def n_steps(self, period_s: float) -> int:
        """Control steps of one rollout at a control period of ``period_s`` [s]."""
        seconds = self.horizon_s + (self.hold_s if self.objective == "hold" else 0.0)
        return round(seconds / period_s)


@dataclass(frozen=True)
class ArrivalTimes:
    """When one error trace ``e(t)`` gets below, and stays below, a threshold.

    Attributes:
        reach_s: first time with ``e < threshold`` [s] (``None``: never).
        hold_s: first time from which ``e < threshold`` for the hold window [s]
            (``None``: never within the trace).
        closest_m: smallest error of the trace [m].
        best_window_m: smallest worst error over any hold window [m].
    """

    reach_s: float | None
    hold_s: float | None
    closest_m: float
    best_window_m: float


def arrival_times(
    errors_m: NDArray[np.floating], period_s: float, threshold_m: float, hold_steps: int
) -> ArrivalTimes:
    """Arrival times of the error trace ``errors_m`` (n_steps,) [m], sampled after each
    control step (sample ``k`` is at time ``(k + 1) * period_s``)."""
    errors = np.asarray(errors_m, dtype=np.float64)
    below = errors < threshold_m
    reach = int(np.argmax(below)) if below.any() else None
    window = max(int(hold_steps), 1)
    if errors.size >= window:
        worst = np.lib.stride_tricks.sliding_window_view(errors, window).max(axis=1)
        held = worst < threshold_m
        hold = int(np.argmax(held)) if held.any() else None
        best_window = float(worst.min())
    else:
        hold, best_window = None, float("inf")
    return ArrivalTimes(
        reach_s=None if reach is None else (reach + 1) * period_s,
        hold_s=None if hold is None else (hold + 1) * period_s,
        closest_m=float(errors.min()) if errors.size else float("inf"),
        best_window_m=best_window,
    )


def crossing_time(
    errors_m: NDArray[np.floating], arrival_s: float, period_s: float, threshold_m: float
) -> float:
    """The arrival ``arrival_s`` [s] of the error trace ``errors_m`` (samples as in
    :func:`arrival_times`) refined between samples: where the line between the sample
    before it (at or above the threshold) and the arrival sample crosses the threshold.
    Candidates arriving in the same control step then still rank by how early they
    crossed, so CMA-ES sees a continuous objective instead of 10 ms plateaus."""
    index = round(arrival_s / period_s) - 1
    if index <= 0:
        return arrival_s
    before, at = float(errors_m[index - 1]), float(errors_m[index])
    if not before > at:
        return arrival_s
    fraction = min(max((before - threshold_m) / (before - at), 0.0), 1.0)
    return arrival_s - period_s + fraction * period_s


def fit_knots(
    actions: NDArray[np.floating], knot_times_s: Sequence[float], period_s: float
) -> NDArray[np.float64]:
    """The knots (n_knots, 10) whose :func:`control_sequence` best matches ``actions``
    (n_steps, 10) in least squares, clipped to the box: how an agent's closed-loop
    actions become a CMA-ES start."""
    steps = np.asarray(actions, dtype=np.float64)
    times = np.arange(len(steps)) * period_s
    knots = np.asarray(knot_times_s, dtype=np.float64)
    # column j is the spline of the unit knot j (a hat function, held after the last knot)
    basis = np.stack([np.interp(times, knots, np.eye(len(knots))[j]) for j in range(len(knots))], 1)
    solution, *_ = np.linalg.lstsq(basis, steps, rcond=None)
    return np.clip(solution, -1.0, 1.0)


def agent_actions(
    agent: str, model: Path | str | None, target: str, n_steps: int, env_kwargs: dict[str, Any]
) -> NDArray[np.float64]:
    """The actions (n_steps, 10) the registered ``agent`` (of ``model``) applies in
    closed loop from ``reset(seed=0)`` on ``target``, as :func:`ShootingProblem.rollout`
    starts every rod (a diverged episode holds its last action)."""
    from agents.evaluation import tell_task
    from agents.registry import make_agent

    env = gym.make(
        soft_shape_envs.ENV_ID, target=target, max_episode_steps=n_steps + 1, **env_kwargs
    )
    try:
        scale = float(env.unwrapped.max_torque_density)  # type: ignore[attr-defined]
        predictor = make_agent(agent, model, scale)
        tell_task(predictor, env)
        observation, _ = env.reset(seed=0)
        actions = np.zeros((n_steps, ACTION_DIM))
        start = np.array([True])
        for k in range(n_steps):
            action, _ = predictor.predict(observation, episode_start=start, deterministic=True)
            start = np.array([False])
            actions[k:] = np.asarray(action, dtype=np.float64)
            observation, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break
        return actions
    finally:
        env.close()


def start_actions_from_agent(
    settings: LimitSettings, agent: str, model: Path | str | None
) -> NDArray[np.float64]:
    """``agent``'s closed-loop actions (n_steps, 10) over one rollout of ``settings``:
    the base trajectory of an ``offsets=True`` search."""
    period_s = float(settings.env_kwargs.get("control_period_s", RodConfig.control_period_s))
    return agent_actions(
        agent, model, settings.target, settings.n_steps(period_s), settings.env_kwargs
    )


def start_from_agent(
    settings: LimitSettings, agent: str, model: Path | str | None
) -> NDArray[np.float64]:
    """Start knots (n_knots, 10): ``agent``'s closed-loop actions on ``settings.target``
    over one rollout, fitted to the spline (:func:`start_actions_from_agent`,
    :func:`fit_knots`)."""
    period_s = float(settings.env_kwargs.get("control_period_s", RodConfig.control_period_s))
    actions = start_actions_from_agent(settings, agent, model)
    return fit_knots(actions, settings.knot_times_s, period_s)


def budget_table(
    curve: Sequence[tuple[int, float | None]], points: int = 6
) -> list[tuple[int, float | None]]:
    """About ``points`` entries of a budget curve, spaced by doubling budgets, ending at
    the full budget: the best score after N rollouts."""
    if not curve:
        return []
    total = curve[-1][0]
    marks = sorted({max(total >> shift, curve[0][0]) for shift in range(points)})
    rows: list[tuple[int, float | None]] = []
    for mark in marks:
        reached = [entry for entry in curve if entry[0] <= mark]
        row = reached[-1] if reached else (mark, None)
        if not rows or rows[-1] != row:
            rows.append(row)
    return rows


def control_sequence(
    knots: NDArray[np.floating], knot_times_s: Sequence[float], n_steps: int, period_s: float
) -> NDArray[np.float64]:
    """The actions (n_steps, 10) of the time-spline through ``knots`` (n_knots, 10):
    step ``k`` applies the spline at ``t = k * period_s``, held after the last knot."""
    values = np.clip(np.asarray(knots, dtype=np.float64), -1.0, 1.0)
    times = np.arange(n_steps) * period_s
    return np.stack(
        [np.interp(times, knot_times_s, values[:, j]) for j in range(values.shape[1])], axis=1
    )


class ShootingProblem:
    """Rolls out batches of candidate knot arrays on one block of the native vector env.

    Args:
        settings: the problem.
        base_actions: (n_steps, 10) the start trajectory the candidates are offsets
            from; required with ``settings.offsets``, refused without.
    """

    def __init__(
        self, settings: LimitSettings, base_actions: NDArray[np.floating] | None = None
    ) -> None:
        self.settings = settings
        period_s = float(settings.env_kwargs.get("control_period_s", RodConfig.control_period_s))
        self.period_s = period_s
        """The env's control period [s]."""
        self.n_steps = settings.n_steps(period_s)
        """Control steps of one rollout."""
        if settings.offsets != (base_actions is not None):
            raise ValueError("base_actions are required with settings.offsets and only then")
        self.base_actions: NDArray[np.float64] | None = None
        if base_actions is not None:
            base = np.asarray(base_actions, dtype=np.float64)
            if base.shape != (self.n_steps, ACTION_DIM):
                raise ValueError(
                    f"base_actions must be ({self.n_steps}, {ACTION_DIM}), got {base.shape}"
                )
            self.base_actions = np.clip(base, -1.0, 1.0)
        self.hold_steps = round(settings.hold_s / period_s)
        self.n_knots = len(settings.knot_times_s)
        self.goal_m: NDArray[np.float64] | None = None
        """The target's ``desired_goal`` [m] (known after the first rollout)."""
        self._env = gym.make_vec(
            soft_shape_envs.ENV_ID,
            num_envs=settings.population,
            vectorization_mode="vector_entry_point",
            target=settings.target,
            max_episode_steps=self.n_steps + 1,  # no autoreset inside a rollout
            **settings.env_kwargs,
        )

    def close(self) -> None:
        self._env.close()

    def actions(self, candidate: NDArray[np.floating]) -> NDArray[np.float64]:
        """The admissible actions (n_steps, 10) that ``candidate`` (n_knots * 10,)
        applies: its spline, or the base trajectory plus it, in the box."""
        knots = np.reshape(candidate, (self.n_knots, ACTION_DIM))
        spline = control_sequence(knots, self.settings.knot_times_s, self.n_steps, self.period_s)
        if self.base_actions is None:
            return spline
        return np.clip(self.base_actions + spline, -1.0, 1.0)

    def rollout(self, candidates: NDArray[np.floating]) -> NDArray[np.float64]:
        """Error traces (n_candidates, n_steps) [m] of ``candidates`` (n, n_knots * 10);
        a diverged rod's error is ``inf`` from its divergence on."""
        settings = self.settings
        population = settings.population
        count = len(candidates)
        if count > population:
            raise ValueError(f"{count} candidates for a block of {population} rods")
        actions = np.zeros((population, self.n_steps, ACTION_DIM))
        for i, candidate in enumerate(candidates):
            actions[i] = self.actions(candidate)
        # every rod the same episode: one target, also for tasks that draw one per reset
        observation, _ = self._env.reset(seed=[0] * population)  # type: ignore[arg-type]
        self.goal_m = np.asarray(observation["desired_goal"][0], dtype=np.float64)
        errors = np.empty((population, self.n_steps))
        diverged = np.zeros(population, dtype=bool)
        for k in range(self.n_steps):
            _, _, terminated, _, info = self._env.step(actions[:, k].astype(np.float32))
            diverged |= np.asarray(terminated, dtype=bool)
            errors[:, k] = np.where(diverged, np.inf, info["tracking_error_m"])
        return errors[:count]

    def score(self, errors_m: NDArray[np.floating]) -> float:
        """The objective of one error trace (lower is better; module docstring)."""
        settings = self.settings
        times = arrival_times(errors_m, self.period_s, settings.threshold_m, self.hold_steps)
        arrival = times.reach_s if settings.objective == "reach" else times.hold_s
        if arrival is not None and arrival <= settings.horizon_s:
            return crossing_time(errors_m, arrival, self.period_s, settings.threshold_m)
        closest = times.closest_m if settings.objective == "reach" else times.best_window_m
        return settings.horizon_s + min(closest, 1e3) / settings.threshold_m


BOOST_S = 0.3
"""``initial_knots`` pushes at the bound along the steady action before this time [s]."""


def initial_knots(settings: LimitSettings, steady_action: NDArray[np.floating] | None) -> Any:
    """CMA-ES's starting mean: for the first :data:`BOOST_S` every control point's
    torque direction (its d1, d2 pair) of the steady action pushed to the bound, then
    the steady action (the bending rates are heavily damped, so the steady action alone
    creeps for seconds); zeros if the steady action is unknown."""
    steady = np.zeros(ACTION_DIM) if steady_action is None else np.asarray(steady_action)
    pairs = np.clip(steady, -1.0, 1.0).reshape(2, ACTION_DIM // 2)
    peak = np.abs(pairs).max(axis=0)
    boosted = (pairs / np.where(peak > 0, peak, 1.0)).reshape(-1)
    rows = [boosted if t < BOOST_S else pairs.reshape(-1) for t in settings.knot_times_s]
    return np.concatenate(rows)


BOX_PENALTY = 1.0
"""Score added per squared action unit a CMA-ES candidate lies outside the box [s]
(the rollout uses the clipped candidate)."""


def run_restart(
    problem: ShootingProblem, seed: int, x0: NDArray[np.floating], show_progress: bool = False
) -> dict[str, Any]:
    """One CMA-ES run from ``x0``; returns its best candidate, score and history."""
    import cma
    from tqdm.auto import tqdm

    settings = problem.settings
    # the box by clipping plus a penalty, not cma's bounds: its boundary transform moves
    # a start on the bound (an injected solution at 1.0 becomes 0.9875)
    options = {
        "popsize": settings.population,
        "seed": seed + 1,  # cma treats seed 0 as "seed from the clock"
        "maxiter": settings.generations,
        "verbose": -9,
        "tolfun": 0.0,
        "tolflatfitness": settings.generations,
    }
    strategy = cma.CMAEvolutionStrategy(np.asarray(x0, dtype=np.float64), settings.sigma0, options)
    strategy.inject([np.asarray(x0, dtype=np.float64)])  # the start itself is a candidate
    best_score, best_x = float("inf"), np.asarray(x0, dtype=np.float64)
    history: list[tuple[int, float]] = []
    evaluations = 0
    bar = tqdm(
        total=settings.generations,
        desc=f"{settings.target} {settings.objective} restart {seed + 1}/{settings.restarts}",
        unit="gen",
        disable=not show_progress,
    )
    for _ in range(settings.generations):
        candidates = np.asarray(strategy.ask())
        clipped = np.clip(candidates, -1.0, 1.0)
        outside = np.sum((candidates - clipped) ** 2, axis=1)
        traces = problem.rollout(clipped)
        scores = [
            problem.score(trace) + BOX_PENALTY * out
            for trace, out in zip(traces, outside, strict=True)
        ]
        strategy.tell(list(candidates), scores)
        evaluations += len(candidates)
        best = int(np.argmin(scores))
        if scores[best] < best_score:
            best_score, best_x = float(scores[best]), clipped[best]
        history.append((evaluations, best_score))
        arrived = best_score <= settings.horizon_s
        bar.set_postfix_str(f"best {best_score:.2f} s" if arrived else "not arrived yet")
        bar.update()
    bar.close()
    return {
        "seed": seed,
        "best_score": best_score,
        "best_knots": best_x.reshape(len(settings.knot_times_s), ACTION_DIM).tolist(),
        "history": history,
        "evaluations": evaluations,
    }


@dataclass(frozen=True)
class LimitResult:
    """The best trajectory found and how the bound moved with the budget.

    Attributes:
        settings: the problem.
        best_time_s: best arrival time found [s] (``None``: no candidate arrived).
        best_knots: (n_knots, 10) its spline knots (offsets with ``settings.offsets``).
        actions: (n_steps, 10) the admissible actions it applies, one a control step.
        errors_m: (n_steps,) its error trace, re-simulated [m].
        evaluations: rollouts spent in all.
        period_s: the env's control period [s] (one sample of ``errors_m``).
        goal_m: the target's ``desired_goal`` (3 * n_tracked,) [m].
        budget_curve: ``(evaluations, best score [s] or None)`` after each generation,
            the restarts one after the other (the score is the arrival time refined
            between control steps, :func:`crossing_time`, plus :data:`BOX_PENALTY`
            times the squared excess of a candidate outside the box).
        wall_clock_s: search time of the restarts run in this call and before.
    """

    settings: LimitSettings
    best_time_s: float | None
    best_knots: NDArray[np.float64]
    actions: NDArray[np.float64]
    errors_m: NDArray[np.float64]
    evaluations: int
    period_s: float
    goal_m: NDArray[np.float64]
    budget_curve: list[tuple[int, float | None]]
    wall_clock_s: float


def find_limit(
    settings: LimitSettings,
    out_dir: Path,
    steady_action: NDArray[np.floating] | None = None,
    show_progress: bool = False,
    start_knots: NDArray[np.floating] | Callable[[], NDArray[np.floating]] | None = None,
    start_actions: NDArray[np.floating] | Callable[[], NDArray[np.floating]] | None = None,
) -> LimitResult:
    """Run (or resume) the restarts of ``settings`` into ``out_dir`` and re-check the best.

    CMA-ES starts at ``start_knots`` (n_knots, 10) when given (label it in
    ``settings.start``; a callable is called only if a restart has to run, e.g.
    :func:`start_from_agent`), else at :func:`initial_knots` of ``steady_action``.
    With ``settings.offsets`` it starts at zero offsets from ``start_actions``
    (n_steps, 10) (a callable is called once, also on resume: the re-check of the best
    needs the base; e.g. :func:`start_actions_from_agent`).

    Each restart writes ``restart_<seed>.json`` atomically; a restart whose file exists
    with the same settings (but for ``restarts``: a larger count extends the search) is
    read, not rerun. A file made with other settings raises
    ``ValueError`` naming the folder (use another ``out_dir``).
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    base: NDArray[np.floating] | None = None
    if settings.offsets:
        if start_actions is None:
            raise ValueError("settings.offsets needs start_actions, the trajectory to offset")
        base = start_actions() if callable(start_actions) else start_actions
        start_knots = np.zeros((len(settings.knot_times_s), ACTION_DIM))
    problem = ShootingProblem(settings, base)
    key = _resume_key(_settings_document(settings))
    x0: NDArray[np.float64] | None = None
    restarts: list[dict[str, Any]] = []
    try:
        for seed in range(settings.restarts):
            path = out_dir / f"restart_{seed}.json"
            if path.exists():
                document = json.loads(path.read_text())
                if _resume_key(document.get("settings", {})) != key:
                    raise ValueError(
                        f"{path} was made with other settings; pass another output folder"
                    )
                restarts.append(document)
                continue
            if x0 is None:
                x0 = _start(settings, problem, steady_action, start_knots)
            started = time.perf_counter()
            result = run_restart(problem, seed, x0, show_progress)
            result["settings"] = _settings_document(settings)
            result["wall_clock_s"] = time.perf_counter() - started
            result["format_version"] = LIMIT_FORMAT_VERSION
            atomic_write_text(path, json.dumps(result, indent=1))
            restarts.append(result)
        return _best_of(problem, restarts)
    finally:
        problem.close()


def _start(
    settings: LimitSettings,
    problem: ShootingProblem,
    steady_action: NDArray[np.floating] | None,
    start_knots: NDArray[np.floating] | Callable[[], NDArray[np.floating]] | None,
) -> NDArray[np.float64]:
    """CMA-ES's start (n_knots * 10,) of :func:`find_limit`."""
    if start_knots is None:
        return np.asarray(initial_knots(settings, steady_action), dtype=np.float64)
    knots = start_knots() if callable(start_knots) else start_knots
    x0 = np.clip(np.asarray(knots, dtype=np.float64), -1.0, 1.0).reshape(-1)
    if x0.size != problem.n_knots * ACTION_DIM:
        raise ValueError(
            f"start_knots has {x0.size} values, the spline {problem.n_knots} x {ACTION_DIM}"
        )
    return x0


def _best_of(problem: ShootingProblem, restarts: list[dict[str, Any]]) -> LimitResult:
    settings = problem.settings
    best = min(restarts, key=lambda document: document["best_score"])
    knots = np.asarray(best["best_knots"], dtype=np.float64)
    # re-simulate the winner: the bound is what the physics does with these knots
    errors = problem.rollout(knots.reshape(1, -1))[0]
    times = arrival_times(errors, problem.period_s, settings.threshold_m, problem.hold_steps)
    arrival = times.reach_s if settings.objective == "reach" else times.hold_s
    curve: list[tuple[int, float | None]] = []
    spent, running = 0, float("inf")
    for document in restarts:
        for evaluations, score in document["history"]:
            running = min(running, float(score))
            curve.append(
                (spent + int(evaluations), running if running <= settings.horizon_s else None)
            )
        spent += int(document["evaluations"])
    return LimitResult(
        settings=settings,
        best_time_s=arrival if arrival is not None and arrival <= settings.horizon_s else None,
        best_knots=knots,
        actions=problem.actions(knots.reshape(-1)),
        errors_m=errors,
        evaluations=spent,
        period_s=problem.period_s,
        goal_m=np.asarray(problem.goal_m),
        budget_curve=curve,
        wall_clock_s=float(sum(document.get("wall_clock_s", 0.0) for document in restarts)),
    )


def _resume_key(document: dict[str, Any]) -> dict[str, Any]:
    """The settings a restart file must share to be reused: all but ``restarts`` (more
    restarts extend a search; fewer read its first ones)."""
    return {name: value for name, value in document.items() if name != "restarts"}


def _settings_document(settings: LimitSettings) -> dict[str, Any]:
    document = asdict(settings)
    document["knot_times_s"] = list(settings.knot_times_s)
    return json.loads(json.dumps(document))


def steady_action(target: str, env_kwargs: dict[str, Any]) -> NDArray[np.float64]:
    """The constant action whose steady state is ``target``'s goal: the task's own action
    (letters ship one) or the bounded closed-form fit (``fit_target_action``)."""
    from agents.mpc.strain_agent import fit_target_action

    env = gym.make(soft_shape_envs.ENV_ID, target=target, **env_kwargs)
    try:
        env.reset(seed=0)
        base: Any = env.unwrapped
        goal = base.target
        if goal.action is not None:
            return np.asarray(goal.action, dtype=np.float64)
        action, _ = fit_target_action(
            base.rod_config,
            goal.goal,
            base.max_torque_density,
            tracked_points=tuple(base.tracked_points),
        )
        return np.asarray(action, dtype=np.float64)
    finally:
        env.close()


def result_document(result: LimitResult) -> dict[str, Any]:
    """``result`` as the JSON document ``write_limit`` saves."""
    return {
        "format_version": LIMIT_FORMAT_VERSION,
        "settings": _settings_document(result.settings),
        "best_time_s": result.best_time_s,
        "best_knots": result.best_knots.tolist(),
        "actions": result.actions.tolist(),
        "errors_m": result.errors_m.tolist(),
        "evaluations": result.evaluations,
        "period_s": result.period_s,
        "goal_m": result.goal_m.tolist(),
        "budget_curve": [list(point) for point in result.budget_curve],
        "wall_clock_s": result.wall_clock_s,
        "commit": git_commit(),
        "versions": package_versions(),
    }


def write_limit(result: LimitResult, out_dir: Path) -> tuple[Path, Path]:
    """Write ``limit.json`` and ``limit.png`` (the best trajectory: error and controls
    against time) into ``out_dir``; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    json_path, figure_path = out_dir / "limit.json", out_dir / "limit.png"
    atomic_write_text(json_path, json.dumps(result_document(result), indent=1))
    settings = result.settings
    period_s = result.period_s
    n_steps = len(result.errors_m)
    times = (np.arange(n_steps) + 1) * period_s
    actions = result.actions
    figure, (top, bottom) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    top.semilogy(times, np.maximum(result.errors_m, 1e-5), color="tab:blue")
    top.axhline(settings.threshold_m, color="k", linestyle="--", linewidth=0.8)
    if result.best_time_s is not None:
        top.axvline(result.best_time_s, color="tab:red", linewidth=0.8)
    top.set_ylabel("tracking error [m]")
    shown = "none" if result.best_time_s is None else f"{result.best_time_s:.2f} s"
    top.set_title(f"{settings.target}: fastest {settings.objective} found {shown}")
    for j in range(ACTION_DIM):
        style = "-" if j < ACTION_DIM // 2 else ":"
        bottom.plot(times - period_s, actions[:, j], style, linewidth=0.9)
    bottom.set_ylabel("action (d1 solid, d2 dotted)")
    bottom.set_xlabel("time [s]")
    figure.tight_layout()
    atomic_write_bytes(figure_path, lambda handle: figure.savefig(handle, format="png", dpi=110))
    plt.close(figure)
    return json_path, figure_path

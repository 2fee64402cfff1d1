"""The physical-limit search: arrival times, the control spline, and CMA-ES shooting
through the real physics (few elements, short horizons)."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import soft_shape_envs
from agents.experiments.limit import (
    LimitSettings,
    ShootingProblem,
    agent_actions,
    arrival_times,
    budget_table,
    control_sequence,
    crossing_time,
    find_limit,
    fit_knots,
    initial_knots,
    steady_action,
    write_limit,
)
from agents.mpc.feedforward import Feedforward

pytest.importorskip("cma")

SMALL = {"n_elements": 5}


def test_arrival_times_reads_first_crossing_and_first_held_window() -> None:
    # samples at 0.01 .. 0.08 s
    errors = np.array([0.5, 0.2, 0.005, 0.02, 0.004, 0.003, 0.002, 0.03])
    times = arrival_times(errors, 0.01, threshold_m=0.01, hold_steps=3)
    assert times.reach_s == pytest.approx(0.03)
    assert times.hold_s == pytest.approx(0.05)  # samples 4..6 stay below 1 cm
    assert times.closest_m == pytest.approx(0.002)
    assert times.best_window_m == pytest.approx(0.004)
    never = arrival_times(errors + 0.1, 0.01, threshold_m=0.01, hold_steps=3)
    assert never.reach_s is None and never.hold_s is None


def test_control_sequence_interpolates_knots_and_holds_the_last() -> None:
    knots = np.zeros((3, 10))
    knots[1, 0], knots[2, 0] = 1.0, -2.0  # out of the box: clipped to -1
    actions = control_sequence(knots, (0.0, 0.1, 0.2), n_steps=30, period_s=0.01)
    assert actions.shape == (30, 10)
    assert actions[5, 0] == pytest.approx(0.5)
    assert actions[10, 0] == pytest.approx(1.0)
    assert actions[15, 0] == pytest.approx(0.0)
    np.testing.assert_allclose(actions[20:, 0], -1.0)
    assert np.abs(actions).max() <= 1.0


def test_crossing_time_refines_the_arrival_between_control_steps() -> None:
    errors = np.array([0.05, 0.03, 0.015, 0.005, 0.002])  # crosses 1 cm between 0.03 and 0.04 s
    times = arrival_times(errors, 0.01, threshold_m=0.01, hold_steps=1)
    assert times.reach_s == pytest.approx(0.04)
    assert crossing_time(errors, 0.04, 0.01, 0.01) == pytest.approx(0.035)
    assert crossing_time(errors, 0.01, 0.01, 0.01) == pytest.approx(0.01)  # first sample


def test_fit_knots_recovers_a_spline_and_clips_to_the_box() -> None:
    knot_times = (0.0, 0.1, 0.3)
    knots = np.random.default_rng(0).uniform(-0.8, 0.8, (3, 10))
    actions = control_sequence(knots, knot_times, n_steps=50, period_s=0.01)
    np.testing.assert_allclose(fit_knots(actions, knot_times, 0.01), knots, atol=1e-9)
    assert fit_knots(3.0 * actions, knot_times, 0.01).max() <= 1.0


def test_budget_table_doubles_the_budget_up_to_the_total() -> None:
    curve = [(16 * g, None if g < 3 else 3.0 - 0.01 * g) for g in range(1, 65)]
    table = budget_table(curve, points=4)
    assert [entry[0] for entry in table] == [128, 256, 512, 1024]
    assert table[-1] == (1024, pytest.approx(2.36))
    assert budget_table(curve[:2], points=4) == [(16, None), (32, None)]


def test_agent_actions_are_what_the_agent_applied_in_closed_loop() -> None:
    actions = agent_actions("random", None, "tip", n_steps=5, env_kwargs=SMALL)
    again = agent_actions("random", None, "tip", n_steps=5, env_kwargs=SMALL)
    assert actions.shape == (5, 10) and np.abs(actions).max() <= 1.0
    np.testing.assert_array_equal(actions, again)  # seeded
    assert np.abs(actions).sum() > 0
    np.testing.assert_array_equal(agent_actions("zero", None, "tip", 3, SMALL), np.zeros((3, 10)))


def test_initial_knots_push_each_control_point_to_the_bound_first() -> None:
    settings = LimitSettings(knot_times_s=(0.0, 0.2, 0.5), population=4)
    steady = np.array([0.5, -0.25, 0, 0, 0, 0.25, 0.5, 0, 0, 0])
    knots = initial_knots(settings, steady).reshape(3, 10)
    # point 0: (0.5, 0.25) -> (1, 0.5); point 1: (-0.25, 0.5) -> (-0.5, 1)
    np.testing.assert_allclose(knots[0, [0, 5, 1, 6]], [1.0, 0.5, -0.5, 1.0])
    np.testing.assert_allclose(knots[1], knots[0])
    np.testing.assert_allclose(knots[2], steady)


def test_settings_reject_bad_values_by_name() -> None:
    with pytest.raises(ValueError, match="objective"):
        LimitSettings(objective="fast")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="population"):
        LimitSettings(population=2)
    with pytest.raises(ValueError, match="knot_times_s"):
        LimitSettings(knot_times_s=(0.1, 0.2))


def test_shooting_finds_an_admissible_arrival_and_resumes(tmp_path: Path) -> None:
    # a loose threshold that a few generations can meet on a 5-element arm
    settings = LimitSettings(
        target="tip",
        threshold_m=0.65,
        horizon_s=0.6,
        knot_times_s=(0.0, 0.2, 0.4),
        generations=3,
        population=4,
        restarts=2,
        env_kwargs=SMALL,
    )
    result = find_limit(settings, tmp_path)
    assert result.best_time_s is not None and 0 < result.best_time_s <= 0.6
    assert result.evaluations == 2 * 3 * 4
    # the bound is what the physics does with the knots: re-simulate independently
    problem = ShootingProblem(settings)
    try:
        trace = problem.rollout(result.best_knots.reshape(1, -1))[0]
    finally:
        problem.close()
    again = arrival_times(trace, 0.01, 0.65, hold_steps=200)
    assert again.reach_s == pytest.approx(result.best_time_s)
    np.testing.assert_array_equal(trace, result.errors_m)
    times = [entry[1] for entry in result.budget_curve]
    assert all(b <= a for a, b in zip(times, times[1:], strict=False) if a and b)

    # resume: the restart files are read, not rerun
    stamps = {p.name: p.stat().st_mtime_ns for p in tmp_path.glob("restart_*.json")}
    resumed = find_limit(settings, tmp_path)
    assert resumed.best_time_s == result.best_time_s
    assert {p.name: p.stat().st_mtime_ns for p in tmp_path.glob("restart_*.json")} == stamps

    json_path, figure_path = write_limit(result, tmp_path)
    document = json.loads(json_path.read_text())
    assert document["best_time_s"] == result.best_time_s
    assert document["period_s"] == pytest.approx(0.01)
    np.testing.assert_allclose(document["goal_m"], [0.1, 0.2, 0.3], atol=1e-6)
    assert figure_path.stat().st_size > 10_000
    # the result is a feedforward: its goal, its knots, hand-over 0.5 s after arrival
    spline = Feedforward.from_limit(json_path)
    assert spline.handover_s == pytest.approx(result.best_time_s + 0.5)
    np.testing.assert_allclose(spline.action(0), np.clip(result.best_knots[0], -1, 1))

    # more restarts extend the search: the two files are read, one restart is added
    more = find_limit(LimitSettings(**{**settings.__dict__, "restarts": 3}), tmp_path)
    assert more.evaluations == 3 * 3 * 4
    assert {p.name: p.stat().st_mtime_ns for p in tmp_path.glob("restart_[01].json")} == stamps
    assert more.best_time_s is not None and more.best_time_s <= result.best_time_s

    other = LimitSettings(**{**settings.__dict__, "threshold_m": 0.5})
    with pytest.raises(ValueError, match="other settings"):
        find_limit(other, tmp_path)


def test_every_candidate_of_a_random_task_chases_the_same_target() -> None:
    settings = LimitSettings(
        target="random", horizon_s=0.05, knot_times_s=(0.0,), population=4, env_kwargs=SMALL
    )
    problem = ShootingProblem(settings)
    try:
        traces = problem.rollout(np.zeros((4, 10)))
    finally:
        problem.close()
    # the same actions on the same target give the same error, rod for rod
    assert traces.shape == (4, 5)
    np.testing.assert_array_equal(traces, np.broadcast_to(traces[0], traces.shape))
    assert traces[0, 0] > 0.0


def test_an_offset_search_starts_at_the_start_trajectory_itself(tmp_path: Path) -> None:
    settings = LimitSettings(
        target="tip",
        threshold_m=0.71,
        horizon_s=0.6,
        knot_times_s=(0.0, 0.2, 0.4),
        generations=2,
        population=4,
        restarts=1,
        start="actions of the test",
        env_kwargs=SMALL,
        offsets=True,
    )
    n_steps = settings.n_steps(0.01)
    # a start no spline of these knots can follow: the boosted steady action of the tip
    # target with another small kick every step
    push = control_sequence(
        np.reshape(initial_knots(settings, steady_action("tip", SMALL)), (3, 10)),
        settings.knot_times_s,
        n_steps,
        0.01,
    )
    kicks = np.random.default_rng(3).uniform(-0.1, 0.1, (n_steps, 10))
    base = np.clip(push + kicks, -1.0, 1.0)
    problem = ShootingProblem(settings, base)
    try:
        trace = problem.rollout(np.zeros((1, 30)))[0]
        np.testing.assert_array_equal(problem.actions(np.zeros(30)), base)
        pushed = problem.actions(np.full(30, 0.5))
    finally:
        problem.close()
    np.testing.assert_array_equal(pushed, np.clip(base + 0.5, -1.0, 1.0))  # in the box
    # zero offsets are the start trajectory, step for step, as a plain env plays it
    env = gym.make(soft_shape_envs.ENV_ID, target="tip", max_episode_steps=n_steps + 1, **SMALL)
    env.reset(seed=0)
    played = [env.step(a.astype(np.float32))[-1]["tracking_error_m"] for a in base]
    env.close()
    np.testing.assert_allclose(trace, played, rtol=1e-12)

    result = find_limit(settings, tmp_path, start_actions=lambda: base)
    start = arrival_times(trace, 0.01, 0.71, problem.hold_steps)
    assert start.reach_s is not None and result.best_time_s is not None
    assert result.best_time_s <= start.reach_s  # the start itself was a candidate
    json_path, _ = write_limit(result, tmp_path)
    document = json.loads(json_path.read_text())
    assert np.asarray(document["actions"]).shape == (n_steps, 10)
    with pytest.raises(ValueError, match="offsets"):
        Feedforward.from_limit(json_path)
    with pytest.raises(ValueError, match="start_actions"):
        find_limit(settings, tmp_path / "again")
    with pytest.raises(ValueError, match="base_actions"):
        ShootingProblem(settings)
    with pytest.raises(ValueError, match="start trajectory"):
        LimitSettings(offsets=True)
